"""DNC invariants: weightings are distributions, allocation, content recall, temporal links."""

from macn_nav.model.memory import (allocation_weights, DNC, Interface, MemoryAccess,
                                   READ_MODES)
import pytest
import torch

SLOTS, WORD, HEADS = 6, 4, 2
BACKWARD, CONTENT, FORWARD = 0, 1, 2


def command(write_vector=None, read_keys=None, read_mode=CONTENT, write=True,
            allocate=True, strength=50.0):
    """Build an interface for batch 1: optionally write ``write_vector``, read in one mode."""
    write_vector = torch.zeros(WORD) if write_vector is None else write_vector
    read_keys = torch.zeros(HEADS, WORD) if read_keys is None else read_keys
    modes = torch.zeros(1, HEADS, READ_MODES)
    modes[..., read_mode] = 1.0
    return Interface(
        read_keys=read_keys.view(1, HEADS, WORD),
        read_strengths=torch.full((1, HEADS), strength),
        write_key=write_vector.view(1, WORD),
        write_strength=torch.full((1, 1), strength),
        erase=torch.ones(1, WORD),
        write_vector=write_vector.view(1, WORD),
        free_gates=torch.zeros(1, HEADS),
        allocation_gate=torch.full((1, 1), 1.0 if allocate else 0.0),
        write_gate=torch.full((1, 1), 1.0 if write else 0.0),
        read_modes=modes)


def words(count):
    """``count <= WORD`` orthogonal words of norm 2, so content lookups are unambiguous."""
    generator = torch.Generator().manual_seed(7)
    basis, _ = torch.linalg.qr(torch.randn(WORD, WORD, generator=generator))
    return [2.0 * basis[:, index] for index in range(count)]


def test_weightings_are_distributions_under_random_control():
    torch.manual_seed(0)
    dnc = DNC(input_size=5, controller_size=16, slots=SLOTS, word_size=WORD, read_heads=HEADS)
    state = dnc.initial_state(3)
    for _ in range(30):
        _, state = dnc(torch.randn(3, 5) * 3.0, state)
        access = state.access
        for weights in (access.write_weights, access.read_weights):
            assert bool((weights >= 0).all())
            assert bool((weights.sum(dim=-1) <= 1.0 + 1e-5).all())
        assert bool(((access.usage >= 0) & (access.usage <= 1.0 + 1e-6)).all())
        assert bool((access.link >= 0).all()) and bool((access.link.sum(-1) <= 1 + 1e-5).all())
        assert torch.diagonal(access.link, dim1=1, dim2=2).abs().max() == 0


def test_allocation_picks_the_least_used_slot():
    usage = torch.tensor([[0.9, 0.7, 0.05, 0.8, 0.95, 0.6]])
    allocation = allocation_weights(usage)
    assert int(allocation.argmax()) == 2
    assert float(allocation.sum()) <= 1.0 + 1e-6
    free = allocation_weights(torch.tensor([[1.0, 1.0, 0.0, 1.0, 1.0, 1.0]]))
    torch.testing.assert_close(free, torch.eye(SLOTS)[2:3], atol=1e-5, rtol=0)

    access = MemoryAccess(SLOTS, WORD, HEADS)
    state = access.initial_state(1)._replace(usage=usage)
    written = access(state, command(words(1)[0]))
    assert int(written.write_weights.argmax()) == 2


def write_sequence(access, vectors):
    state = access.initial_state(1)
    for vector in vectors:
        state = access(state, command(vector))
    return state


def test_written_vectors_are_recalled_by_content():
    access = MemoryAccess(SLOTS, WORD, HEADS)
    vectors = words(4)
    state = write_sequence(access, vectors)
    # Each write went whole into its own fresh slot.
    slots = [int((state.memory[0] - vector).norm(dim=-1).argmin()) for vector in vectors]
    assert len(set(slots)) == len(vectors)
    for slot, vector in zip(slots, vectors):
        torch.testing.assert_close(state.memory[0, slot], vector, atol=1e-4, rtol=0)
    for vector in vectors:
        noisy = vector + 0.05 * torch.randn(WORD, generator=torch.Generator().manual_seed(1))
        read = access(state, command(read_keys=torch.stack([noisy, noisy]), write=False))
        torch.testing.assert_close(read.read_vectors[0, 0], vector, atol=1e-3, rtol=0)


def test_temporal_links_replay_in_write_order():
    access = MemoryAccess(SLOTS, WORD, HEADS)
    vectors = words(4)
    state = write_sequence(access, vectors)
    # Locate the first word by content, then follow forward links: v0 -> v1 -> v2 -> v3.
    state = access(state, command(read_keys=torch.stack([vectors[0]] * HEADS), write=False))
    recalled = [state.read_vectors[0, 0]]
    for _ in range(3):
        state = access(state, command(read_mode=FORWARD, write=False))
        recalled.append(state.read_vectors[0, 0])
    for got, expected in zip(recalled, vectors):
        torch.testing.assert_close(got, expected, atol=1e-3, rtol=0)
    # And backward from the last word: v3 -> v2 -> v1 -> v0.
    for expected in reversed(vectors[:-1]):
        state = access(state, command(read_mode=BACKWARD, write=False))
        torch.testing.assert_close(state.read_vectors[0, 0], expected, atol=1e-3, rtol=0)


@pytest.mark.parametrize('heads', [1, 3])
def test_read_heads_are_configurable(heads):
    dnc = DNC(input_size=4, controller_size=8, slots=SLOTS, word_size=WORD, read_heads=heads)
    output, state = dnc(torch.rand(2, 4), dnc.initial_state(2))
    assert output.shape == (2, 8 + heads * WORD)
    assert state.access.read_weights.shape == (2, heads, SLOTS)
