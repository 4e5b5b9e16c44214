"""n-step returns with bootstrap and episode ends; bounded pseudo-rewards without gradient."""

from macn_nav.model.auxiliary import bounded_pseudo_reward, OUT_OF_BOUND_PSEUDO_REWARD
from macn_nav.rl import n_step_returns
import pytest
import torch

GAMMA = 0.95


def test_returns_without_episode_end_bootstrap_from_the_last_value():
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    dones = torch.zeros(3, 1, dtype=torch.bool)
    returns = n_step_returns(rewards, dones, torch.tensor([10.0]), GAMMA)
    expected = [1 + GAMMA * 2 + GAMMA ** 2 * 3 + GAMMA ** 3 * 10,
                2 + GAMMA * 3 + GAMMA ** 2 * 10,
                3 + GAMMA * 10]
    torch.testing.assert_close(returns[:, 0], torch.tensor(expected))


def test_episode_end_inside_the_window_cuts_rewards_and_bootstrap():
    # Env 0 ends its episode at step 1, env 1 at the last step, env 2 never.
    rewards = torch.tensor([[1.0, 1.0, 1.0], [500.0, 1.0, 1.0], [1.0, 1000.0, 1.0],
                            [1.0, 1.0, 1.0]])
    dones = torch.zeros(4, 3, dtype=torch.bool)
    dones[1, 0] = True
    dones[3, 1] = True
    bootstrap = torch.tensor([7.0, 8.0, 9.0])
    returns = n_step_returns(rewards, dones, bootstrap, GAMMA)
    g = GAMMA
    expected = torch.tensor([
        [1 + g * 500, 1 + g + g ** 2 * 1000 + g ** 3, 1 + g + g ** 2 + g ** 3 + g ** 4 * 9],
        [500, 1 + g * 1000 + g ** 2 * 1, 1 + g + g ** 2 + g ** 3 * 9],
        [1 + g * 1 + g ** 2 * 7, 1000 + g * 1, 1 + g + g ** 2 * 9],
        [1 + g * 7, 1, 1 + g * 9],
    ])
    torch.testing.assert_close(returns, expected)


def test_returns_carry_no_gradient():
    bootstrap = torch.tensor([1.0], requires_grad=True)
    returns = n_step_returns(torch.ones(2, 1), torch.zeros(2, 1, dtype=torch.bool), bootstrap,
                             GAMMA)
    assert not returns.requires_grad


@pytest.mark.parametrize('loss, expected', [(0.0, 0.0), (0.7, 0.7), (2.0, 2.0), (2.01, 1.5),
                                            (40.0, 1.5), (-2.0, -2.0), (-3.0, 1.5)])
def test_pseudo_reward_is_the_loss_inside_the_bound_else_one_and_a_half(loss, expected):
    reward = bounded_pseudo_reward(torch.tensor([loss]), bound=2.0)
    assert float(reward) == pytest.approx(expected)
    assert OUT_OF_BOUND_PSEUDO_REWARD == 1.5


def test_pseudo_reward_carries_no_gradient():
    prediction = torch.tensor([0.3, 5.0], requires_grad=True)
    loss = 0.5 * (prediction - 1.0) ** 2
    reward = bounded_pseudo_reward(loss, bound=2.0)
    assert not reward.requires_grad
    torch.testing.assert_close(reward, torch.tensor([0.245, 1.5]))
