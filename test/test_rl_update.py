"""A2C + AR update and trainer: gradients everywhere, guarded steps, determinism, env protocol."""

import gymnasium
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from macn_nav.model import build_policy, ModelConfig
from macn_nav.rl import (a2c_update, A2CConfig, make_optimizer, RLError, RolloutStorage,
                         Trainer)
from macn_nav.rl.losses import following_features
import numpy as np
import pytest
import torch

SMALL = ModelConfig(encoder_channels=4, feature_size=8, vi_iterations=2, controller_size=16,
                    memory_slots=8, word_size=4, read_heads=1, dense_size=16, auxiliary_size=8)
CONFIG = A2CConfig(rollout_steps=6, learning_rate=1e-3)
VARIANTS = ['ac', 'ac_ar', 'ma_ac', 'ma_ac_ar']
EPISODE = 4


class ScanWalk(gymnasium.Env):
    """A tiny real Gymnasium env: random scans, +1 for action 1, episodes of 4 steps."""

    observation_space = gymnasium.spaces.Box(0.0, 1.0, (100,), np.float32)
    action_space = gymnasium.spaces.Discrete(3)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.steps = 0
        return self.np_random.random(100, dtype=np.float32), {}

    def step(self, action):
        self.steps += 1
        scan = self.np_random.random(100, dtype=np.float32)
        return scan, float(action == 1), self.steps == EPISODE, False, {}


def vector_env(count=3, mode=AutoresetMode.SAME_STEP):
    return SyncVectorEnv([ScanWalk for _ in range(count)], autoreset_mode=mode)


@pytest.mark.parametrize('variant', VARIANTS)
def test_every_parameter_receives_gradient(variant):
    policy = build_policy(variant, SMALL, 3, seed=0)
    trainer = Trainer(vector_env(), policy, CONFIG, seed=0)
    stats = trainer.step().update
    assert stats.applied and stats.skip_reason is None
    for name, parameter in policy.named_parameters():
        assert parameter.grad is not None and bool(parameter.grad.abs().sum() > 0), name
    assert (stats.state_prediction_loss is not None) == variant.endswith('_ar')
    if variant.endswith('_ar'):
        assert 0.0 <= stats.mean_state_pseudo_reward <= 2.0
        assert stats.action_prediction_loss > 0


def test_gymnasium_final_observations_feed_the_auxiliary_tasks():
    env = vector_env()
    trainer = Trainer(env, build_policy('ma_ac_ar', SMALL, 3, seed=0), CONFIG, seed=0)
    rollout, episodes = trainer.collect()
    assert rollout.next_valid.all()
    assert rollout.dones.sum() == 3 and [episode.length for episode in episodes] == [EPISODE] * 3
    assert rollout.episode_starts[0].all() and rollout.episode_starts[EPISODE].all()
    # Where an episode ended, s_{t+1} is its last scan, not the next episode's first.
    assert not torch.equal(rollout.next_scans[EPISODE - 1], rollout.scans[EPISODE])
    torch.testing.assert_close(rollout.next_scans[EPISODE], rollout.scans[EPISODE + 1])
    rewards = rollout.rewards[:EPISODE].sum(0).tolist()
    assert sorted(rewards) == sorted(episode.total_reward for episode in episodes)


def test_next_states_reuse_the_unrolls_encodings_and_encode_only_final_scans():
    policy = build_policy('ma_ac_ar', SMALL, 3, seed=0)
    rollout, _ = Trainer(vector_env(), policy, CONFIG, seed=0).collect()
    features = policy.unroll(rollout.scans, rollout.initial_state,
                             rollout.episode_starts).features
    reused = following_features(policy, rollout, features)
    encoded = policy.encode(rollout.next_scans.flatten(0, 1)).view_as(reused)
    torch.testing.assert_close(reused, encoded, rtol=0, atol=1e-6)
    # The episode's last step has a final scan of its own, not the next episode's first.
    assert not torch.allclose(reused[EPISODE - 1], features[EPISODE])
    torch.testing.assert_close(reused[EPISODE], features[EPISODE + 1], rtol=0, atol=0)


def test_next_step_autoreset_environments_are_refused():
    with pytest.raises(RLError, match='same-step'):
        Trainer(vector_env(mode=AutoresetMode.NEXT_STEP), build_policy('ac', SMALL, 3), CONFIG)


def snapshot(policy, optimizer):
    weights = [parameter.detach().clone() for parameter in policy.parameters()]
    moments = {key: value.clone() for state in optimizer.state.values()
               for key, value in state.items()}
    return weights, moments


def assert_unchanged(before, after):
    for one, two in zip(before[0], after[0]):
        assert torch.equal(one, two)
    assert before[1].keys() == after[1].keys()
    for key in before[1]:
        assert torch.equal(before[1][key], after[1][key])


def test_non_finite_loss_is_skipped_and_reported():
    policy = build_policy('ma_ac_ar', SMALL, 3, seed=0)
    trainer = Trainer(vector_env(), policy, CONFIG, seed=0)
    trainer.step()
    rollout, _ = trainer.collect()
    poisoned = rollout._replace(rewards=rollout.rewards.clone().index_fill_(0,
                                                                            torch.tensor([2]),
                                                                            float('nan')))
    before = snapshot(policy, trainer.optimizer)
    stats = a2c_update(policy, trainer.optimizer, poisoned, CONFIG)
    assert not stats.applied and 'non-finite loss' in stats.skip_reason
    assert_unchanged(before, snapshot(policy, trainer.optimizer))
    assert a2c_update(policy, trainer.optimizer, rollout, CONFIG).applied


def test_non_finite_gradient_is_skipped_and_reported():
    policy = build_policy('ac', SMALL, 3, seed=0)
    trainer = Trainer(vector_env(), policy, CONFIG, seed=0)
    trainer.step()
    rollout, _ = trainer.collect()
    before = snapshot(policy, trainer.optimizer)
    # An overflow inside backward only: the forward pass and the loss stay finite.
    hook = policy.critic.weight.register_hook(lambda grad: grad * float('inf'))
    stats = a2c_update(policy, trainer.optimizer, rollout, CONFIG)
    hook.remove()
    assert not stats.applied and 'gradient' in stats.skip_reason
    assert np.isfinite(stats.total_loss)
    assert_unchanged(before, snapshot(policy, trainer.optimizer))


def train_weights(seed):
    policy = build_policy('ma_ac_ar', SMALL, 3, seed=seed)
    Trainer(vector_env(), policy, CONFIG, seed=seed).train(3)
    return [parameter.detach().clone() for parameter in policy.parameters()]


def test_same_seed_gives_identical_weights_after_updates():
    first, second, other = train_weights(4), train_weights(4), train_weights(5)
    assert all(torch.equal(one, two) for one, two in zip(first, second))
    assert not all(torch.equal(one, two) for one, two in zip(first, other))


def test_gradient_clipping_bounds_the_step():
    policy = build_policy('ac', SMALL, 3, seed=0)
    config = A2CConfig(rollout_steps=6, learning_rate=1e-3, max_grad_norm=1e-3)
    trainer = Trainer(vector_env(), policy, config, seed=0)
    stats = trainer.step().update
    clipped = torch.sqrt(sum(parameter.grad.square().sum() for parameter in policy.parameters()))
    assert stats.grad_norm > 1e-3
    assert float(clipped) == pytest.approx(1e-3, rel=1e-3)


def test_rollout_storage_checks_its_input():
    storage = RolloutStorage(steps=2, envs=2, beams=100)
    state = build_policy('ac', SMALL, 3).initial_state(2)
    with pytest.raises(RLError):
        storage.append([0, 0], [0, 0], np.zeros((2, 100)), [False, False])
    with pytest.raises(RLError, match='shape'):
        storage.begin(state, np.zeros((3, 100)), [True, True])
    storage.begin(state, np.zeros((2, 100)), [True, True])
    with pytest.raises(RLError, match='normalised'):
        storage.append([0, 0], [0, 0], np.full((2, 100), 2.0), [False, False])
    with pytest.raises(RLError, match='of 2 steps'):
        storage.rollout()


def test_config_rejects_bad_values():
    for bad in ({'rollout_steps': 0}, {'discount': 0.0}, {'learning_rate': -1.0},
                {'entropy_coefficient': float('nan')}):
        with pytest.raises(RLError):
            A2CConfig(**bad)
    assert A2CConfig.from_dict(A2CConfig().to_dict()) == A2CConfig()
    defaults = A2CConfig()
    assert (defaults.rollout_steps, defaults.discount, defaults.learning_rate) == (30, 0.95, 1e-4)
    assert (defaults.value_coefficient, defaults.entropy_coefficient) == (0.5, 0.01)
    assert make_optimizer(build_policy('ac', SMALL, 3), defaults).defaults['lr'] == 1e-4


def test_trainer_counts_progress_and_restores_counters():
    trainer = Trainer(vector_env(), build_policy('ac', SMALL, 3, seed=0), CONFIG, seed=0)
    history = trainer.train(2)
    assert trainer.counters == {'updates': 2, 'env_steps': 2 * CONFIG.rollout_steps * 3}
    assert history[-1].env_steps == trainer.env_steps
    trainer.restore_counters({'updates': 40, 'env_steps': 7200})
    assert trainer.step().env_steps == 7200 + CONFIG.rollout_steps * 3
    assert trainer.counters['updates'] == 41


def always_two(observations):
    return np.full(len(observations), 2)


def test_the_imitation_term_is_the_cross_entropy_to_the_expert_and_drives_the_policy_to_it():
    config = A2CConfig(rollout_steps=6, learning_rate=3e-3, imitation_weight=5.0,
                       entropy_coefficient=0.0)
    policy = build_policy('ma_ac_ar', SMALL, 3, seed=0)
    trainer = Trainer(vector_env(), policy, config, seed=0, expert=always_two)
    rollout, _ = trainer.collect()
    assert rollout.expert_actions.shape == rollout.actions.shape
    assert bool((rollout.expert_actions == 2).all())
    unroll = policy.unroll(rollout.scans, rollout.initial_state, rollout.episode_starts)
    expected = torch.nn.functional.cross_entropy(unroll.logits[:-1].flatten(0, 1),
                                                 torch.full((6 * 3,), 2))
    first = a2c_update(policy, trainer.optimizer, rollout, config)
    assert first.imitation_loss == pytest.approx(float(expected.detach()), rel=1e-5)
    history = trainer.train(40)
    assert history[-1].update.imitation_loss < 0.5 * first.imitation_loss
    assert history[-1].update.expert_agreement == 1.0


def test_without_an_expert_or_its_weight_the_update_has_no_imitation_term():
    policy = build_policy('ac', SMALL, 3, seed=0)
    assert Trainer(vector_env(), policy, CONFIG, seed=0).step().update.imitation_loss is None
    unweighted = Trainer(vector_env(), policy, CONFIG, seed=0, expert=always_two).step()
    assert unweighted.update.imitation_loss is None and unweighted.update.applied


def test_expert_labels_come_with_every_step_of_a_rollout_or_none():
    storage = RolloutStorage(steps=2, envs=2, beams=100)
    storage.begin(build_policy('ac', SMALL, 3).initial_state(2), np.zeros((2, 100)),
                  [True, True])
    storage.append([0, 0], [0, 0], np.zeros((2, 100)), [False, False], expert_actions=[1, 1])
    with pytest.raises(RLError, match='every step'):
        storage.append([0, 0], [0, 0], np.zeros((2, 100)), [False, False])


def test_the_reward_scale_multiplies_the_rewards_in_the_returns():
    trainer = Trainer(vector_env(), build_policy('ac', SMALL, 3, seed=0), CONFIG, seed=0)
    rollout, _ = trainer.collect()
    rollout = rollout._replace(rewards=torch.ones_like(rollout.rewards))
    returns = {}
    for scale in (0.0, 1.0, 2.0):
        policy = build_policy('ac', SMALL, 3, seed=0)
        config = A2CConfig(rollout_steps=6, learning_rate=1e-3, reward_scale=scale)
        returns[scale] = a2c_update(policy, make_optimizer(policy, config), rollout,
                                    config).mean_return
    # The bootstrap term is the same for all three, the reward sums scale linearly.
    assert returns[2.0] - returns[1.0] == pytest.approx(returns[1.0] - returns[0.0], rel=1e-5)
    assert returns[1.0] - returns[0.0] > 1.0


def test_demonstrating_environments_execute_the_expert_action_and_record_it():
    policy = build_policy('ac', SMALL, 3, seed=0)
    trainer = Trainer(vector_env(), policy, CONFIG, seed=0, expert=always_two,
                      demonstrating=lambda: np.array([True, False, True]))
    rollout, _ = trainer.collect()
    assert bool((rollout.actions[:, [0, 2]] == 2).all())
    assert not bool((rollout.actions[:, 1] == 2).all())
    assert bool((rollout.expert_actions == 2).all())
