"""n-step returns with bootstrap and episode ends; bounded pseudo-rewards without gradient."""

from macn_nav.model.auxiliary import bounded_pseudo_reward, OUT_OF_BOUND_PSEUDO_REWARD
from macn_nav.rl import n_step_returns, RLError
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


def _classic_gae(rewards, dones, values, bootstrap, gamma, lam):
    """GAE as Schulman et al. write it: advantages from TD errors, plus V(s_t)."""
    steps = len(rewards)
    next_values = values[1:] + [bootstrap]
    advantage, returns = 0.0, [0.0] * steps
    for t in reversed(range(steps)):
        alive = 0.0 if dones[t] else 1.0
        delta = rewards[t] + gamma * alive * next_values[t] - values[t]
        advantage = delta + gamma * lam * alive * advantage
        returns[t] = advantage + values[t]
    return returns


@pytest.mark.parametrize('lam', [0.0, 0.5, 0.95])
def test_lambda_returns_equal_classic_gae_plus_value(lam):
    rewards, dones = [1.0, 2.0, 500.0, 1.0, 3.0], [False, False, True, False, False]
    values, bootstrap = [4.0, -1.0, 2.5, 7.0, 0.5], 6.0
    returns = n_step_returns(torch.tensor(rewards).view(5, 1), torch.tensor(dones).view(5, 1),
                             torch.tensor([bootstrap]), GAMMA,
                             values=torch.tensor(values).view(5, 1), trace_decay=lam)
    expected = _classic_gae(rewards, dones, values, bootstrap, GAMMA, lam)
    torch.testing.assert_close(returns[:, 0], torch.tensor(expected))


def test_lambda_one_is_the_n_step_return_and_lambda_zero_the_td_target():
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    dones = torch.zeros(3, 1, dtype=torch.bool)
    values = torch.tensor([[5.0], [6.0], [7.0]])
    bootstrap = torch.tensor([10.0])
    torch.testing.assert_close(
        n_step_returns(rewards, dones, bootstrap, GAMMA, values=values, trace_decay=1.0),
        n_step_returns(rewards, dones, bootstrap, GAMMA))
    td = n_step_returns(rewards, dones, bootstrap, GAMMA, values=values, trace_decay=0.0)
    torch.testing.assert_close(td[:, 0], torch.tensor([1 + GAMMA * 6, 2 + GAMMA * 7,
                                                      3 + GAMMA * 10]))


def test_lambda_returns_refuse_a_decay_outside_zero_one_or_missing_values():
    rewards, dones = torch.ones(2, 1), torch.zeros(2, 1, dtype=torch.bool)
    with pytest.raises(RLError, match='trace_decay'):
        n_step_returns(rewards, dones, torch.zeros(1), GAMMA, values=torch.zeros(2, 1),
                       trace_decay=1.5)
    with pytest.raises(RLError, match='need the values'):
        n_step_returns(rewards, dones, torch.zeros(1), GAMMA, trace_decay=0.9)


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
