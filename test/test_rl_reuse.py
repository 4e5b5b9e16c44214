"""Reusing a rollout (``epochs``, ``minibatches``): clipped surrogate, steps taken, all or none."""

import copy

from macn_nav.model import build_policy
from macn_nav.rl import a2c_update, A2CConfig, make_optimizer, RLError, Trainer
from macn_nav.rl.losses import actor_critic_terms, Targets
import pytest
# The small model and the real vector env of the recipe's tests (test/ is on the path).
from test_rl_recipe import SMALL, walk  # noqa: I100
import torch

ENVS = 4


def collected(variant='ma_ac_ar', steps=6):
    policy = build_policy(variant, SMALL, 3, seed=0)
    rollout, _ = Trainer(walk(count=ENVS), policy, A2CConfig(rollout_steps=steps),
                         seed=0).collect()
    return policy, rollout


def adam_steps(optimizer) -> int:
    return int(max(float(state['step']) for state in optimizer.state.values()))


@pytest.mark.parametrize('epochs, minibatches', [(1, 1), (3, 1), (1, 2), (2, 4)])
def test_each_pass_takes_one_step_per_minibatch(epochs, minibatches):
    policy, rollout = collected()
    config = A2CConfig(rollout_steps=6, epochs=epochs, minibatches=minibatches)
    optimizer = make_optimizer(policy, config)
    stats = a2c_update(policy, optimizer, rollout, config, torch.Generator().manual_seed(0))
    assert stats.applied and stats.skip_reason is None
    assert adam_steps(optimizer) == epochs * minibatches
    assert stats.state_prediction_loss is not None and stats.grad_norm > 0.0


def test_the_clipped_surrogate_has_a2cs_gradient_at_the_collecting_policy():
    torch.manual_seed(0)
    logits = torch.randn(5, 3, 4, requires_grad=True)
    values = torch.randn(5, 3, requires_grad=True)
    actions = torch.randint(0, 4, (5, 3))
    targets = Targets(torch.randn(5, 3), torch.randn(5, 3))
    config = A2CConfig()
    behaviour = torch.log_softmax(logits, -1).gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    plain = actor_critic_terms(logits, values, actions, targets, config)
    clipped = actor_critic_terms(logits, values, actions, targets, config, behaviour.detach())
    for mine, theirs in zip(plain[1:], clipped[1:]):  # value error and entropy
        torch.testing.assert_close(mine, theirs)
    gradient = torch.autograd.grad(plain[0], logits)[0]
    torch.testing.assert_close(torch.autograd.grad(clipped[0], logits)[0], gradient)


def test_the_surrogate_stops_pushing_once_the_ratio_leaves_the_clip_range():
    logits = torch.zeros(1, 1, 2, requires_grad=True)
    actions = torch.zeros(1, 1, dtype=torch.int64)
    targets = Targets(torch.zeros(1, 1), torch.ones(1, 1))  # A > 0
    far_below = torch.log(torch.tensor([[0.5 / 1.5]]))  # pi / pi_old = 1.5 > 1 + 0.2
    loss = actor_critic_terms(logits, torch.zeros(1, 1), actions, targets, A2CConfig(),
                              far_below)[0]
    assert float(loss) == pytest.approx(-1.2)
    assert torch.autograd.grad(loss, logits)[0].abs().max() == 0.0


@pytest.mark.parametrize('target_kl, expected_steps', [(0.0, 3), (1e-12, 1), (1e6, 3)])
def test_target_kl_stops_the_passes_once_the_policy_has_moved(target_kl, expected_steps):
    policy, rollout = collected()
    config = A2CConfig(rollout_steps=6, epochs=3, target_kl=target_kl)
    optimizer = make_optimizer(policy, config)
    stats = a2c_update(policy, optimizer, rollout, config)
    # The first step always runs (pi = pi_old); after it any change exceeds 1.5e-12.
    assert stats.applied and stats.reuse_steps == expected_steps
    assert adam_steps(optimizer) == expected_steps


def test_a_non_finite_step_undoes_the_whole_update():
    policy, rollout = collected()
    config = A2CConfig(rollout_steps=6, epochs=3)
    optimizer = make_optimizer(policy, config)
    a2c_update(policy, optimizer, rollout, config)  # the optimizer has state to protect
    weights = copy.deepcopy(policy.state_dict())
    moments = copy.deepcopy(optimizer.state_dict())
    calls = []

    def poison_the_second_step(gradient):
        calls.append(1)
        return gradient * float('nan') if len(calls) == 2 else gradient

    parameter = next(policy.parameters())
    handle = parameter.register_hook(poison_the_second_step)
    stats = a2c_update(policy, optimizer, rollout, config)
    handle.remove()
    assert not stats.applied and 'whole update undone' in stats.skip_reason
    for name, tensor in policy.state_dict().items():
        torch.testing.assert_close(tensor, weights[name], rtol=0, atol=0)
    assert adam_steps(optimizer) == 3
    for key, state in optimizer.state_dict()['state'].items():
        for name, value in state.items():
            torch.testing.assert_close(value, moments['state'][key][name], rtol=0, atol=0)


def test_minibatches_must_divide_the_environments():
    policy, rollout = collected()
    config = A2CConfig(rollout_steps=6, minibatches=3)
    with pytest.raises(RLError, match='minibatches .3. must divide .* 4 environments'):
        a2c_update(policy, make_optimizer(policy, config), rollout, config)


def test_a_sub_rollout_holds_the_chosen_environments_and_their_state():
    policy, rollout = collected(steps=3)
    index = torch.tensor([2, 0])
    part = rollout.envs(index)
    assert part.scans.shape == (4, 2, rollout.scans.shape[2])
    torch.testing.assert_close(part.actions, rollout.actions[:, index])
    torch.testing.assert_close(part.initial_state.controller.hidden,
                               rollout.initial_state.controller.hidden[index])
    torch.testing.assert_close(part.initial_state.access.link,
                               rollout.initial_state.access.link[index])


@pytest.mark.parametrize('settings', [{'epochs': 0}, {'minibatches': 1.5},
                                      {'epochs': True}, {'clip_range': 0.0},
                                      {'trace_decay': 1.5}, {'target_kl': -0.01}])
def test_reuse_settings_out_of_range_are_refused(settings):
    with pytest.raises(RLError):
        A2CConfig(**settings)
