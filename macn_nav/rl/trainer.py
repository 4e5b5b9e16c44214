"""
A generic on-policy trainer: any vectorised environment -> rollouts -> :func:`a2c_update`.

The environment protocol (numpy in, numpy out; Gymnasium's vector API in "same step" autoreset
mode fits it as is):

* ``num_envs``: ``B``;
* ``reset(seed=None)`` -> observations ``(B, D)`` or ``(observations, info)``;
* ``step(actions (B,))`` -> ``(observations, rewards, terminated, truncated, info)``, arrays of
  ``B``; an environment whose episode ended resets itself in the same call, so its row of
  ``observations`` is already the next episode's first one. Its final observation, needed by
  the auxiliary tasks, may be given as ``info['final_obs']`` (per-env rows, ``None`` or masked
  by ``info['_final_obs']`` where absent); without it that transition is left out of the
  auxiliary losses. Observations are normalised scans in ``[0, 1]``.

Environments that announce ``metadata['autoreset_mode']`` "next step" are refused: their
extra reset step would be trained on as if it were a real transition.

An optional ``expert`` (observations ``(B, D)`` -> actions ``(B,)``) labels every visited
observation with the action it would take; the policy chooses what is executed, so the labels
cover the states the policy itself reaches (DAgger) for the update's imitation term. Where the
optional ``demonstrating()`` (-> bool ``(B,)``) is true, the expert's action is executed
instead (DAgger's mixture): those episodes reach states the policy's own early mistakes never
would, and the rollout records the executed actions.

With ``anchor_coefficient > 0`` the trainer keeps an anchor policy, an exponential moving
average of the weights (``anchor_average``), and gives every update the anchor's logits on the
rollout (its own recurrent state carried from rollout to rollout) for the KL penalty. The
anchor is not part of a training state: a resumed run starts it from the resumed weights.
"""

import copy
from dataclasses import dataclass
from typing import Callable, List, Optional

from macn_nav.model.policy import MACNPolicy
from macn_nav.rl.config import A2CConfig, RLError
from macn_nav.rl.exploration import PersistentSampler
from macn_nav.rl.rollout import RolloutStorage
from macn_nav.rl.update import a2c_update, make_optimizer, UpdateStats
import numpy as np
import torch


@dataclass(frozen=True)
class Episode:
    """An episode that ended during training (environment reward only)."""

    env: int
    """Index of the environment in the vector."""

    total_reward: float
    """Sum of the environment rewards ``r_t`` (no pseudo-rewards)."""

    length: int
    """Number of steps."""


@dataclass(frozen=True)
class TrainStep:
    """One collected rollout and its update."""

    update: UpdateStats
    """The update's losses and whether it was applied."""

    episodes: List[Episode]
    """Episodes that ended while collecting the rollout."""

    env_steps: int
    """Environment steps taken so far (all environments)."""


def _final_observations(info, dones) -> dict:
    finals = info.get('final_obs') if isinstance(info, dict) else None
    if finals is None:
        return {}
    present = info.get('_final_obs', np.ones(len(dones), dtype=bool))
    return {env: finals[env] for env in np.flatnonzero(dones)
            if present[env] and finals[env] is not None}


class Trainer:
    """Collects ``T``-step rollouts from ``env`` with ``policy.act`` and updates the policy."""

    def __init__(self, env, policy: MACNPolicy, config: A2CConfig = A2CConfig(),
                 seed: int = 0, optimizer: Optional[torch.optim.Optimizer] = None,
                 expert: Optional[Callable[[np.ndarray], np.ndarray]] = None,
                 demonstrating: Optional[Callable[[], np.ndarray]] = None):
        mode = (getattr(env, 'metadata', None) or {}).get('autoreset_mode')
        if mode is not None and 'next' in str(getattr(mode, 'value', mode)).lower():
            raise RLError('environment autoresets on the next step; use same-step autoreset')
        self.env, self.policy, self.config = env, policy, config
        self.expert, self.demonstrating = expert, demonstrating
        self.envs = int(env.num_envs)
        self.optimizer = optimizer if optimizer is not None else make_optimizer(policy, config)
        self.generator = torch.Generator().manual_seed(seed)
        self.sampler = (PersistentSampler(self.envs, policy.action_count,
                                          config.exploration_persistence, seed)
                        if config.exploration_persistence > 1.0 else None)
        self.storage = RolloutStorage(config.rollout_steps, self.envs, policy.config.beams)
        reset = env.reset(seed=seed)
        self.observations = reset[0] if isinstance(reset, tuple) else reset
        self.episode_start = np.ones(self.envs, dtype=bool)
        self.state = policy.initial_state(self.envs)
        self.anchor, self.anchor_state = None, None
        if config.anchor_coefficient > 0.0:
            self.anchor = copy.deepcopy(policy).eval().requires_grad_(False)
            self.anchor_state = self.anchor.initial_state(self.envs)
        self.env_steps = 0
        self.updates = 0
        self._returns = np.zeros(self.envs)
        self._lengths = np.zeros(self.envs, dtype=np.int64)

    def collect(self):
        """Run ``T`` steps in every environment; returns ``(rollout, finished episodes)``."""
        self.storage.begin(self.state, self.observations, self.episode_start)
        episodes = []
        for _ in range(self.config.rollout_steps):
            decision = self.policy.act(self.observations, self.state, self.episode_start,
                                       generator=self.generator)
            actions, labels = decision.actions, None
            if self.sampler is not None:
                actions = self.sampler.choose(decision.probabilities, self.episode_start)
            if self.expert is not None:
                labels = np.asarray(self.expert(self.observations)).reshape(self.envs)
                if self.demonstrating is not None:
                    actions = np.where(self.demonstrating(), labels, actions)
            observations, rewards, terminated, truncated, info = self.env.step(actions)
            dones = np.logical_or(terminated, truncated).reshape(self.envs)
            cut = np.asarray(truncated, dtype=bool).reshape(self.envs) & ~np.asarray(
                terminated, dtype=bool).reshape(self.envs)
            finals = _final_observations(info, dones)
            self.storage.append(actions, rewards, observations, dones, finals, labels, cut)
            if self.config.bootstrap_truncation:
                self.storage.bootstrap_truncated(
                    self._final_values(observations, finals, cut, decision.state))
            self._returns += np.asarray(rewards, dtype=np.float64).reshape(self.envs)
            self._lengths += 1
            for env in np.flatnonzero(dones):
                episodes.append(Episode(int(env), float(self._returns[env]),
                                        int(self._lengths[env])))
            self._returns[dones] = 0.0
            self._lengths[dones] = 0
            self.observations, self.state, self.episode_start = observations, decision.state, dones
        self.env_steps += self.config.rollout_steps * self.envs
        return self.storage.rollout(), episodes

    def _final_values(self, observations, finals: dict, cut, state) -> np.ndarray:
        """
        ``V(s_final)`` ``(B,)`` of the episodes cut by the step cap this step (0 elsewhere).

        The final scan goes through the policy with the state it would have carried into that
        step; greedy, so the action sampling's random stream is not consumed.
        """
        values = np.zeros(self.envs, dtype=np.float32)
        rows = [env for env in np.flatnonzero(cut) if env in finals]
        if rows:
            scans = np.array(observations, dtype=np.float32, copy=True)
            for env in rows:
                scans[env] = finals[env]
            decided = self.policy.act(scans, state, False, greedy=True).values
            values[rows] = decided[rows]
        return values

    def _anchor_logits(self, rollout) -> Optional[torch.Tensor]:
        """Return the anchor's logits ``(T, B, actions)`` on the rollout (None: no anchor)."""
        if self.anchor is None:
            return None
        with torch.no_grad():
            anchored = self.anchor.unroll(rollout.scans[:-1], self.anchor_state,
                                          rollout.episode_starts[:-1])
        self.anchor_state = anchored.state
        return anchored.logits

    def _average_into_anchor(self) -> None:
        """``theta_bar <- a theta_bar + (1 - a) theta`` (``a``: ``anchor_average``)."""
        with torch.no_grad():
            for average, current in zip(self.anchor.parameters(), self.policy.parameters()):
                average.lerp_(current, 1.0 - self.config.anchor_average)
            for average, current in zip(self.anchor.buffers(), self.policy.buffers()):
                average.copy_(current)

    @property
    def counters(self) -> dict:
        """Progress counters, as saved by :func:`macn_nav.checkpoint.save_training_state`."""
        return {'updates': self.updates, 'env_steps': self.env_steps}

    def restore_counters(self, counters: dict) -> None:
        """Continue counting from a loaded training state's counters."""
        self.updates = int(counters.get('updates', 0))
        self.env_steps = int(counters.get('env_steps', 0))

    def step(self) -> TrainStep:
        """Collect one rollout and update on it."""
        rollout, episodes = self.collect()
        stats = a2c_update(self.policy, self.optimizer, rollout, self.config, self.generator,
                           anchor_logits=self._anchor_logits(rollout))
        if stats.applied and self.anchor is not None:
            self._average_into_anchor()
        self.updates += 1
        return TrainStep(stats, episodes, self.env_steps)

    def train(self, updates: int,
              callback: Optional[Callable[[TrainStep], Optional[bool]]] = None) -> List[TrainStep]:
        """Run ``updates`` steps; ``callback(step)`` returning True stops early."""
        history = []
        for _ in range(updates):
            history.append(self.step())
            if callback is not None and callback(history[-1]):
                break
        return history
