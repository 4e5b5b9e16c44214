"""
Rollouts of ``B`` parallel environments x ``T`` steps, and their n-step returns.

Time index ``t`` runs over the ``T`` transitions of a rollout; ``scans`` has one more entry,
``s_T``, whose value bootstraps the returns. ``episode_starts[t]`` says that ``scans[t]`` is
the first observation of an episode, so the recurrent state is reset before it is consumed
(the environments reset themselves in the same step that ends an episode). Thus transition
``t`` ended its episode exactly when ``episode_starts[t + 1]`` is true. The recurrent state at
the rollout start is kept so that an update recomputes exactly what the policy saw.
"""

from typing import NamedTuple, Optional

from macn_nav.model.policy import detach_state
from macn_nav.model.state import map_state, RecurrentState
from macn_nav.rl.config import RLError
import numpy as np
import torch


class Rollout(NamedTuple):
    """One rollout as tensors (``T`` steps, ``B`` environments, ``D`` beams)."""

    scans: torch.Tensor
    """``s_0 .. s_T``, float32 ``(T + 1, B, D)``."""

    episode_starts: torch.Tensor
    """bool ``(T + 1, B)``: ``scans[t]`` begins an episode (state reset before it)."""

    actions: torch.Tensor
    """``a_t``, int64 ``(T, B)``."""

    rewards: torch.Tensor
    """Environment rewards ``r_t``, float32 ``(T, B)``."""

    next_scans: torch.Tensor
    """
    The true ``s_{t+1}`` of each transition (the final observation where an episode ended),
    float32 ``(T, B, D)``; used by the auxiliary tasks.
    """

    next_valid: torch.Tensor
    """
    bool ``(T, B)``: ``next_scans[t]`` is known (false where an episode ended and the
    environment did not report its final observation).
    """

    initial_state: RecurrentState
    """Recurrent state before ``scans[0]`` (and before its episode-start reset)."""

    expert_actions: Optional[torch.Tensor] = None
    """
    ``a*_t``, int64 ``(T, B)``: what a scripted expert would have done in ``scans[t]``, for
    the imitation term; None when the rollout was collected without an expert.
    """

    truncation_values: Optional[torch.Tensor] = None
    """
    ``V(s_final)`` float32 ``(T, B)`` where transition ``t`` ended its episode by the step cap
    (truncated, not terminated), 0 elsewhere; None when the rollout does not bootstrap such
    cuts (:attr:`A2CConfig.bootstrap_truncation`). In the critic's units (scaled returns).
    """

    behaviour_log_probabilities: Optional[torch.Tensor] = None
    """
    ``log pi_b(a_t | s_t)`` float32 ``(T, B)`` as recorded by the weights that chose each
    action (the robot's decisions), for :attr:`A2CConfig.clip_to_behaviour`; None when the
    rollout was collected by the weights being trained (simulation).
    """

    @property
    def dones(self) -> torch.Tensor:
        """Say, as bool ``(T, B)``, whether transition ``t`` ended its episode."""
        return self.episode_starts[1:]

    def envs(self, index: torch.Tensor) -> 'Rollout':
        """Select the environments ``index`` (int64 ``(B',)``) of the rollout, state included."""
        def pick(tensor):
            return None if tensor is None else tensor[:, index]
        return Rollout(pick(self.scans), pick(self.episode_starts), pick(self.actions),
                       pick(self.rewards), pick(self.next_scans), pick(self.next_valid),
                       map_state(lambda tensor: tensor[index], self.initial_state),
                       pick(self.expert_actions), pick(self.truncation_values),
                       pick(self.behaviour_log_probabilities))


def n_step_returns(rewards: torch.Tensor, dones: torch.Tensor, bootstrap: torch.Tensor,
                   discount: float,
                   truncation_values: Optional[torch.Tensor] = None,
                   values: Optional[torch.Tensor] = None,
                   trace_decay: float = 1.0) -> torch.Tensor:
    """
    Discounted returns within the rollout window, bootstrapped from ``V(s_T)``.

    ``G_t = r_t + gamma (1 - done_t) G_{t+1} + gamma V_cut,t`` with ``G_T = V(s_T)``: each
    step sums the rest of the window (at most ``T`` rewards, paper: 30-step returns) and an
    episode end cuts both the later rewards and the bootstrap; ``V_cut,t`` (``truncation_values``,
    0 unless transition ``t`` was cut by the step cap) puts back the value of the state the
    cut left, so a time limit is not mistaken for a terminal state.

    With ``trace_decay`` ``lambda < 1`` (not in the paper; SB3's PPO default 0.95) these are
    the lambda-returns of GAE (Schulman et al. 2016, eq. (16) plus ``V(s_t)``):
    ``G_t = r_t + gamma (1 - done_t) ((1 - lambda) V(s_{t+1}) + lambda G_{t+1}) + gamma V_cut,t``,
    which shortens the effective horizon and with it the variance of the target; ``lambda = 1``
    is the n-step return above exactly.

    :param rewards: ``(T, B)``; :param dones: bool ``(T, B)``; :param bootstrap: ``(B,)``;
        :param truncation_values: ``(T, B)`` or None; :param values: ``V(s_0 .. s_{T-1})``
        ``(T, B)``, needed when ``trace_decay < 1``; :param trace_decay: ``lambda`` in [0, 1].
    :returns: ``(T, B)``, without gradient.
    """
    continues = (~dones).to(rewards.dtype)
    if truncation_values is not None:
        rewards = rewards + discount * truncation_values.detach().to(rewards.dtype)
    if not 0.0 <= trace_decay <= 1.0:
        raise RLError(f'trace_decay must be in [0, 1], got {trace_decay!r}')
    if trace_decay < 1.0 and values is None:
        raise RLError('lambda-returns (trace_decay < 1) need the values V(s_t)')
    returns = torch.empty_like(rewards)
    following = bootstrap.detach()
    for step in range(rewards.shape[0] - 1, -1, -1):
        if trace_decay < 1.0:
            next_value = bootstrap if step == rewards.shape[0] - 1 else values[step + 1]
            following = trace_decay * following + (1.0 - trace_decay) * next_value.detach()
        following = rewards[step] + discount * continues[step] * following
        returns[step] = following
    return returns.detach()


class RolloutStorage:
    """Fills one :class:`Rollout` step by step from numpy environment outputs."""

    def __init__(self, steps: int, envs: int, beams: int):
        if min(steps, envs, beams) < 1:
            raise RLError(f'rollout storage needs positive sizes, got T={steps}, B={envs}, '
                          f'D={beams}')
        self.steps, self.envs, self.beams = steps, envs, beams
        self._scans = np.zeros((steps + 1, envs, beams), dtype=np.float32)
        self._starts = np.zeros((steps + 1, envs), dtype=bool)
        self._actions = np.zeros((steps, envs), dtype=np.int64)
        self._rewards = np.zeros((steps, envs), dtype=np.float32)
        self._next_scans = np.zeros((steps, envs, beams), dtype=np.float32)
        self._next_valid = np.zeros((steps, envs), dtype=bool)
        self._expert_actions = np.zeros((steps, envs), dtype=np.int64)
        self._truncation_values = np.zeros((steps, envs), dtype=np.float32)
        self._truncated = np.zeros(envs, dtype=bool)
        self._labelled = False
        self._bootstrapped = False
        self._state = None
        self._filled = 0

    def begin(self, state: RecurrentState, scans, episode_start) -> None:
        """Start a rollout at the current observations ``(B, D)`` and state."""
        self._state = detach_state(state)
        self._scans[0] = self._checked_scans(scans)
        self._starts[0] = episode_start
        self._filled = 0
        self._labelled = False
        self._bootstrapped = False
        self._truncation_values[:] = 0.0

    def bootstrap_truncated(self, values) -> None:
        """
        Give ``V(s_final)`` ``(B,)`` for the step just appended, read where it was truncated.

        Rows of envs that were not cut are ignored; once called in a rollout, the rollout
        carries :attr:`Rollout.truncation_values` (zeros where nothing was cut).
        """
        if self._filled == 0:
            raise RLError('bootstrap_truncated needs an appended step')
        values = np.asarray(values, dtype=np.float32).reshape(self.envs)
        if not np.all(np.isfinite(values)):
            raise RLError('truncation values must be finite')
        step = self._filled - 1
        self._truncation_values[step] = np.where(self._truncated, values, 0.0)
        self._bootstrapped = True

    def append(self, actions, rewards, scans, dones, final_scans: Optional[dict] = None,
               expert_actions=None, truncated=None):
        """
        Record one environment step.

        :param actions: ``a_t`` ``(B,)``; :param rewards: ``r_t`` ``(B,)``.
        :param scans: the observations returned by the step ``(B, D)`` (already the first
            observation of the next episode where ``dones``).
        :param dones: bool ``(B,)``, the step ended the episode (terminated or truncated).
        :param final_scans: ``{env index: final observation (D,)}`` for ended episodes.
        :param expert_actions: ``a*_t`` ``(B,)`` for the observations the step acted on, given
            at every step of a rollout or at none.
        :param truncated: bool ``(B,)``, which of the ``dones`` were cuts by the step cap (for
            :meth:`bootstrap_truncated`); None: none were.
        """
        if self._state is None or self._filled == self.steps:
            raise RLError('RolloutStorage.append needs begin() and at most T steps')
        step = self._filled
        if (expert_actions is not None) != self._labelled and step > 0:
            raise RLError('expert actions must be given at every step of a rollout or at none')
        self._labelled = expert_actions is not None
        if self._labelled:
            self._expert_actions[step] = np.asarray(expert_actions).reshape(self.envs)
        rewards = np.asarray(rewards, dtype=np.float32).reshape(self.envs)
        dones = np.asarray(dones, dtype=bool).reshape(self.envs)
        scans = self._checked_scans(scans)
        self._actions[step] = np.asarray(actions).reshape(self.envs)
        self._rewards[step] = rewards
        self._scans[step + 1] = scans
        self._starts[step + 1] = dones
        self._next_scans[step] = scans
        self._next_valid[step] = ~dones
        self._truncated = (np.zeros(self.envs, dtype=bool) if truncated is None else
                           np.asarray(truncated, dtype=bool).reshape(self.envs) & dones)
        for env, final in (final_scans or {}).items():
            if dones[env]:
                self._next_scans[step, env] = self._checked_scans(final, single=True)
                self._next_valid[step, env] = True
        self._filled += 1

    @property
    def full(self) -> bool:
        """Whether ``T`` steps have been appended."""
        return self._filled == self.steps

    def rollout(self) -> Rollout:
        """Return the completed rollout as tensors (copies, so the storage can be refilled)."""
        if not self.full:
            raise RLError(f'rollout has {self._filled} of {self.steps} steps')
        return Rollout(torch.from_numpy(self._scans.copy()), torch.from_numpy(self._starts.copy()),
                       torch.from_numpy(self._actions.copy()),
                       torch.from_numpy(self._rewards.copy()),
                       torch.from_numpy(self._next_scans.copy()),
                       torch.from_numpy(self._next_valid.copy()), self._state,
                       torch.from_numpy(self._expert_actions.copy()) if self._labelled else None,
                       torch.from_numpy(self._truncation_values.copy())
                       if self._bootstrapped else None)

    def _checked_scans(self, scans, single: bool = False) -> np.ndarray:
        shape = (self.beams,) if single else (self.envs, self.beams)
        array = np.asarray(scans, dtype=np.float32)
        if array.shape != shape:
            raise RLError(f'observations must have shape {shape}, got {array.shape}')
        if not np.all((array >= 0.0) & (array <= 1.0)):
            raise RLError('observations must be normalised scans in [0, 1] (no NaN)')
        return array
