"""
The robot's batch-1 decision in numpy: :meth:`MACNPolicy.act`'s step, a few times cheaper.

On the robot the policy decides once per scan, 10-50 times a second, for one sequence. There
the cost of a torch step is its dispatch, not its arithmetic: about 130 small ops at batch 1,
each through the dispatcher, which between two scans falls out of the CPU's caches (measured by
``bench/model_latency.py``, BENCHMARKS.md). This step needs few calls:

* both 3x3 convolutions are one matrix product each over a fixed strided view of a
  zero-padded buffer (the ``3 x 3`` neighbourhoods of every cell), which the step writes its
  input into; no im2col is built,
* the VI backups (paper §III.A, eq. (15)) and the DNC memory (:mod:`macn_nav.model.memory`,
  its equations in the same order) are one compiled call each
  (:mod:`macn_nav.model.step_kernels`), the LSTM controller and the heads numpy on vectors.

It is built from a checkpoint's arrays (:func:`macn_nav.control.load_weights`: no torch model,
no torch import) or from a torch policy's parameters (:meth:`NumpyStep.from_policy`, views of
their storage); every parameter's shape is checked against :func:`parameter_shapes` first, since
the compiled kernels do not check bounds. Outputs equal
the eager model's to float32 rounding (``test/test_model_numpy_step.py``: probabilities and
values to 1e-6, the state to 1e-5 relative, over 30 steps); so, unlike the trace, sampled
decisions equal ``act``'s only where a probability is not within that of its draw, which is why
training and evaluation keep ``act`` (their runs repeat bit for bit) and the robot's
:class:`macn_nav.control.Controller` uses this.

State is the policy's own :class:`LSTMState` / :class:`DNCState` with numpy arrays of the same
``(1, ...)`` shapes; :meth:`NumpyStep.initial_state` makes the zero state.
"""

from typing import Dict, NamedTuple, Optional, Tuple

from macn_nav.model.config import ModelError
from macn_nav.model.state import (DNCState, interface_size, LSTMState, map_state, MemoryState,
                                  zero_state)
from macn_nav.model.step_kernels import memory_step, value_iteration
import numpy as np
from numpy.lib.stride_tricks import as_strided


class Decision(NamedTuple):
    """One batch-1 step: what :class:`macn_nav.model.policy.ActResult` holds, unbatched."""

    action: int
    """Chosen action index."""

    probabilities: np.ndarray
    """``pi(. | s_t)``, float32 ``(A,)``."""

    value: float
    """Critic estimate ``V(s_t)``."""

    state: object
    """Next recurrent state (numpy, ``(1, ...)`` shapes)."""


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def _softmax(x):
    shifted = np.exp(x - x.max(axis=-1, keepdims=True))
    return shifted / shifted.sum(axis=-1, keepdims=True)


def _neighbourhoods(padded: np.ndarray) -> np.ndarray:
    """
    ``(C, H + 2, W + 2)`` zero-padded -> read-only view ``(C, 3, 3, H, W)`` of it.

    ``view[c, dy, dx, y, x] = padded[c, y + dy, x + dx]``: reshaped to ``(C * 9, H * W)`` it is
    the im2col matrix of a 3x3 cross-correlation with padding 1, in the ``(C_in, 3, 3)`` order
    of a ``Conv2d`` weight, and follows whatever is written into ``padded``.
    """
    channels, rows, columns = padded.shape
    stride_c, stride_y, stride_x = padded.strides
    return as_strided(padded, (channels, 3, 3, rows - 2, columns - 2),
                      (stride_c, stride_y, stride_x, stride_y, stride_x), writeable=False)


def parameter_shapes(config, variant, action_count: int) -> Dict[str, Tuple[int, ...]]:
    """
    Give the ``state_dict`` name and shape of every parameter the step reads.

    The step's compiled kernels do not check bounds, so a parameter is checked against this
    before any is used; ``test/test_model_numpy_step.py`` holds it equal to the torch model's.
    """
    channels, features = config.encoder_channels, config.feature_size
    hidden = config.controller_size
    shapes = {
        'encoder.convolutions.0.weight': (channels, 1, 3, 3),
        'encoder.convolutions.0.bias': (channels,),
        'encoder.convolutions.2.weight': (channels, channels, 3, 3),
        'encoder.convolutions.2.bias': (channels,),
        'encoder.features.1.weight': (features, channels * config.beams),
        'encoder.features.1.bias': (features,),
        'encoder.reward_map.weight': (1, channels, 1, 1),
        'encoder.reward_map.bias': (1,),
        'encoder.transition.weight': (config.vi_actions * 9, features),
        'encoder.transition.bias': (config.vi_actions * 9,),
    }
    inputs, outputs = features + config.local_value_size, hidden
    prefix = 'core.'
    if variant.memory:
        reads = config.read_heads * config.word_size
        inputs, outputs, prefix = inputs + reads, outputs + reads, 'core.controller.'
        interface = interface_size(config.word_size, config.read_heads)
        shapes.update({'core.interface.weight': (interface, hidden),
                       'core.interface.bias': (interface,)})
    shapes.update({prefix + 'weight_ih': (4 * hidden, inputs),
                   prefix + 'weight_hh': (4 * hidden, hidden),
                   prefix + 'bias_ih': (4 * hidden,), prefix + 'bias_hh': (4 * hidden,)})
    heads = ('dense.0', 'critic_dense.0') if config.critic == 'separate' else ('dense.0',)
    for head in heads:
        shapes.update({head + '.weight': (config.dense_size, outputs),
                       head + '.bias': (config.dense_size,)})
    shapes.update({'actor.weight': (action_count, config.dense_size),
                   'actor.bias': (action_count,),
                   'critic.weight': (1, config.dense_size), 'critic.bias': (1,)})
    return shapes


class NumpyStep:
    """
    One policy's batch-1 step in numpy; not thread-safe (it owns scratch buffers).

    :param parameters: the policy's ``state_dict`` names -> float32 arrays (a checkpoint's,
        :func:`macn_nav.checkpoint_file.read_verified`); the step keeps views of them. Names it
        does not use (the auxiliary heads) are ignored.
    :param config: the policy's :class:`macn_nav.model.ModelConfig`.
    :param variant: its :class:`macn_nav.model.Variant`.
    :param action_count: its number of actions.
    :raises ModelError: a parameter the step needs is missing, not float32 or not of the shape
        :func:`parameter_shapes` gives.
    """

    def __init__(self, parameters, config, variant, action_count):
        for name, shape in parameter_shapes(config, variant, action_count).items():
            array = parameters.get(name)
            if array is None:
                raise ModelError(f'the {variant.value} step needs parameter {name!r}')
            if array.dtype != np.float32 or array.shape != shape:
                raise ModelError(f'parameter {name!r} is {array.dtype} {list(array.shape)}, the '
                                 f'{variant.value} step needs float32 {list(shape)}')
        self._build(parameters, config, variant)

    @classmethod
    def from_policy(cls, policy):
        """
        Make the step of a :class:`macn_nav.model.policy.MACNPolicy`, over views of its parameters.

        A ``load_state_dict`` into the module is seen by the next decision; ``.to()`` is not.
        """
        return cls({name: tensor.detach().numpy() for name, tensor in policy.state_dict().items()},
                   policy.config, policy.variant, policy.action_count)

    def _build(self, parameters, config, variant):
        self.memory = variant.memory
        self.beams = config.beams
        self.rows, self.columns = config.grid_rows, config.grid_columns
        self.vi_actions, self.vi_iterations = config.vi_actions, config.vi_iterations
        self.vi_discount = np.float32(config.vi_discount)
        self.value_pool = config.value_pool
        channels = config.encoder_channels
        cells = self.rows * self.columns

        def weight(name, *shape):
            array = parameters[name]
            return array.reshape(shape) if shape else array

        # (C_out, C_in * 9) views in the (C_in, dy, dx) order of the neighbourhood views.
        self.convolutions = [
            (weight('encoder.convolutions.0.weight', channels, 9),
             weight('encoder.convolutions.0.bias', channels, 1)),
            (weight('encoder.convolutions.2.weight', channels, channels * 9),
             weight('encoder.convolutions.2.bias', channels, 1))]
        self.features = (weight('encoder.features.1.weight'), weight('encoder.features.1.bias'))
        self.reward_map = (weight('encoder.reward_map.weight', 1, channels),
                           weight('encoder.reward_map.bias'))
        self.transition = (weight('encoder.transition.weight'), weight('encoder.transition.bias'))
        prefix = 'core.controller.' if self.memory else 'core.'
        self.controller = tuple(weight(prefix + name) for name in
                                ('weight_ih', 'weight_hh', 'bias_ih', 'bias_hh'))
        if self.memory:
            self.interface = (weight('core.interface.weight'), weight('core.interface.bias'))
        self.dense = (weight('dense.0.weight'), weight('dense.0.bias'))
        self.critic_dense = ((weight('critic_dense.0.weight'), weight('critic_dense.0.bias'))
                             if config.critic == 'separate' else None)
        self.actor = (weight('actor.weight'), weight('actor.bias'))
        self.critic = (weight('critic.weight'), weight('critic.bias'))

        # Zero-padded inputs of the two convolutions and their views; the VI's scratch.
        self.padded = [np.zeros((1, self.rows + 2, self.columns + 2), np.float32),
                       np.zeros((channels, self.rows + 2, self.columns + 2), np.float32)]
        self.windows = [_neighbourhoods(padded) for padded in self.padded]
        self.values = np.zeros((self.rows, self.columns), np.float32)
        self.padded_values = np.zeros((self.rows + 2, self.columns + 2), np.float32)
        self.cells = cells
        self.zero_state = zero_state(config, self.memory,
                                     lambda *shape: np.zeros(shape, np.float32))
        self.generator = np.random.default_rng()
        # The compiled kernels load (or compile) on their first call: here, not at a first scan.
        with np.errstate(all='ignore'):
            self.step(np.zeros(self.beams, np.float32), self.initial_state())

    def initial_state(self):
        """Return the all-zero state of one sequence (the policy's zero state, in numpy)."""
        return map_state(np.copy, self.zero_state)

    def decide(self, scan: np.ndarray, state, episode_start: bool = False, greedy: bool = False,
               generator: Optional[np.random.Generator] = None) -> Decision:
        """
        Choose an action for one normalised scan ``(beams,)`` in ``[0, 1]``.

        Samples as ``act`` does, by the inverse CDF of ``pi`` at one uniform draw (from
        ``generator``, a fresh one if None), or takes the most probable action with ``greedy``.

        :raises ModelError: wrong shape, or values outside ``[0, 1]`` or NaN.
        """
        scan = np.asarray(scan, dtype=np.float32)
        if scan.shape not in ((self.beams,), (1, self.beams)):
            raise ModelError(f'the numpy step takes one scan of {self.beams} beams, '
                             f'got shape {scan.shape}')
        if not (scan.min() >= 0.0 and scan.max() <= 1.0):
            raise ModelError('scans must be normalised into [0, 1] (see macn_nav.scan); '
                             'got values outside it or NaN')
        if episode_start:
            state = self.initial_state()
        # Non-finite weights or state give non-finite outputs, which the caller checks for;
        # numpy's warnings about them would only fill the node's log.
        with np.errstate(all='ignore'):
            probabilities, value, state = self.step(scan.reshape(-1), state)
        if greedy:
            action = int(probabilities.argmax())
        else:
            uniform = (generator if generator is not None else self.generator).random()
            below = int((np.cumsum(probabilities) < uniform).sum())
            action = min(below, len(probabilities) - 1)
        return Decision(action, probabilities, value, state)

    def step(self, scan: np.ndarray, state):
        """``(pi (A,), V, next state)`` for one scan ``(beams,)`` (no checks, no reset)."""
        features, inputs = self.perceive(scan)
        if self.memory:
            output, state = self._dnc(inputs, state)
        else:
            hidden, cell = self._lstm(inputs, state.hidden[0], state.cell[0])
            output, state = hidden, LSTMState(hidden[None], cell[None])
        weight, bias = self.dense
        hidden = np.maximum(weight @ output + bias, 0.0)
        critic_hidden = hidden
        if self.critic_dense is not None:
            weight, bias = self.critic_dense
            critic_hidden = np.maximum(weight @ output + bias, 0.0)
        weight, bias = self.actor
        probabilities = _softmax(weight @ hidden + bias)
        weight, bias = self.critic
        return probabilities, float((weight @ critic_hidden + bias)[0]), state

    def perceive(self, scan: np.ndarray):
        """Run :meth:`MACNPolicy.perceive`'s encoder, VI and pooling: ``(phi (F,), [phi, v])``."""
        rows, columns, cells = self.rows, self.columns, self.cells
        maps = scan.reshape(1, rows, columns)
        for padded, window, (weight, bias) in zip(self.padded, self.windows, self.convolutions):
            padded[:, 1:-1, 1:-1] = maps
            maps = weight @ window.reshape(-1, cells) + bias
            np.maximum(maps, 0.0, out=maps)
            maps = maps.reshape(-1, rows, columns)
        flat_map = maps.reshape(len(maps), cells)
        weight, bias = self.features
        features = np.tanh(weight @ flat_map.reshape(-1) + bias)
        weight, bias = self.transition
        # gamma f(s' | s, a), (A, 9) in (dy, dx) order; R_bar (H, W).
        kernel = _softmax((weight @ features + bias).reshape(self.vi_actions, 9))
        kernel *= self.vi_discount
        weight, bias = self.reward_map
        reward = (weight @ flat_map + bias).reshape(rows, columns)
        local = value_iteration(kernel, reward, self.vi_iterations, self.value_pool,
                                self.values, self.padded_values)
        return features, np.concatenate((features, local))

    def _lstm(self, inputs, hidden, cell):
        weight_ih, weight_hh, bias_ih, bias_hh = self.controller
        gates = weight_ih @ inputs + bias_ih + weight_hh @ hidden + bias_hh
        size = len(hidden)
        # Gates (i, f, g, o) as torch's LSTMCell: one sigmoid over all four, g's tanh apart.
        squashed = _sigmoid(gates)
        cell = squashed[size:2 * size] * cell + squashed[:size] * np.tanh(gates[2 * size:3 * size])
        return squashed[3 * size:] * np.tanh(cell), cell

    def _dnc(self, inputs, state: DNCState):
        """:class:`macn_nav.model.memory.DNC`'s step on one sequence."""
        access = MemoryState(*(array[0] for array in state.access))
        hidden, cell = self._lstm(np.concatenate((inputs, access.read_vectors.reshape(-1))),
                                  state.controller.hidden[0], state.controller.cell[0])
        weight, bias = self.interface
        access = MemoryState(*memory_step(*access[:-1], weight @ hidden + bias))
        output = np.concatenate((hidden, access.read_vectors.reshape(-1)))
        return output, DNCState(LSTMState(hidden[None], cell[None]),
                                MemoryState(*(array[None] for array in access)))
