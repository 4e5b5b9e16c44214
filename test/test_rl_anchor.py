"""The KL anchor (``anchor_coefficient``): off changes nothing, on pulls towards the anchor."""

import copy
from dataclasses import replace

from macn_nav.model import build_policy
from macn_nav.rl import a2c_update, A2CConfig, make_optimizer, RLError, Trainer
import pytest
from test_rl_recipe import SMALL, walk  # noqa: I100 - the small model, the real vector env
from test_rl_reuse import collected
import torch


def weights(policy):
    return {name: tensor.clone() for name, tensor in policy.state_dict().items()}


def logits_on(policy, rollout):
    with torch.no_grad():
        return policy.unroll(rollout.scans[:-1], rollout.initial_state,
                             rollout.episode_starts[:-1]).logits


def updated(policy, rollout, config, anchor_logits=None):
    policy = copy.deepcopy(policy)
    stats = a2c_update(policy, make_optimizer(policy, config), rollout, config,
                       torch.Generator().manual_seed(0), anchor_logits=anchor_logits)
    return policy, stats


def divergence(anchor_logits, logits):
    anchor = torch.log_softmax(anchor_logits, -1)
    return float((anchor.exp() * (anchor - torch.log_softmax(logits, -1))).sum(-1).mean())


@pytest.mark.parametrize('epochs', [1, 3])
def test_off_by_default_the_update_is_bit_identical_with_or_without_anchor_logits(epochs):
    policy, rollout = collected()
    other = build_policy('ma_ac_ar', policy.config, 3, seed=7)
    config = A2CConfig(rollout_steps=6, epochs=epochs)
    assert config.anchor_coefficient == 0.0
    plain, plain_stats = updated(policy, rollout, config)
    given, given_stats = updated(policy, rollout, config, logits_on(other, rollout))
    assert all(torch.equal(tensor, weights(given)[name])
               for name, tensor in weights(plain).items())
    assert plain_stats == given_stats and given_stats.anchor_kl is None


@pytest.mark.parametrize('epochs', [1, 3])
def test_on_the_update_moves_towards_the_anchor(epochs):
    policy, rollout = collected()
    anchor = logits_on(build_policy('ma_ac_ar', policy.config, 3, seed=7), rollout) * 4.0
    before = divergence(anchor, logits_on(policy, rollout))
    # Only the policy term beside the anchor, so that no other loss moves the logits too.
    config = A2CConfig(rollout_steps=6, epochs=epochs, learning_rate=1e-3, value_coefficient=0.0,
                       entropy_coefficient=0.0, state_prediction_weight=0.0,
                       reward_prediction_weight=0.0, action_prediction_weight=0.0)
    free, _ = updated(policy, rollout, config)
    pulled, stats = updated(policy, rollout, replace(config, anchor_coefficient=10.0), anchor)
    assert stats.applied and stats.anchor_kl == pytest.approx(before, rel=1e-5)
    assert divergence(anchor, logits_on(pulled, rollout)) < min(
        before, divergence(anchor, logits_on(free, rollout)))


def test_an_anchor_equal_to_the_policy_adds_no_gradient():
    policy, rollout = collected()
    config = A2CConfig(rollout_steps=6)
    plain, _ = updated(policy, rollout, config)
    anchored, stats = updated(policy, rollout, A2CConfig(rollout_steps=6, anchor_coefficient=5.0),
                              logits_on(policy, rollout))
    assert stats.anchor_kl == pytest.approx(0.0, abs=1e-6)
    for name, tensor in weights(plain).items():
        torch.testing.assert_close(weights(anchored)[name], tensor, atol=1e-6, rtol=0)


def test_anchor_logits_of_the_wrong_shape_are_refused():
    policy, rollout = collected()
    with pytest.raises(RLError, match='anchor_logits has shape'):
        updated(policy, rollout, A2CConfig(rollout_steps=6, anchor_coefficient=1.0),
                torch.zeros(2, 2, 3))


def anchored_trainer(config):
    return Trainer(walk(count=4), build_policy('ma_ac_ar', SMALL, 3, seed=0), config, seed=0)


def test_the_trainer_keeps_no_anchor_when_the_penalty_is_off():
    trainer = anchored_trainer(A2CConfig(rollout_steps=6))
    assert trainer.anchor is None and trainer.step().update.anchor_kl is None


def test_the_trainers_anchor_is_the_moving_average_of_the_weights():
    trainer = anchored_trainer(A2CConfig(rollout_steps=6, anchor_coefficient=1.0,
                                         anchor_average=0.5))
    expected = weights(trainer.policy)
    for update in range(3):
        stats = trainer.step().update
        assert stats.applied and stats.anchor_kl is not None
        if update == 0:  # the anchor starts as a copy of the weights: nothing to resist yet
            assert stats.anchor_kl == pytest.approx(0.0, abs=1e-6)
        expected = {name: 0.5 * tensor + 0.5 * weights(trainer.policy)[name]
                    for name, tensor in expected.items()}
        for name, tensor in weights(trainer.anchor).items():
            torch.testing.assert_close(tensor, expected[name], atol=1e-6, rtol=0)
    assert not any(tensor.requires_grad for tensor in trainer.anchor.parameters())


@pytest.mark.parametrize('average', [1.0, 1.5, -0.1, float('nan')])
def test_an_anchor_average_outside_0_1_is_refused(average):
    with pytest.raises(RLError, match='anchor_average'):
        A2CConfig(anchor_average=average)
