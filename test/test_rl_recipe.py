"""The named deviations of the training recipe from the paper, each checked on its own."""

import copy

from gymnasium.vector import AutoresetMode, SyncVectorEnv
from macn_nav.model import build_policy, ModelConfig
from macn_nav.model.policy import orthogonal_initialise
from macn_nav.rl import a2c_update, A2CConfig, make_optimizer, n_step_returns, RLError, Trainer
from macn_nav.rl.losses import auxiliary_terms
from macn_nav.training.settings import TrainError, TrainSettings
import numpy as np
import pytest
from sim_bridge.env import ScarabNavEnv
# The tiny real Gymnasium env of the update's tests (test/ is on the path).
from test_rl_update import EPISODE as CAP, ScanWalk  # noqa: I100
import torch

SMALL = ModelConfig(encoder_channels=4, feature_size=8, vi_iterations=2, controller_size=16,
                    memory_slots=8, word_size=4, read_heads=1, dense_size=16, auxiliary_size=8)
GAMMA = 0.9


class CappedWalk(ScanWalk):
    """ScanWalk whose 4-step episodes are cut by a step cap (truncated), or end (terminal)."""

    def __init__(self, terminal=False):
        self.terminal = terminal

    def step(self, action):
        scan, reward, end, _, info = super().step(action)
        return scan, reward, end and self.terminal, end and not self.terminal, info


def walk(terminal=False, count=3):
    return SyncVectorEnv([lambda: CappedWalk(terminal) for _ in range(count)],
                         autoreset_mode=AutoresetMode.SAME_STEP)


def test_a_cut_adds_the_discounted_value_of_the_state_it_left():
    rewards = torch.tensor([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]])
    dones = torch.tensor([[False, False], [True, True], [False, False]])
    cut = torch.tensor([[0.0, 0.0], [5.0, 0.0], [0.0, 0.0]])  # env 0 cut, env 1 terminated
    returns = n_step_returns(rewards, dones, torch.tensor([10.0, 10.0]), GAMMA, cut)
    g = GAMMA
    expected = torch.tensor([[1 + g * (1 + g * 5), 1 + g],
                             [1 + g * 5, 1.0],
                             [1 + g * 10, 1 + g * 10]])
    torch.testing.assert_close(returns, expected)


def test_truncated_episodes_carry_the_critics_value_of_their_final_scan():
    config = A2CConfig(rollout_steps=6, bootstrap_truncation=True)
    policy = build_policy('ma_ac', SMALL, 3, seed=0)
    rollout, _ = Trainer(walk(), policy, config, seed=0).collect()
    values = rollout.truncation_values
    assert values is not None and values.shape == (6, 3)
    assert bool((values[CAP - 1] != 0).all())
    others = torch.ones(6, dtype=torch.bool)
    others[CAP - 1] = False
    assert bool((values[others] == 0).all())
    # The value is the critic's on the final scan, from the state that scan would meet.
    state = policy.initial_state(3)
    for step in range(CAP):
        state = policy.act(rollout.scans[step], state, rollout.episode_starts[step]).state
    final = policy.act(rollout.next_scans[CAP - 1], state, False).values
    torch.testing.assert_close(values[CAP - 1], torch.from_numpy(final))


def test_terminated_episodes_and_the_paper_setting_bootstrap_nothing():
    bootstrapping = A2CConfig(rollout_steps=6, bootstrap_truncation=True)
    rollout, _ = Trainer(walk(terminal=True), build_policy('ac', SMALL, 3, seed=0),
                         bootstrapping, seed=0).collect()
    assert bool((rollout.truncation_values == 0).all())
    rollout, _ = Trainer(walk(), build_policy('ac', SMALL, 3, seed=0),
                         A2CConfig(rollout_steps=6), seed=0).collect()
    assert rollout.truncation_values is None


def updated(policy, rollout, **settings):
    policy = copy.deepcopy(policy)
    config = A2CConfig(rollout_steps=6, **settings)
    return a2c_update(policy, make_optimizer(policy, config), rollout, config)


@pytest.fixture
def uniform_policy_and_rollout():
    policy = build_policy('ma_ac_ar', SMALL, 3, seed=0)
    rollout, _ = Trainer(walk(terminal=True), policy, A2CConfig(rollout_steps=6),
                         seed=0).collect()
    with torch.no_grad():
        policy.actor.weight.zero_()
        policy.actor.bias.zero_()
    return policy, rollout


def test_normalised_advantages_have_zero_mean(uniform_policy_and_rollout):
    # Under a uniform policy every log pi(a_t) is -log 3, so the policy loss is
    # log 3 times the mean advantage: zero once the advantages are standardised.
    policy, rollout = uniform_policy_and_rollout
    plain = updated(policy, rollout)
    normalised = updated(policy, rollout, normalize_advantages=True)
    assert abs(plain.policy_loss) > 1e-3
    assert normalised.policy_loss == pytest.approx(0.0, abs=1e-6)
    assert normalised.value_loss == pytest.approx(plain.value_loss)


def test_per_feature_state_prediction_is_the_sum_over_the_feature_count(
        uniform_policy_and_rollout):
    policy, rollout = uniform_policy_and_rollout
    summed = updated(policy, rollout)
    mean = updated(policy, rollout, state_prediction_per_feature=True)
    assert mean.state_prediction_loss == pytest.approx(
        summed.state_prediction_loss / SMALL.feature_size, rel=1e-5)
    assert 0.0 <= mean.mean_state_pseudo_reward <= 2.0


def test_scaled_reward_prediction_predicts_the_reward_the_returns_use(
        uniform_policy_and_rollout):
    policy, rollout = uniform_policy_and_rollout
    with torch.no_grad():  # RP then predicts 0, and L_RP = 1/2 r^2 on average
        policy.auxiliary.reward_prediction[-1].weight.zero_()
        policy.auxiliary.reward_prediction[-1].bias.zero_()
    squared = float((0.5 * rollout.rewards ** 2).mean())
    assert squared > 0
    raw = updated(policy, rollout, reward_scale=0.01)
    scaled = updated(policy, rollout, reward_scale=0.01, reward_prediction_scaled=True)
    assert raw.reward_prediction_loss == pytest.approx(squared, rel=1e-5)
    assert scaled.reward_prediction_loss == pytest.approx(squared * 0.01 ** 2, rel=1e-5)


@pytest.mark.parametrize('variant', ['ac', 'ma_ac_ar'])
def test_orthogonal_initialisation_starts_near_uniform_with_the_forget_gate_open(variant):
    policy = build_policy(variant, SMALL, 5, seed=0)
    orthogonal_initialise(policy)
    scans = torch.rand(64, 100, generator=torch.Generator().manual_seed(0))
    result = policy.act(scans, policy.initial_state(64), True)
    assert np.abs(result.probabilities - 0.2).max() < 0.01
    cell = policy.core.controller if policy.variant.memory else policy.core
    hidden = cell.hidden_size
    assert bool((cell.bias_ih[hidden:2 * hidden] == 1.0).all())
    assert bool((policy.dense[0].bias == 0).all()) and bool((policy.critic.bias == 0).all())
    weight = policy.dense[0].weight
    rows = weight @ weight.T  # orthogonal rows at gain sqrt(2)
    torch.testing.assert_close(rows, 2.0 * torch.eye(weight.shape[0]), atol=1e-4, rtol=0)


def test_a_collision_step_earns_the_collision_reward():
    env = ScarabNavEnv('circuit', collision_reward=-100.0)
    env.reset(seed=0)
    while True:
        _, reward, terminated, truncated, info = env.step(2)  # straight into the north wall
        if terminated or truncated:
            break
    assert info['outcome'] == 'collision' and reward == -100.0
    env.close()


@pytest.mark.parametrize('step_reward', [1.0, 0.0, -0.5])
def test_every_step_alive_earns_the_step_reward(step_reward):
    env = ScarabNavEnv('circuit', collision_reward=-100.0, step_reward=step_reward)
    env.reset(seed=0)
    rewards = []
    while True:
        _, reward, terminated, truncated, info = env.step(2)
        rewards.append(reward)
        if terminated or truncated:
            break
    assert len(rewards) > 2 and rewards[:-1] == [step_reward] * (len(rewards) - 1)
    assert rewards[-1] == -100.0
    env.close()


def test_the_recipe_settings_refuse_what_they_cannot_use():
    with pytest.raises(RLError, match='normalize_advantages must be true or false'):
        A2CConfig(normalize_advantages=1)
    with pytest.raises(TrainError, match='initialisation'):
        TrainSettings(initialisation='xavier')
    for bad in (5.0, float('nan'), True, '-1'):
        with pytest.raises(TrainError, match='collision_reward'):
            TrainSettings(collision_reward=bad)
    with pytest.raises(Exception, match='collision_reward'):
        ScarabNavEnv('circuit', collision_reward=float('-inf'))
    for bad in (2e3, float('nan'), False, '1'):
        with pytest.raises(TrainError, match='step_reward'):
            TrainSettings(step_reward=bad)
        with pytest.raises(Exception, match='step_reward'):
            ScarabNavEnv('circuit', step_reward=bad)


def test_centred_pseudo_rewards_keep_their_differences_and_lose_their_mean():
    policy = build_policy('ac_ar', SMALL, 3, seed=0)
    rollout, _ = Trainer(walk(), policy, A2CConfig(rollout_steps=6), seed=0).collect()
    features = policy.unroll(rollout.scans, rollout.initial_state,
                             rollout.episode_starts).features
    plain, _, _ = auxiliary_terms(policy, rollout, features, A2CConfig())
    centred, _, _ = auxiliary_terms(policy, rollout, features,
                                    A2CConfig(centre_pseudo_rewards=True))
    valid = rollout.next_valid
    assert bool((plain[valid] > 0).all())  # the paper's pseudo-rewards: a bonus on every step
    assert float(centred[valid].mean()) == pytest.approx(0.0, abs=1e-6)
    torch.testing.assert_close(centred[valid], plain[valid] - plain[valid].mean())
    assert bool((centred[~valid] == 0).all())
