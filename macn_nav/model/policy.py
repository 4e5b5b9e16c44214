"""
The MACN actor-critic policy (paper §III.B and §IV.A, Fig. 3) for the four variants.

Per step ``t`` and sequence ``b`` of a batch ``B``::

    scan (beams,) -> reshape m x n -> encoder -> phi(s_t), R_bar, f
    R_bar, f -> VI module (K steps, §III.A) -> V -> max-pool -> local value map v_t
    x_t = [phi(s_t), v_t] -> core (LSTM, or DNC for MA variants) -> dense -> actor pi(a | .)
                                                                          -> critic V(.)

(with ``ModelConfig.critic = 'separate'`` the critic has its own dense layer over the core
output, which the value loss's gradient does not pass).

where each VI step is the backup
``V_{k+1}(s) = max_a [R(s, a) + gamma sum_{s'} f(s' | s, a) V_k(s')]`` of paper §III.A,
eq. (15), with ``R(s, a) = R_bar(s)`` (:mod:`macn_nav.model.value_iteration`).

The recurrent state (:class:`LSTMState` or :class:`DNCState`) is reset wherever
``episode_start`` is true, *before* the step consumes the scan. ``act`` is the inference path
(no autograd; used by rollout collection and evaluation; its step runs as a TorchScript trace
of the same ops, :mod:`macn_nav.model.traced`; the ROS node's batch-1 decisions run the same
step in numpy, :mod:`macn_nav.model.numpy_step`), ``unroll`` the training
path that recomputes ``T`` steps from a saved state (used by the update).
"""

import math
from typing import NamedTuple, Optional

from macn_nav.model.auxiliary import AuxiliaryHeads
from macn_nav.model.config import ModelConfig, ModelError, Variant
from macn_nav.model.encoder import ScanEncoder
from macn_nav.model.memory import DNC
from macn_nav.model.state import DNCState, LSTMState, map_state, RecurrentState, zero_state
from macn_nav.model.traced import traced_step
from macn_nav.model.value_iteration import ValueIteration
import numpy as np
import torch
from torch import nn
from torch.nn import functional


def reset_state(state, episode_start: torch.Tensor):
    """Zero (= initial state) the sequences where the bool ``(B,)`` ``episode_start`` is true."""
    keep = (~episode_start).to(torch.float32)
    return map_state(lambda tensor: tensor * keep.view(-1, *([1] * (tensor.dim() - 1))), state)


def detach_state(state):
    """Copy ``state``, cut from the autograd graph (to snapshot it into a rollout)."""
    return map_state(lambda tensor: tensor.detach().clone(), state)


def state_batch_size(state) -> int:
    """Batch size ``B`` of a recurrent state."""
    while not isinstance(state, torch.Tensor):
        state = state[0]
    return state.shape[0]


class ActResult(NamedTuple):
    """What :meth:`MACNPolicy.act` decided for a batch of ``B`` scans (numpy, batch-first)."""

    actions: np.ndarray
    """Chosen action indices, int64 ``(B,)``."""

    values: np.ndarray
    """Critic estimates ``V(s_t)``, float32 ``(B,)``."""

    probabilities: np.ndarray
    """``pi(. | s_t)``, float32 ``(B, A)``."""

    state: RecurrentState
    """Recurrent state after this step; pass it to the next call."""


class Unroll(NamedTuple):
    """Training-path outputs for ``T`` steps of ``B`` sequences, with gradient."""

    logits: torch.Tensor
    """Actor logits, ``(T, B, A)``."""

    values: torch.Tensor
    """Critic ``V_theta(phi(s_t))``, ``(T, B)``."""

    features: torch.Tensor
    """Encodings ``phi(s_t)``, ``(T, B, F)``."""

    state: RecurrentState
    """State after the last step."""


def _open_forget_gate(cell: nn.LSTMCell) -> None:
    """
    Start the forget gate biased open (bias 1).

    The state then keeps what it saw by default, which is what lets early training carry a
    cue over many steps (Jozefowicz et al. 2015).
    """
    hidden = cell.hidden_size
    with torch.no_grad():
        cell.bias_ih[hidden:2 * hidden].fill_(1.0)
        cell.bias_hh[hidden:2 * hidden].zero_()


class MACNPolicy(nn.Module):
    """Encoder + VI module + LSTM / DNC core + actor-critic heads (+ auxiliary heads for AR)."""

    def __init__(self, variant: Variant, config: ModelConfig, action_count: int):
        super().__init__()
        self.variant = Variant.parse(variant)
        self.config = config
        self.action_count = action_count
        self.encoder = ScanEncoder(config)
        self.value_iteration = ValueIteration(config.vi_iterations, config.vi_discount)
        core_inputs = config.feature_size + config.local_value_size
        if self.variant.memory:
            self.core = DNC(core_inputs, config.controller_size, config.memory_slots,
                            config.word_size, config.read_heads)
            core_outputs = self.core.output_size
        else:
            self.core = nn.LSTMCell(core_inputs, config.controller_size)
            core_outputs = config.controller_size
        self.dense = nn.Sequential(nn.Linear(core_outputs, config.dense_size), nn.ReLU())
        self.actor = nn.Linear(config.dense_size, action_count)
        self.critic = nn.Linear(config.dense_size, 1)
        self.critic_dense = (nn.Sequential(nn.Linear(core_outputs, config.dense_size), nn.ReLU())
                             if config.critic == 'separate' else None)
        self.auxiliary = (AuxiliaryHeads(config.feature_size, action_count,
                                         config.auxiliary_size)
                          if self.variant.auxiliary else None)
        _open_forget_gate(self.core.controller if self.variant.memory else self.core)

    @property
    def state_type(self):
        """Class (a NamedTuple) of this policy's recurrent state."""
        return DNCState if self.variant.memory else LSTMState

    def initial_state(self, batch: int = 1) -> RecurrentState:
        """All-zero recurrent state for ``batch`` sequences (what an episode start resets to)."""
        if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
            raise ModelError(f'batch must be a positive integer, got {batch!r}')
        return zero_state(self.config, self.variant.memory, torch.zeros, batch)

    def perceive(self, scans: torch.Tensor):
        """
        Run the encoder and VI module on ``N`` scans ``(N, beams)``.

        :returns: ``(phi, x)``: features ``(N, F)`` and core input ``[phi, v]`` ``(N, F + V)``.
        """
        encoding = self.encoder(scans)
        value_maps = self.value_iteration(encoding.reward_map, encoding.transition_kernel)
        local_values = functional.max_pool2d(value_maps.values, self.config.value_pool)
        return encoding.features, torch.cat((encoding.features, local_values.flatten(1)), dim=1)

    def encode(self, scans: torch.Tensor) -> torch.Tensor:
        """``phi(s)`` for ``(N, beams)`` scans, without the VI module."""
        return self.encoder.encode(scans)

    def _core_step(self, inputs, state, episode_start):
        if episode_start is not None:
            state = reset_state(state, episode_start)
        if self.variant.memory:
            return self.core(inputs, state)
        hidden, cell = self.core(inputs, state)
        return hidden, LSTMState(hidden, cell)

    def _heads(self, core_output):
        hidden = self.dense(core_output)
        if self.critic_dense is not None:
            # ModelConfig.critic 'separate': the value loss stops at its own dense layer.
            critic_hidden = self.critic_dense(core_output.detach())
        else:
            critic_hidden = hidden
        return self.actor(hidden), self.critic(critic_hidden).squeeze(-1)

    def unroll(self, scans: torch.Tensor, state: RecurrentState,
               episode_starts: torch.Tensor) -> Unroll:
        """Recompute ``T`` steps from ``state``; scans ``(T, B, beams)``, starts ``(T, B)``."""
        steps, batch = scans.shape[:2]
        features, inputs = self.perceive(scans.reshape(steps * batch, -1))
        inputs = inputs.view(steps, batch, -1)
        outputs = []
        for step in range(steps):
            # Most steps start no episode: skipping the reset (a multiply by 1 of every state
            # tensor, and its backward) changes no number and saves a sixth of the unroll.
            starts = episode_starts[step]
            output, state = self._core_step(inputs[step], state,
                                            starts if bool(starts.any()) else None)
            outputs.append(output)
        logits, values = self._heads(torch.stack(outputs))
        return Unroll(logits, values, features.view(steps, batch, -1), state)

    def act(self, scans, state: RecurrentState, episode_start=False, greedy: bool = False,
            generator: Optional[torch.Generator] = None) -> ActResult:
        """
        Choose actions for one step, in ``torch.inference_mode``.

        The returned state holds inference tensors: feed it back to ``act``, or pass it through
        :func:`detach_state` (a copy) before using it in a differentiable :meth:`unroll`.

        :param scans: normalised scans ``(B, beams)`` in ``[0, 1]`` (numpy or torch), or one
            scan ``(beams,)`` meaning ``B = 1``.
        :param state: the previous :class:`ActResult` ``.state`` (or :meth:`initial_state`).
        :param episode_start: bool ``(B,)`` (or one bool): reset those sequences first.
        :param greedy: take the most probable action instead of sampling ``pi``.
        :param generator: random source for sampling (for reproducible rollouts).
        :raises ModelError: wrong shapes, values outside ``[0, 1]``, or a foreign state.
        """
        scans = self._checked_scans(scans)
        batch = scans.shape[0]
        try:
            starts = np.broadcast_to(np.asarray(episode_start, dtype=bool), (batch,))
        except ValueError:
            raise ModelError(f'episode_start must be one bool or {batch} of them') from None
        if not isinstance(state, self.state_type) or state_batch_size(state) != batch:
            raise ModelError(f'state must be a {self.state_type.__name__} for batch {batch}')
        with torch.inference_mode():
            if starts.any():
                state = reset_state(state, torch.from_numpy(starts.copy()))
            probabilities, values, state = traced_step(self, scans, state)
            if greedy:
                actions = probabilities.argmax(dim=-1)
            else:
                # Inverse-CDF sampling: a tenth of torch.multinomial's cost at batch 1.
                uniform = torch.rand(batch, 1, generator=generator)
                below = (probabilities.cumsum(dim=-1) < uniform).sum(dim=-1)
                actions = below.clamp_(max=self.action_count - 1)
        return ActResult(actions.numpy(), values.numpy(), probabilities.numpy(), state)

    def _checked_scans(self, scans) -> torch.Tensor:
        if isinstance(scans, torch.Tensor):
            scans = scans.detach().to(torch.float32)
        else:
            try:
                scans = torch.from_numpy(np.asarray(scans, dtype=np.float32))
            except (TypeError, ValueError) as error:
                raise ModelError(f'scans must be an array of numbers: {error}') from None
        if scans.dim() == 1:
            scans = scans.unsqueeze(0)
        if scans.dim() != 2 or scans.shape[1] != self.config.beams or scans.shape[0] < 1:
            raise ModelError(f'scans must have shape (B, {self.config.beams}), '
                             f'got {tuple(scans.shape)}')
        lowest, highest = torch.aminmax(scans)
        if not (lowest >= 0.0 and highest <= 1.0):
            raise ModelError('scans must be normalised into [0, 1] (see macn_nav.scan); '
                             'got values outside it or NaN')
        return scans


def orthogonal_initialise(policy: MACNPolicy) -> None:
    """
    Re-initialise ``policy`` in place the SB3 / PPO way (not in the paper).

    Every linear and convolution weight orthogonal at gain sqrt(2) (ReLU layers), the actor's
    output layer at 0.01 (a near-uniform first policy) and the critic's at 1, all their biases
    zero; the LSTM's forget gate stays biased open (:func:`_open_forget_gate`).
    """
    with torch.no_grad():
        for module in policy.modules():
            if isinstance(module, (nn.Linear, nn.Conv2d)):
                nn.init.orthogonal_(module.weight, gain=math.sqrt(2.0))
                nn.init.zeros_(module.bias)
        nn.init.orthogonal_(policy.actor.weight, gain=0.01)
        nn.init.orthogonal_(policy.critic.weight, gain=1.0)


def build_policy(variant, model_config: Optional[ModelConfig] = None, action_count: int = 5,
                 seed: Optional[int] = None) -> MACNPolicy:
    """
    Build a freshly initialised policy; ``action_count`` is ``len(ActionSet)``.

    :param seed: initialise the weights from this seed (the global torch RNG is left as it
        was); ``None`` draws from the global RNG.
    :raises ModelError: unknown variant, bad config or fewer than 2 actions.
    """
    config = ModelConfig() if model_config is None else model_config
    if not isinstance(config, ModelConfig):
        raise ModelError(f'model_config must be a ModelConfig, got {type(config).__name__}')
    if isinstance(action_count, bool) or not isinstance(action_count, int) or action_count < 2:
        raise ModelError(f'action_count must be an integer >= 2, got {action_count!r}')
    variant = Variant.parse(variant)
    if seed is None:
        return MACNPolicy(variant, config, action_count)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return MACNPolicy(variant, config, action_count)
