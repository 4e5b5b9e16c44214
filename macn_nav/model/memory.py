"""
Differentiable neural computer (DNC, Graves et al. 2016), the memory of the MA variants.

An LSTM controller emits, every step, an interface vector that drives an external memory
``M`` of ``N`` slots x ``W`` words (paper §IV.A: 64 x 8) through

* content addressing ``C(M, k, beta) = softmax(beta * cos(M[j], k))`` for reads and writes,
* usage-based dynamic allocation: usage
  ``u_t = (u_{t-1} + w^w_{t-1} - u_{t-1} o w^w_{t-1}) o psi_t`` with retention
  ``psi_t = prod_i (1 - f^i_t w^{r,i}_{t-1})``; allocation
  ``a[phi_j] = (1 - u[phi_j]) prod_{i<j} u[phi_i]`` over the slots sorted by usage, ``phi``,
* write weights ``w^w = g^w (g^a a + (1 - g^a) c^w)``; memory
  ``M_t = M_{t-1} o (1 - w^w e^T) + w^w v^T``,
* the temporal link matrix ``L_t[i, j] = (1 - w^w[i] - w^w[j]) L_{t-1}[i, j] + w^w[i] p_{t-1}[j]``
  (``L[i, i] = 0``) with precedence ``p_t = (1 - sum w^w) p_{t-1} + w^w``,
* read weights per head ``w^{r,i} = pi_1 b^i + pi_2 c^{r,i} + pi_3 f^i`` mixing backward
  ``b = L^T w^r_{t-1}``, content and forward ``f = L w^r_{t-1}`` modes, and read vectors
  ``r^i = M_t^T w^{r,i}``.

All state tensors are batch-first and start at zero, so an episode start resets a state by
multiplying it with 0 (:func:`macn_nav.model.policy.reset_state`).
"""

from typing import NamedTuple

from macn_nav.model.state import (DNCState, interface_size, LSTMState, MemoryState, NORM_FLOOR,
                                  READ_MODES, USAGE_FLOOR, zero_memory)
import torch
from torch import nn
from torch.nn import functional


class Interface(NamedTuple):
    """The controller's commands to the memory for one step (shapes for batch ``B``)."""

    read_keys: torch.Tensor
    """``k^{r,i}``, ``(B, R, W)``."""

    read_strengths: torch.Tensor
    """``beta^{r,i} >= 1``, ``(B, R)``."""

    write_key: torch.Tensor
    """``k^w``, ``(B, W)``."""

    write_strength: torch.Tensor
    """``beta^w >= 1``, ``(B, 1)``."""

    erase: torch.Tensor
    """``e`` in ``[0, 1]``, ``(B, W)``."""

    write_vector: torch.Tensor
    """``v``, ``(B, W)``."""

    free_gates: torch.Tensor
    """``f^i`` in ``[0, 1]``, ``(B, R)``."""

    allocation_gate: torch.Tensor
    """``g^a`` in ``[0, 1]``, ``(B, 1)``."""

    write_gate: torch.Tensor
    """``g^w`` in ``[0, 1]``, ``(B, 1)``."""

    read_modes: torch.Tensor
    """``pi^i``, a distribution over (backward, content, forward), ``(B, R, 3)``."""


def content_weights(memory: torch.Tensor, keys: torch.Tensor, strengths: torch.Tensor,
                    norm_floor: float = NORM_FLOOR) -> torch.Tensor:
    """``C(M, k, beta)``: ``(B, N, W)``, ``(B, K, W)``, ``(B, K)`` -> ``(B, K, N)``."""
    memory_unit = memory / (torch.linalg.vector_norm(memory, dim=-1, keepdim=True) + norm_floor)
    keys_unit = keys / (torch.linalg.vector_norm(keys, dim=-1, keepdim=True) + norm_floor)
    similarity = torch.bmm(keys_unit, memory_unit.transpose(1, 2))
    return functional.softmax(similarity * strengths.unsqueeze(-1), dim=-1)


def allocation_weights(usage: torch.Tensor, usage_floor: float = USAGE_FLOOR) -> torch.Tensor:
    """Allocation ``a`` from usage ``u``, both ``(B, N)``; ties go to the lower slot index."""
    usage = usage_floor + (1.0 - usage_floor) * usage
    sorted_usage, order = torch.sort(usage, dim=-1, stable=True)
    # Exclusive cumulative product: prod_{i<j} u[phi_i].
    before = torch.cumprod(
        torch.cat((torch.ones_like(sorted_usage[:, :1]), sorted_usage[:, :-1]), dim=1), dim=1)
    return torch.zeros_like(usage).scatter(1, order, (1.0 - sorted_usage) * before)


def parse_interface(flat: torch.Tensor, heads: int, word: int,
                    read_modes: int = READ_MODES) -> Interface:
    """
    Split and squash the flat interface vector.

    The layout is ``[read keys, write key, write vector | strengths | erase, free, allocation,
    write gates | read modes]``, so that each squashing function runs once.
    """
    batch = flat.shape[0]
    keys, strengths, gates, modes = torch.split(
        flat, [heads * word + 2 * word, heads + 1, word + heads + 2, heads * read_modes], dim=1)
    strengths = 1.0 + functional.softplus(strengths)
    gates = torch.sigmoid(gates)
    return Interface(
        read_keys=keys[:, :heads * word].view(batch, heads, word),
        read_strengths=strengths[:, :heads],
        write_key=keys[:, heads * word:heads * word + word],
        write_strength=strengths[:, heads:],
        erase=gates[:, :word],
        write_vector=keys[:, heads * word + word:],
        free_gates=gates[:, word:word + heads],
        allocation_gate=gates[:, word + heads:word + heads + 1],
        write_gate=gates[:, word + heads + 1:],
        read_modes=functional.softmax(modes.view(batch, heads, read_modes), dim=-1))


def memory_step(state: MemoryState, interface: Interface,
                off_diagonal: torch.Tensor) -> MemoryState:
    """Apply the equations of the module docstring, in order (``off_diagonal``: ``1 - I_N``)."""
    retention = torch.prod(1.0 - interface.free_gates.unsqueeze(-1) * state.read_weights, dim=1)
    usage = (state.usage + state.write_weights - state.usage * state.write_weights) * retention

    write_content = content_weights(state.memory, interface.write_key.unsqueeze(1),
                                    interface.write_strength).squeeze(1)
    gate = interface.allocation_gate
    write_weights = interface.write_gate * (gate * allocation_weights(usage)
                                            + (1.0 - gate) * write_content)

    column = write_weights.unsqueeze(-1)
    memory = (state.memory * (1.0 - column * interface.erase.unsqueeze(1))
              + column * interface.write_vector.unsqueeze(1))

    link = ((1.0 - column - write_weights.unsqueeze(1)) * state.link
            + column * state.precedence.unsqueeze(1)) * off_diagonal
    precedence = ((1.0 - write_weights.sum(dim=1, keepdim=True)) * state.precedence
                  + write_weights)

    # (B, R, N, 3) in READ_MODES order, mixed by pi in one product.
    addressed = torch.stack((torch.bmm(state.read_weights, link),
                             content_weights(memory, interface.read_keys,
                                             interface.read_strengths),
                             torch.bmm(state.read_weights, link.transpose(1, 2))), dim=-1)
    read_weights = torch.matmul(addressed, interface.read_modes.unsqueeze(-1)).squeeze(-1)
    return MemoryState(memory, usage, link, precedence, write_weights, read_weights,
                       torch.bmm(read_weights, memory))


class MemoryAccess(nn.Module):
    """One DNC memory step (the equations of the module docstring); no parameters."""

    def __init__(self, slots: int, word_size: int, read_heads: int):
        super().__init__()
        self.slots, self.word_size, self.read_heads = slots, word_size, read_heads
        self.register_buffer('off_diagonal', 1.0 - torch.eye(slots), persistent=False)

    @property
    def interface_size(self) -> int:
        """Length of the flat interface vector the controller emits."""
        return interface_size(self.word_size, self.read_heads)

    def parse_interface(self, flat: torch.Tensor) -> Interface:
        """Squash a raw ``(B, interface_size)`` controller output into an :class:`Interface`."""
        return parse_interface(flat, self.read_heads, self.word_size)

    def initial_state(self, batch: int, device=None) -> MemoryState:
        """All-zero memory state for ``batch`` sequences."""
        return zero_memory(batch, self.slots, self.word_size, self.read_heads,
                           lambda *shape: torch.zeros(*shape, device=device))

    def forward(self, state: MemoryState, interface: Interface) -> MemoryState:
        """Write, update links, then read; returns the new state (read vectors included)."""
        return memory_step(state, interface, self.off_diagonal)


class DNC(nn.Module):
    """LSTM controller + :class:`MemoryAccess`; output is ``[h_t, r^1_t .. r^R_t]``."""

    def __init__(self, input_size: int, controller_size: int, slots: int, word_size: int,
                 read_heads: int):
        super().__init__()
        self.access = MemoryAccess(slots, word_size, read_heads)
        self.controller = nn.LSTMCell(input_size + read_heads * word_size, controller_size)
        self.interface = nn.Linear(controller_size, self.access.interface_size)
        self.output_size = controller_size + read_heads * word_size

    def initial_state(self, batch: int, device=None) -> DNCState:
        """All-zero state for ``batch`` sequences."""
        hidden = self.controller.hidden_size
        return DNCState(
            LSTMState(torch.zeros(batch, hidden, device=device),
                      torch.zeros(batch, hidden, device=device)),
            self.access.initial_state(batch, device))

    def forward(self, inputs: torch.Tensor, state: DNCState):
        """One step: ``inputs`` ``(B, input_size)`` -> output ``(B, output_size)``, new state."""
        previous_reads = state.access.read_vectors.flatten(1)
        hidden, cell = self.controller(torch.cat((inputs, previous_reads), dim=1),
                                       state.controller)
        access = self.access(state.access, self.access.parse_interface(self.interface(hidden)))
        output = torch.cat((hidden, access.read_vectors.flatten(1)), dim=1)
        return output, DNCState(LSTMState(hidden, cell), access)
