"""TrainingEnv, the simulator in the trainer's form: the reset / step contract, outcome queue."""

from macn_nav.training.env import TrainingEnv
from macn_nav.training.starts import StartCurriculum
import numpy as np
import pytest
from sim_bridge.env import VectorScarabEnv
from sim_bridge.worlds import get_world

WORLD = get_world('circuit')
STEPS = 3  # episode cap: every episode times out within a few steps


def _env(route_fraction=0.0, demonstration_fraction=0.0, num_envs=2):
    simulator = VectorScarabEnv('circuit', num_envs, max_steps=STEPS)
    return TrainingEnv(simulator, StartCurriculum(WORLD, route_fraction), demonstration_fraction)


@pytest.fixture
def env():
    """Two circuit envs, half the episodes from route starts, half marked as demonstrations."""
    wrapped = _env(route_fraction=0.5, demonstration_fraction=0.5)
    yield wrapped
    wrapped.close()


def test_reset_gives_one_observation_row_per_env_repeatably_with_the_seed(env):
    observations = env.reset(seed=4)
    assert observations.shape == (2, 100) and observations.dtype == np.float32
    flags = env.curriculum_started.copy(), env.demonstrating.copy()
    poses = env.env.batch.poses.copy()
    assert np.array_equal(env.reset(seed=4), observations)
    assert np.array_equal(env.env.batch.poses, poses)
    assert np.array_equal(env.curriculum_started, flags[0])
    assert np.array_equal(env.demonstrating, flags[1])
    assert env.outcomes == []


def test_a_route_start_is_the_seeded_draw_of_route_starts():
    env = _env(route_fraction=1.0)
    try:
        env.reset(seed=9)
        rng = np.random.default_rng(9)
        for index in range(env.num_envs):
            rng.random()  # the route-start decision is drawn first
            assert tuple(env.env.batch.poses[index]) == env.starts.route.sample(rng)
        assert env.curriculum_started.all() and not env.demonstrating.any()
    finally:
        env.close()


def test_without_route_starts_every_episode_begins_at_the_world_start():
    env = _env(route_fraction=0.0, demonstration_fraction=1.0)
    try:
        env.reset(seed=0)
        start = (WORLD.start.x, WORLD.start.y, WORLD.start.yaw)
        assert all(tuple(pose) == pytest.approx(start) for pose in env.env.batch.poses)
        assert not env.curriculum_started.any() and env.demonstrating.all()
    finally:
        env.close()


def test_step_queues_each_ended_episode_and_gives_the_trainer_its_final_observations(env):
    env.reset(seed=1)
    expected = []
    for _ in range(2 * STEPS):
        began = list(zip(env.curriculum_started.tolist(), env.demonstrating.tolist()))
        queued = len(env.outcomes)
        before = env.env.batch.poses.copy()
        observations, rewards, terminated, truncated, info = env.step(np.zeros(2, dtype=int))
        assert observations.shape == (2, 100) and rewards.shape == (2,)
        assert set(info) == {'final_obs', '_final_obs'}
        ended = terminated | truncated
        assert info['_final_obs'].tolist() == ended.tolist()
        assert [row is not None for row in info['final_obs']] == ended.tolist()
        # Queued in env order, with how each episode began; the next one has begun.
        expected += [(index, *began[index]) for index in np.flatnonzero(ended)]
        assert [(episode.env, episode.curriculum_start, episode.demonstrated)
                for episode in env.outcomes] == expected
        assert all(env.env.batch.steps[index] == 0 for index in np.flatnonzero(ended))
        # Where it ended: one step (at most ~0.1 m) on from where it was, not the new start.
        for episode in env.outcomes[queued:]:
            moved = np.hypot(episode.end_x - before[episode.env, 0],
                             episode.end_y - before[episode.env, 1])
            assert 0.0 < moved < 0.2
    assert len(expected) >= 4  # every episode ends within STEPS steps
    assert {episode.outcome for episode in env.outcomes} <= {'goal', 'collision', 'timeout'}
    assert not any(episode.blocker for episode in env.outcomes)  # circuit has no bookshelf


def test_a_circuit2_episode_is_logged_with_whether_the_bookshelf_blocked_it():
    simulator = VectorScarabEnv('circuit2', 4, max_steps=STEPS)
    env = TrainingEnv(simulator, StartCurriculum(get_world('circuit2'), 0.0))
    try:
        env.reset(seed=0)
        expected = []
        for _ in range(10 * STEPS):  # ~40 episodes: both kinds (40 % of them blocked)
            blocked = simulator.batch.blocker.copy()  # of the episodes now playing
            terminated, truncated = env.step(np.zeros(4, dtype=int))[2:4]
            expected += [bool(blocked[index]) for index in np.flatnonzero(terminated | truncated)]
        assert [episode.blocker for episode in env.outcomes] == expected
        assert set(expected) == {False, True}
    finally:
        env.close()
