"""The start curriculum: route starts on the route, reversed starts, the draw that picks one."""

from dataclasses import replace
import math

from macn_nav.training.settings import TrainError
from macn_nav.training.starts import FREE_CLEARANCE, FreeStarts, Obstacles, RouteStarts, \
    StartCurriculum
import numpy as np
import pytest
from sim_bridge.worlds import get_world

# An L: 3 m east, then 1 m north.
ROUTE = ((0.0, 0.0), (3.0, 0.0), (3.0, 1.0))


def _samples(starts, seed, count=200):
    rng = np.random.default_rng(seed)
    return np.array([starts.sample(rng) for _ in range(count)])


def test_the_same_seed_draws_the_same_poses_and_another_seed_others():
    starts = RouteStarts(ROUTE, goal_margin=0.5)
    first, again = _samples(starts, 7), _samples(starts, 7)
    assert np.array_equal(first, again)
    assert not np.array_equal(first, _samples(starts, 8))


def test_poses_lie_on_the_route_short_of_the_goal_heading_along_it():
    starts = RouteStarts(ROUTE, goal_margin=0.5, heading_jitter=0.2)
    poses = _samples(starts, 0, 500)
    east = np.isclose(poses[:, 1], 0.0) & (poses[:, 0] <= 3.0)
    north = np.isclose(poses[:, 0], 3.0) & ~east
    assert (east | north).all()
    assert (poses[north, 1] <= 0.5 + 1e-12).all()  # the last 0.5 m is left to the goal
    assert abs(poses[east, 2]).max() <= 0.2
    assert abs(poses[north, 2] - math.pi / 2).max() <= 0.2
    # Uniform along the usable 3.5 m: about 3 / 3.5 of the poses on the first segment.
    assert east.mean() == pytest.approx(3.0 / 3.5, abs=0.05)


def test_a_shipped_world_route_gives_start_poses_on_it():
    world = get_world('circuit')
    starts = RouteStarts(world.route, goal_margin=world.goal.radius + 0.3)
    points = np.asarray(world.route)
    for x, y, _ in _samples(starts, 3, 50):
        distances = [np.hypot(*(np.array([x, y]) - _closest(a, b, (x, y))))
                     for a, b in zip(points[:-1], points[1:])]
        assert min(distances) < 1e-9


def test_route_starts_keep_clear_of_the_furniture_the_centre_line_passes():
    world = get_world('levine_world')  # its centre line runs 0.175 m from a chair
    obstacles = Obstacles(world)
    plain = RouteStarts(world.route, goal_margin=world.goal.radius + 0.3)
    assert min(obstacles.clearance_at(x, y) for x, y, _ in _samples(plain, 0, 2000)) < 0.18
    starts = StartCurriculum(world, route_fraction=1.0).route
    assert min(obstacles.clearance_at(x, y)
               for x, y, _ in _samples(starts, 0, 2000)) >= FREE_CLEARANCE


def test_route_starts_clear_everywhere_draw_what_they_drew_without_the_check():
    world = get_world('circuit')  # its route is at least 0.7 m from every wall
    checked = StartCurriculum(world, route_fraction=1.0).route
    plain = RouteStarts(world.route, goal_margin=world.goal.radius + 0.3)
    assert _samples(checked, 4, 300).tolist() == _samples(plain, 4, 300).tolist()


def test_a_route_nowhere_clear_is_refused_with_the_reason():
    world = get_world('levine_world')
    starts = RouteStarts(world.route, goal_margin=world.goal.radius + 0.3,
                         obstacles=Obstacles(world), clearance=5.0, draws=50)
    with pytest.raises(TrainError, match='no route start in 50 draws'):
        starts.sample(np.random.default_rng(0))


def _closest(a, b, p):
    direction = b - a
    t = np.clip(np.dot(np.asarray(p) - a, direction) / np.dot(direction, direction), 0.0, 1.0)
    return a + t * direction


@pytest.mark.parametrize('route, margin, message', [
    (((0.0, 0.0),), 0.1, 'at least two'),
    (((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)), 0.1, 'at least two'),
    (ROUTE, 4.0, 'shorter than its goal margin'),
])
def test_a_route_that_cannot_give_starts_is_refused(route, margin, message):
    with pytest.raises(TrainError, match=message):
        RouteStarts(route, goal_margin=margin)


def test_without_fractions_the_curriculum_draws_nothing_and_leaves_the_world_start():
    curriculum = StartCurriculum(get_world('circuit2'))
    rng = np.random.default_rng(0)
    assert curriculum.draw(rng) is None and not curriculum.every_episode
    assert rng.random() == np.random.default_rng(0).random()  # the stream is untouched


def test_a_reversed_start_is_a_start_region_pose_turned_round():
    world = get_world('circuit2')
    curriculum = StartCurriculum(world, reverse_fraction=1.0)
    assert curriculum.every_episode
    rng, replay = np.random.default_rng(5), np.random.default_rng(5)
    for _ in range(50):
        x, y, yaw = curriculum.draw(rng)
        replay.random()  # the draw that picks the kind of start comes first
        region_x, region_y, region_yaw = world.start_region.sample(replay)
        assert (x, y) == (region_x, region_y)
        assert -math.pi <= yaw <= math.pi
        assert math.cos(yaw - region_yaw) == pytest.approx(-1.0)
        assert math.sin(yaw) < -0.9  # circuit2's region heads north: reversed, south


def test_the_fractions_split_the_episodes_between_route_reversed_free_and_world_starts():
    world = get_world('circuit2')
    curriculum = StartCurriculum(world, route_fraction=0.2, reverse_fraction=0.3,
                                 free_fraction=0.1)
    rng = np.random.default_rng(1)
    kinds = {'route': 0, 'reversed': 0, 'free': 0, 'world': 0}
    for _ in range(4000):
        pose = curriculum.draw(rng)
        if pose is None:
            kinds['world'] += 1
        elif abs(pose[0] - 0.65) > 0.05 and abs(pose[1] - 2.5) > 1e-9:
            kinds['free'] += 1  # neither on the route nor in the (reversed) start region
        else:
            kinds['reversed' if math.sin(pose[2]) < -0.5 else 'route'] += 1
    # Route starts on circuit2 head north or east, never south; free starts rarely land on
    # the route's lines (a few per cent of them go to 'route' or 'reversed').
    assert kinds['route'] / 4000 == pytest.approx(0.2, abs=0.03)
    assert kinds['reversed'] / 4000 == pytest.approx(0.3, abs=0.03)
    assert kinds['free'] / 4000 == pytest.approx(0.1, abs=0.02)
    assert kinds['world'] / 4000 == pytest.approx(0.4, abs=0.03)
    # One obstacle table for both kinds of start that keep clear of obstacles.
    assert curriculum.route.obstacles is curriculum.free.obstacles


def test_free_starts_keep_clear_of_every_obstacle_and_the_goal_and_cover_the_floor():
    world = get_world('circuit2')
    free = FreeStarts(world)
    poses = _samples(free, 2, 3000)
    assert all(free.obstacles.clearance_at(x, y) >= 0.35 for x, y, _ in poses)
    # Hand-checked distances: the start is 0.65 m from the west wall; inside the island, 0.
    assert free.obstacles.clearance_at(0.65, 1.25) == pytest.approx(0.65)
    assert free.obstacles.clearance_at(2.0, 1.5) == 0.0
    x, y = poses[:, 0], poses[:, 1]
    assert not ((x > 2.3 - 0.35) & (x < 2.65 + 0.35) & (y > 2.0 - 0.35)).any()  # the shelf
    assert not ((abs(x - 3.8) < 0.9) & (abs(y - 2.5) < 0.9)).any()  # the goal, 0.5 m out
    for hallway in ((x < 1.3), (y < 1.0), (x > 3.3), (y > 2.0)):  # west, south, east, north
        assert hallway.mean() > 0.05
    assert abs(poses[:, 2]).max() <= math.pi and np.ptp(poses[:, 2]) > 6.0


def test_a_world_without_free_floor_refuses_free_starts():
    narrow = replace(get_world('circuit2'), goal=get_world('circuit2').goal._replace(radius=9.0))
    with pytest.raises(TrainError, match='no free start'):
        FreeStarts(narrow, draws=200).sample(np.random.default_rng(0))
    with pytest.raises(TrainError, match='clearance'):
        FreeStarts(get_world('circuit2'), clearance=0.1)


@pytest.mark.parametrize('world, route, reverse, free, message', [
    ('circuit2', 0.6, 0.5, 0.0, 'at most 1'),
    ('circuit2', 0.6, 0.3, 0.2, 'at most 1'),
    ('map', 0.0, 0.5, 0.0, 'no start region'),
    ('map', 0.5, 0.0, 0.0, 'no route'),
])
def test_a_curriculum_the_world_cannot_give_is_refused(world, route, reverse, free, message):
    spec = get_world('circuit2')
    if world == 'map':  # a map world: neither a route nor a start region
        spec = replace(spec, route=(), start_region=None)
    with pytest.raises(TrainError, match=message):
        StartCurriculum(spec, route, reverse, free)


def test_a_free_start_begins_clear_with_the_shelf_in_place():
    from sim_bridge.env import ScarabNavEnv
    env = ScarabNavEnv('circuit2')
    free = FreeStarts(env.world)
    rng = np.random.default_rng(4)
    try:
        for _ in range(25):
            observation, _ = env.reset(seed=0, options={'start': free.sample(rng),
                                                        'blocker': True})
            # One step straight on (action 2: no turn) ends nothing: no start touches a wall.
            _, _, terminated, truncated, info = env.step(2)
            assert not terminated and not truncated, info
    finally:
        env.close()
