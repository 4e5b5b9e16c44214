"""Simulated lidar against analytic geometry, and the fast normalisation against scan_to_input."""

import math

from macn_nav.goal import CircleRegion
from macn_nav.scan import scan_to_input, ScanSpec
import numpy as np
import pytest
from sim_bridge.geometry import Pose, wall
from sim_bridge.lidar import normalise_ranges
from sim_bridge.simulator import BulletWorld
from sim_bridge.worlds import get_world, WorldSpec

SPEC = ScanSpec()


def _world(walls):
    return WorldSpec('test', tuple(walls), CircleRegion(50.0, 50.0, 0.1), Pose(0, 0, 0), 500.0)


def _analytic(pose, faces):
    """Distance along each beam to the nearest wall face ``('x' | 'y', value, low, high)``."""
    x, y, yaw = pose
    out = np.full(SPEC.beams, np.inf)
    for index, angle in enumerate(yaw + SPEC.angles()):
        dx, dy = math.cos(angle), math.sin(angle)
        for axis, value, low, high in faces:
            along, across = (dx, dy) if axis == 'x' else (dy, dx)
            start, other = (x, y) if axis == 'x' else (y, x)
            if abs(along) < 1e-12:
                continue
            t = (value - start) / along
            if t > 0 and low <= other + t * across <= high and t <= SPEC.range_max:
                out[index] = min(out[index], t)
    return out


@pytest.mark.parametrize('pose', [(1.0, 1.2, 0.3), (3.1, 0.4, 2.5), (2.0, 1.5, -1.9)])
def test_beams_match_the_distances_to_a_box_room(pose):
    room = [wall(-0.075, -0.075, 4.075, -0.075), wall(4.075, -0.075, 4.075, 3.075),
            wall(4.075, 3.075, -0.075, 3.075), wall(-0.075, 3.075, -0.075, -0.075)]
    sim = BulletWorld(_world(room))
    faces = [('x', 0.0, 0.0, 3.0), ('x', 4.0, 0.0, 3.0), ('y', 0.0, 0.0, 4.0),
             ('y', 3.0, 0.0, 4.0)]
    ranges = sim.scan(np.array([pose]))[0]
    expected = _analytic(pose, faces)
    assert np.isfinite(ranges).all()
    np.testing.assert_allclose(ranges, expected, atol=0.01)
    sim.close()


def test_beams_without_a_return_are_plus_infinity_in_an_open_corridor():
    corridor = [wall(-1.0, -0.075, 20.0, -0.075), wall(-1.0, 1.075, 20.0, 1.075)]
    sim = BulletWorld(_world(corridor))
    pose = (2.0, 0.5, 0.0)
    ranges = sim.scan(np.array([pose]))[0]
    expected = _analytic(pose, [('y', 0.0, -1.0, 20.0), ('y', 1.0, -1.0, 20.0)])
    no_return = ~np.isfinite(expected)
    assert 0 < no_return.sum() < SPEC.beams  # straight ahead sees nothing, the sides do
    assert np.all(ranges[no_return] == np.inf)
    np.testing.assert_allclose(ranges[~no_return], expected[~no_return], atol=0.01)
    sim.close()


def test_a_hit_closer_than_range_min_is_minus_infinity():
    sim = BulletWorld(_world([wall(0.01, -1.0, 0.01, 1.0, thickness=0.002)]))
    ranges = sim.scan(np.array([(0.0, 0.0, 0.0)]))[0]
    assert ranges[SPEC.beams // 2] == -np.inf
    sim.close()


def test_the_bookshelf_is_seen_only_in_episodes_where_it_is_present():
    world = get_world('circuit2')
    sim = BulletWorld(world, num_robots=2)
    sim.set_optional_present(1, True)
    pose = np.array([[1.8, 2.5, 0.0], [1.8, 2.5, 0.0]])  # north hallway, facing the shelf
    ranges = sim.scan(pose)
    ahead = SPEC.beams // 2
    assert ranges[1, ahead] == pytest.approx(2.3 - 1.8, abs=0.01)
    assert ranges[0, ahead] == pytest.approx(4.3 - 1.8, abs=0.01)
    assert sim.contacts(np.array([[2.4, 2.5, 0.0], [2.4, 2.5, 0.0]])).tolist() == [False, True]
    sim.close()


def test_fast_normalisation_equals_scan_to_input_exactly():
    rng = np.random.default_rng(3)
    specials = np.array([np.inf, -np.inf, np.nan, -0.5, 0.0, SPEC.range_min, 0.019, SPEC.range_max,
                         SPEC.range_max + 1e-9, 7.0])
    scans = rng.uniform(-0.2, 6.5, size=(50, SPEC.beams))
    scans[:, :specials.size] = specials
    for row in rng.permuted(scans, axis=1):
        reference = scan_to_input(row, SPEC.angle_min, SPEC.increment, SPEC.range_min,
                                  SPEC.range_max, SPEC)
        np.testing.assert_array_equal(normalise_ranges(row, SPEC), reference)
    batch = normalise_ranges(scans, SPEC)
    assert batch.shape == scans.shape and batch.dtype == np.float32


def test_circuit2_bookshelf_is_hidden_at_the_start_and_seen_a_little_further_north():
    world = get_world('circuit2')
    sim = BulletWorld(world, num_robots=2)
    sim.set_optional_present(1, True)
    x, y, yaw = world.start
    at_start = sim.scan(np.array([(x, y, yaw)] * 2))
    np.testing.assert_array_equal(at_start[0], at_start[1])
    further = sim.scan(np.array([(x, y + 0.5, yaw)] * 2))
    assert (further[1] < further[0] - 0.5).any()
    sim.close()
