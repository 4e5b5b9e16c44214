"""RouteStarts: poses on the route, heading along it, drawn deterministically from the seed."""

import math

from macn_nav.training.settings import TrainError
from macn_nav.training.starts import RouteStarts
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
