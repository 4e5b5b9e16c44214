"""Clipping to the recorded behaviour policy (``clip_to_behaviour``): the robot's decisions."""

import copy

from macn_nav.rl import a2c_update, A2CConfig, make_optimizer, RLError
import pytest
# A real rollout of the small model in the recipe's vector env (test/ is on the path).
from test_rl_reuse import collected  # noqa: I100
import torch


def current_log_probabilities(policy, rollout):
    """``log pi(a_t | s_t)`` ``(T, B)`` of ``policy`` on the rollout, without gradient."""
    with torch.no_grad():
        logits = policy.unroll(rollout.scans, rollout.initial_state,
                               rollout.episode_starts).logits[:-1]
    return torch.log_softmax(logits, -1).gather(-1, rollout.actions.unsqueeze(-1)).squeeze(-1)


def updated(policy, rollout, config):
    """Update a copy of ``policy`` once; its weights and the stats."""
    policy = copy.deepcopy(policy)
    stats = a2c_update(policy, make_optimizer(policy, config), rollout, config)
    return policy.state_dict(), stats


def assert_weights(first, second, equal=True):
    same = all(torch.allclose(first[name], second[name], rtol=0, atol=1e-6) for name in first)
    assert same == equal


@pytest.mark.parametrize('epochs', [1, 2])
def test_recorded_behaviour_equal_to_the_policy_changes_nothing(epochs):
    policy, rollout = collected()
    plain, _ = updated(policy, rollout, A2CConfig(rollout_steps=6, epochs=epochs))
    recorded = rollout._replace(
        behaviour_log_probabilities=current_log_probabilities(policy, rollout))
    clipped, stats = updated(policy, recorded,
                             A2CConfig(rollout_steps=6, epochs=epochs, clip_to_behaviour=True))
    assert stats.applied
    assert_weights(clipped, plain)


def test_recorded_behaviour_is_used_only_when_asked_for():
    policy, rollout = collected()
    # pi / pi_b = e for every action taken: outside any clip range, so the step differs.
    recorded = rollout._replace(
        behaviour_log_probabilities=current_log_probabilities(policy, rollout) - 1.0)
    plain, _ = updated(policy, rollout, A2CConfig(rollout_steps=6))
    ignored, _ = updated(policy, recorded, A2CConfig(rollout_steps=6))
    assert_weights(ignored, plain)
    clipped, stats = updated(policy, recorded, A2CConfig(rollout_steps=6,
                                                         clip_to_behaviour=True))
    assert stats.applied
    assert_weights(clipped, plain, equal=False)


@pytest.mark.parametrize('change, message', [
    (lambda log_pi: log_pi[:-1], 'has shape'),
    (lambda log_pi: log_pi.abs(), 'finite and <= 0'),
    (lambda log_pi: log_pi * float('nan'), 'finite and <= 0')])
def test_malformed_recorded_behaviour_is_refused(change, message):
    policy, rollout = collected()
    recorded = rollout._replace(
        behaviour_log_probabilities=change(current_log_probabilities(policy, rollout) - 0.1))
    config = A2CConfig(rollout_steps=6, clip_to_behaviour=True)
    with pytest.raises(RLError, match=message):
        a2c_update(policy, make_optimizer(policy, config), recorded, config)
