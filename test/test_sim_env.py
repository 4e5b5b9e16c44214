"""Gymnasium envs: episode ends and rewards, determinism, vector form, worlds' navigability."""

import gymnasium as gym
from gymnasium.utils.env_checker import check_env
from macn_nav.goal import goal_reached
import numpy as np
import pytest
import sim_bridge
from sim_bridge.env import ScarabNavEnv, VectorScarabEnv
from sim_bridge.episodes import EpisodeBatch
from sim_bridge.geometry import SimError
from sim_bridge.randomization import get_randomization, Randomization
from sim_bridge.render import save_png
from sim_bridge.scripted import DEMOS, run_demo

STRAIGHT, HARD_LEFT = 2, 4


@pytest.mark.parametrize('env_id', sorted(sim_bridge.ENV_IDS))
def test_check_env_passes_for_every_registered_id(env_id):
    env = gym.make(env_id, render_mode='rgb_array')
    check_env(env.unwrapped, skip_render_check=False)
    observation, info = env.reset(seed=0)
    assert observation.shape == (100,) and observation.dtype == np.float32
    assert set(info) >= {'pose', 'ranges', 'outcome'} and info['ranges'].shape == (100,)
    env.close()


def _run(env, actions, seed, options=None):
    observation, info = env.reset(seed=seed, options=options)
    observations, poses = [observation], [info['pose']]
    for action in actions:
        observation, _, terminated, truncated, info = env.step(int(action))
        observations.append(observation)
        poses.append(info['pose'])
        if terminated or truncated:
            break
    return np.array(observations), np.array(poses)


@pytest.mark.parametrize('randomization', ['nominal', 'reality_gap'])
def test_same_seed_and_actions_give_identical_observations_and_poses(randomization):
    actions = np.random.default_rng(0).integers(0, 5, size=120)
    runs = []
    for _ in range(2):
        env = ScarabNavEnv('circuit2', randomization=randomization, random_start=True)
        runs.append(_run(env, actions, seed=11))
        env.close()
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    env = ScarabNavEnv('circuit2', randomization=randomization, random_start=True)
    other = _run(env, actions, seed=12)
    assert not np.array_equal(other[1][0], runs[0][1][0])  # another seed, another start


def test_collision_ends_the_episode_with_no_reward_on_that_step():
    env = ScarabNavEnv('circuit')
    env.reset(seed=0)
    total, steps = 0.0, 0
    while True:
        _, reward, terminated, truncated, info = env.step(STRAIGHT)
        total, steps = total + reward, steps + 1
        if terminated or truncated:
            break
    assert terminated and not truncated and info['outcome'] == 'collision' and reward == 0.0
    assert total == steps - 1
    # The north wall's inner face is at y = 5.7: stopped by the beam threshold or contact.
    assert 5.7 - 0.15 - 0.05 < info['pose'][1] < 5.7
    with pytest.raises(SimError, match='reset'):
        env.step(STRAIGHT)


def test_goal_ends_the_episode_with_the_goal_reward():
    env = ScarabNavEnv('circuit')
    env.reset(seed=0, options={'start': (4.0, 5.0, 0.0)})  # 0.5 m west of the goal disc's rim
    rewards = []
    while True:
        _, reward, terminated, truncated, info = env.step(STRAIGHT)
        rewards.append(reward)
        if terminated or truncated:
            break
    assert info['outcome'] == 'goal' and terminated and not truncated
    assert rewards[-1] == 1.0 + 500.0 and all(reward == 1.0 for reward in rewards[:-1])
    assert len(rewards) == 26  # 0.5 m at 0.02 m per step, the rim reached on step 26
    assert goal_reached(info['pose'], env.world.goal)


def test_circuit2_goal_is_worth_1000():
    env = ScarabNavEnv('circuit2')
    env.reset(seed=0, options={'start': (3.3, 2.5, 0.0)})
    for _ in range(10):
        _, reward, terminated, _, info = env.step(STRAIGHT)
        if terminated:
            break
    assert info['outcome'] == 'goal' and reward == 1001.0


def test_timeout_truncates_after_max_steps():
    env = ScarabNavEnv('circuit', max_steps=40)
    env.reset(seed=0)
    for step in range(40):
        _, reward, terminated, truncated, info = env.step(HARD_LEFT)  # 0.2 m circles in place
        assert reward == 1.0 and not terminated
        assert truncated == (step == 39)
    assert info['outcome'] == 'timeout' and info['steps'] == 40


def test_bookshelf_is_present_in_40_percent_of_seeded_resets():
    batch = EpisodeBatch('circuit2')
    present = 0
    for seed in range(1000):
        batch.rngs[0] = np.random.default_rng(seed)
        present += batch.reset_one(0)[1]['blocker']
    assert 350 <= present <= 450
    batch.close()


@pytest.mark.parametrize('name', sorted(DEMOS))
def test_scripted_controllers_reach_every_goal_within_the_step_cap(name):
    """Navigability: circuit by plain wall following, circuit2 both ways, levine_world."""
    demo = DEMOS[name]
    env = ScarabNavEnv(demo.world)
    info, total = run_demo(env, demo)
    assert info['outcome'] == 'goal', info
    assert total == info['steps'] + env.world.goal_reward
    limits = {'circuit': 350, 'circuit2': 250, 'circuit2_blocked': 400, 'levine_world': 480}
    assert info['steps'] < limits[name]
    env.close()


def test_vector_env_matches_single_envs_and_resets_itself():
    vector = VectorScarabEnv('circuit2', num_envs=3, random_start=True, max_steps=60)
    observations, infos = vector.reset(seed=5)
    singles = [ScarabNavEnv('circuit2', random_start=True, max_steps=60) for _ in range(3)]
    firsts = [env.reset(seed=5 + index)[0] for index, env in enumerate(singles)]
    np.testing.assert_array_equal(observations, np.stack(firsts))
    actions = np.random.default_rng(1).integers(0, 5, size=(60, 3))
    same, ended_any = np.ones(3, dtype=bool), 0
    for row in actions:
        observations, rewards, terminated, truncated, infos = vector.step(row)
        assert observations.shape == (3, 100) and rewards.shape == terminated.shape == (3,)
        ended = terminated | truncated
        for index in np.flatnonzero(same & ~ended):
            np.testing.assert_array_equal(observations[index],
                                          singles[index].step(int(row[index]))[0])
        for index in np.flatnonzero(ended):
            ended_any += 1
            assert infos[index]['outcome'] in ('goal', 'collision', 'timeout')
            assert infos[index]['final_observation'].shape == (100,)
            assert infos[index]['reset_info']['steps'] == 0
        same &= ~ended
    assert ended_any >= 3  # by step 60 every env has ended at least once (timeout)


def test_reality_gap_changes_the_motion_and_nominal_does_not():
    actions = [STRAIGHT] * 30 + [HARD_LEFT] * 10
    poses = {}
    for name in ('nominal', 'reality_gap'):
        poses[name] = _run(ScarabNavEnv('circuit', randomization=name), actions, seed=3)[1]
    nominal = poses['nominal']
    assert nominal[30][1] - nominal[0][1] == pytest.approx(0.6, abs=1e-9)  # 30 x 0.02 m
    assert np.abs(poses['reality_gap'][-1] - nominal[-1]).max() > 0.05
    assert get_randomization('reality_gap').command_latency == (1, 1)
    with pytest.raises(SimError, match='unknown randomization'):
        get_randomization('perfect')


def test_bad_input_raises_sim_error():
    env = ScarabNavEnv('circuit')
    env.reset(seed=0)
    for action in (5, -1, 1.5, 'left'):
        with pytest.raises(SimError):
            env.step(action)
    with pytest.raises(SimError, match='unknown world'):
        ScarabNavEnv('moon')
    with pytest.raises(SimError, match='unknown reset options'):
        env.reset(options={'goal': 1})


def test_render_draws_the_trajectory(tmp_path):
    env = ScarabNavEnv('circuit', render_mode='rgb_array')
    env.reset(seed=0)
    before = env.render()
    for _ in range(50):
        env.step(STRAIGHT)
    after = env.render()
    assert before.shape == after.shape and before.dtype == np.uint8
    assert (np.abs(after.astype(int) - before.astype(int)).sum(axis=2) > 0).sum() > 20
    path = save_png(tmp_path / 'circuit.png', env.world, env.trajectory)
    assert path.stat().st_size < 200_000


@pytest.mark.parametrize('world', ['circuit', 'circuit2', 'levine_world', 'lab'])
def test_randomised_starts_are_collision_free(world):
    batch = EpisodeBatch(world, random_start=True)
    poses = []
    for seed in range(150):
        batch.rngs[0] = np.random.default_rng(seed)
        poses.append(batch.reset_one(0, {'blocker': True})[1]['pose'])
    poses = np.array(poses)
    assert np.ptp(poses, axis=0).min() > 0.05  # they do vary, in x or y and in heading
    clear = [batch.sim.scan(pose[None]).min() >= batch.robot.collision_range
             and not batch.sim.contacts(pose[None])[0] for pose in poses]
    assert all(clear)
    batch.close()


def test_command_latency_delays_the_motion_by_whole_steps():
    late = Randomization(command_latency=(2, 2))
    poses = {}
    for name, randomization in (('now', 'nominal'), ('late', late)):
        env = ScarabNavEnv('circuit', randomization=randomization)
        poses[name] = _run(env, [HARD_LEFT] * 6, seed=0)[1]
    np.testing.assert_array_equal(poses['late'][:3], np.repeat(poses['now'][:1], 3, axis=0))
    np.testing.assert_allclose(poses['late'][3:], poses['now'][1:5], atol=1e-12)


def test_scan_latency_noise_and_dropouts_reach_the_observation():
    env = ScarabNavEnv('circuit', randomization=Randomization(scan_latency=(1, 1)))
    first, _ = env.reset(seed=0)
    delayed, *_ = env.step(STRAIGHT)
    np.testing.assert_array_equal(delayed, first)  # one step late: still the start scan
    blind = ScarabNavEnv('circuit', randomization=Randomization(dropout=1.0))
    observation, info = blind.reset(seed=0)
    assert np.all(observation == 1.0) and np.all(info['ranges'] == np.inf)
    noisy = ScarabNavEnv('circuit', randomization=Randomization(scan_noise=0.05))
    clean = ScarabNavEnv('circuit')
    difference = noisy.reset(seed=0)[1]['ranges'] - clean.reset(seed=0)[1]['ranges']
    finite = np.isfinite(difference)
    assert 0.02 < difference[finite].std() < 0.08
