"""
The recurrent state of the MACN policy and the memory's numeric floors, without torch.

One set of types for both implementations of a step: the torch model
(:mod:`macn_nav.model.memory`, :mod:`macn_nav.model.policy`) fills them with tensors, the
robot's numpy step (:mod:`macn_nav.model.numpy_step`) with arrays of the same shapes. Keeping
them here lets the policy node drive without importing torch (~1.7 s of its start-up).

Every state is batch-first and all-zero at an episode start (:func:`zero_state`).
"""

from typing import Any, Callable, NamedTuple, Union

READ_MODES = 3
"""Read modes per head, in the order (backward, content, forward)."""

USAGE_FLOOR = 1e-6
"""Lower bound mixed into usage before allocation so that its product stays differentiable."""

NORM_FLOOR = 1e-6
"""Added to norms in cosine similarity so that an all-zero memory row has similarity 0."""

Array = Any
"""A ``torch.Tensor`` in the model, a ``numpy.ndarray`` in the numpy step."""


class LSTMState(NamedTuple):
    """State of an LSTM cell; both ``(B, hidden)``."""

    hidden: Array
    cell: Array


class MemoryState(NamedTuple):
    """External memory and its addressing state for a batch of ``B``."""

    memory: Array
    """``M``, shape ``(B, N, W)``."""

    usage: Array
    """``u``, shape ``(B, N)``, each entry in ``[0, 1]``."""

    link: Array
    """``L``, shape ``(B, N, N)``; ``L[i, j]``: how much slot ``i`` was written after ``j``."""

    precedence: Array
    """``p``, shape ``(B, N)``: degree to which each slot was the last written."""

    write_weights: Array
    """``w^w``, shape ``(B, N)``."""

    read_weights: Array
    """``w^r``, shape ``(B, R, N)``."""

    read_vectors: Array
    """``r``, shape ``(B, R, W)``."""


class DNCState(NamedTuple):
    """Recurrent state of the MA variants: controller LSTM plus memory."""

    controller: LSTMState
    access: MemoryState


RecurrentState = Union[LSTMState, DNCState]


def interface_size(word_size: int, read_heads: int) -> int:
    """
    Length of the flat interface vector the DNC controller emits per step.

    Per head a read key ``W``, a strength, a free gate and ``READ_MODES`` mode logits; then
    the write key, erase and write vectors (``3 W``), a write strength and two gates.
    """
    return read_heads * (word_size + 1 + 1 + READ_MODES) + 3 * word_size + 3


def map_state(function, state):
    """Apply ``function`` to every array (or tensor) of a (nested) NamedTuple state."""
    if isinstance(state, tuple):
        return type(state)(*(map_state(function, field) for field in state))
    return function(state)


def zero_memory(batch: int, slots: int, word_size: int, read_heads: int,
                zeros: Callable[..., Array]) -> MemoryState:
    """Make the all-zero :class:`MemoryState`; ``zeros(*shape)`` makes one array."""
    return MemoryState(zeros(batch, slots, word_size), zeros(batch, slots),
                       zeros(batch, slots, slots), zeros(batch, slots), zeros(batch, slots),
                       zeros(batch, read_heads, slots), zeros(batch, read_heads, word_size))


def zero_state(config, memory: bool, zeros: Callable[..., Array],
               batch: int = 1) -> RecurrentState:
    """
    Make the all-zero state of ``batch`` sequences for a :class:`macn_nav.model.ModelConfig`.

    ``memory``: whether the variant has the DNC (``Variant.memory``); ``zeros(*shape)`` makes
    one array (``torch.zeros``, or numpy zeros of the model's float32).
    """
    controller = LSTMState(zeros(batch, config.controller_size),
                           zeros(batch, config.controller_size))
    if not memory:
        return controller
    return DNCState(controller, zero_memory(batch, config.memory_slots, config.word_size,
                                            config.read_heads, zeros))
