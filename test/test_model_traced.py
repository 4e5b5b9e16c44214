"""The traced inference step of ``act`` equals the eager model, and follows its weights."""

import copy

from macn_nav.model import build_policy, ModelConfig
from macn_nav.model.state import map_state
from macn_nav.model.traced import eager_step, flatten_state, traced_step
import numpy as np
import pytest
import torch

VARIANTS = ('ac', 'ac_ar', 'ma_ac', 'ma_ac_ar')


def stepped_state(policy, batch, steps=5, seed=0):
    """Return a recurrent state after ``steps`` random scans (memory written, links set)."""
    rng = np.random.default_rng(seed)
    state = policy.initial_state(batch)
    for _ in range(steps):
        state = policy.act(rng.random((batch, policy.config.beams)), state).state
    return map_state(lambda tensor: tensor.clone(), state)


@pytest.mark.parametrize('variant', VARIANTS)
@pytest.mark.parametrize('batch', [1, 3, 16])
def test_the_traced_step_equals_the_eager_step(variant, batch):
    policy = build_policy(variant, ModelConfig(), 5, seed=1).eval()
    state = stepped_state(policy, batch)
    scans = torch.rand(batch, policy.config.beams, generator=torch.Generator().manual_seed(2))
    with torch.inference_mode():
        expected = eager_step(policy, scans, state)
        for _ in range(3):  # the executor specialises the trace over its first calls
            traced = traced_step(policy, scans, state)
    for mine, theirs in zip(flatten_state(traced), flatten_state(expected)):
        torch.testing.assert_close(mine, theirs, rtol=0, atol=1e-6)


def test_a_trace_follows_weight_changes_and_copies_do_not_share_it():
    policy = build_policy('ma_ac_ar', ModelConfig(), 5, seed=0).eval()
    state = stepped_state(policy, 2)
    scans = torch.rand(2, policy.config.beams)
    with torch.inference_mode():
        before = traced_step(policy, scans, state)[0]
    twin = copy.deepcopy(policy)
    other = build_policy('ma_ac_ar', ModelConfig(), 5, seed=7)
    policy.load_state_dict(other.state_dict())  # what the learner's weight swap does
    assert set(policy.state_dict()) == set(other.state_dict())  # no traced module inside
    with torch.inference_mode():
        after = traced_step(policy, scans, state)[0]
        torch.testing.assert_close(after, eager_step(other, scans, state)[0], rtol=0,
                                   atol=1e-6)
        torch.testing.assert_close(traced_step(twin, scans, state)[0], before, rtol=0,
                                   atol=1e-6)
    assert not torch.allclose(after, before)


def test_act_resets_started_sequences_before_the_traced_step():
    policy = build_policy('ma_ac_ar', ModelConfig(), 5, seed=0).eval()
    state = stepped_state(policy, 2)
    scan = np.random.default_rng(3).random((2, policy.config.beams))
    mixed = policy.act(scan, state, np.array([True, False]), greedy=True)
    fresh = policy.act(scan[:1], policy.initial_state(1), True, greedy=True)
    kept = policy.act(scan[1:], map_state(lambda tensor: tensor[1:], state), False,
                      greedy=True)
    np.testing.assert_allclose(mixed.probabilities[0], fresh.probabilities[0], atol=1e-6)
    np.testing.assert_allclose(mixed.probabilities[1], kept.probabilities[0], atol=1e-6)
