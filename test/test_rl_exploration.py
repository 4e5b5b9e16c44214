"""Persistent sampling (A2CConfig.exploration_persistence): pi per step, held noise across."""

from gymnasium.vector import AutoresetMode, SyncVectorEnv
from macn_nav.model import build_policy
from macn_nav.rl import A2CConfig, RLError, Trainer
from macn_nav.rl.exploration import PersistentSampler
import numpy as np
import pytest
# The tiny real Gymnasium env and model of the recipe's tests (test/ is on the path).
from test_rl_recipe import CappedWalk, SMALL  # noqa: I100

PI = np.array([0.1, 0.2, 0.3, 0.4])


def fraction_repeated(actions: np.ndarray) -> float:
    """Share of steps (rows: time) whose action equals the step before's, per env."""
    return float((actions[1:] == actions[:-1]).mean())


def played(sampler, probabilities, steps):
    starts = np.zeros(len(probabilities), dtype=bool)
    return np.stack([sampler.choose(probabilities, starts) for _ in range(steps)])


def test_each_fresh_draw_is_a_sample_of_pi():
    envs = 40_000
    sampler = PersistentSampler(envs, len(PI), persistence=10.0, seed=1)
    actions = sampler.choose(np.tile(PI, (envs, 1)), np.ones(envs, dtype=bool))
    frequencies = np.bincount(actions, minlength=len(PI)) / envs
    # four standard errors of a binomial share
    assert np.all(np.abs(frequencies - PI) < 4 * np.sqrt(PI * (1 - PI) / envs))


def test_held_noise_keeps_the_action_of_a_uniform_policy_for_persistence_steps():
    envs, actions = 500, 5
    uniform = np.full((envs, actions), 1.0 / actions)
    for persistence in (1.0, 10.0):
        sampler = PersistentSampler(envs, actions, persistence, seed=2)
        repeated = fraction_repeated(played(sampler, uniform, 200))
        # a redraw (probability 1 / persistence) repeats by chance 1 / A of the time
        expected = 1 - 1 / persistence + 1 / (persistence * actions)
        assert repeated == pytest.approx(expected, abs=0.02)


def test_a_decisive_policy_is_followed_and_an_impossible_action_never_taken():
    envs = 2_000
    decisive = np.tile([0.0, 0.005, 0.99, 0.005], (envs, 1))
    actions = played(PersistentSampler(envs, 4, persistence=50.0, seed=3), decisive, 20)
    assert not (actions == 0).any()
    assert (actions == 2).mean() == pytest.approx(0.99, abs=0.01)


def test_episode_starts_redraw_the_noise_of_those_envs_only():
    sampler = PersistentSampler(3, 4, persistence=1e9, seed=4)
    held = sampler.noise.copy()
    sampler.choose(np.tile(PI, (3, 1)), np.array([False, True, False]))
    assert np.array_equal(sampler.noise[[0, 2]], held[[0, 2]])
    assert not np.array_equal(sampler.noise[1], held[1])


def test_bad_persistence_and_shapes_are_refused():
    for bad in (0.5, 0.0, -3.0, float('nan')):
        with pytest.raises(RLError, match='persistence'):
            PersistentSampler(2, 4, bad)
        with pytest.raises(RLError, match='exploration_persistence'):
            A2CConfig(exploration_persistence=bad)
    with pytest.raises(RLError, match='probabilities must be'):
        PersistentSampler(2, 4, 5.0).choose(np.full((3, 4), 0.25), np.zeros(3, dtype=bool))


def test_the_trainer_drives_with_held_noise_only_when_asked():
    def rollout_actions(persistence):
        env = SyncVectorEnv([lambda: CappedWalk() for _ in range(8)],
                            autoreset_mode=AutoresetMode.SAME_STEP)
        policy = build_policy('ac', SMALL, 3, seed=0)  # near uniform before any update
        trainer = Trainer(env, policy, A2CConfig(rollout_steps=40,
                                                 exploration_persistence=persistence), seed=0)
        assert (trainer.sampler is None) == (persistence == 1.0)
        return trainer.collect()[0].actions.numpy()
    # 3 actions: independent samples repeat ~1/3 of the time, held noise ~0.93 of it
    assert fraction_repeated(rollout_actions(1.0)) < 0.5
    assert fraction_repeated(rollout_actions(10.0)) > 0.8
