"""The ``lab`` world: circuit's scale, another layout, and a route the Scarab's body clears."""

import math

from macn_nav.goal import goal_reached
from macn_nav.tasks import Polyline, TASKS
from macn_nav.weights import default_checkpoint
import numpy as np
import pytest
from sim_bridge.episodes import EpisodeBatch
from sim_bridge.geometry import bounds
from sim_bridge.worlds import get_world


@pytest.fixture(scope='module')
def lab():
    batch = EpisodeBatch('lab')
    yield batch
    batch.close()


def clear(batch, poses):
    """Whether each pose leaves the body untouched and every true beam beyond collision range."""
    poses = np.asarray(poses, dtype=np.float64)
    ranges = batch.sim.scan(poses)
    return (ranges.min(axis=1) >= batch.robot.collision_range) & ~batch.sim.contacts(poses)


def test_the_lab_has_circuits_floor_but_its_own_layout_and_goal_side():
    lab, circuit = get_world('lab'), get_world('circuit')
    np.testing.assert_allclose(bounds(lab.walls), bounds(circuit.walls))
    assert len(lab.walls) > len(circuit.walls)  # desks, a partition, furniture
    # Circuit's goal is in the north-east corner; the lab's on the east side, 1.7 m further south.
    assert lab.goal.x == circuit.goal.x and lab.goal.y < circuit.goal.y - 1.5
    assert lab.start_region is not None and lab.route[0] == (lab.start_region.x0,
                                                             lab.start_region.y0)


def test_the_fixed_start_is_clear_of_obstacles(lab):
    # The start region's draws: test_sim_env; the teacher from them into the goal:
    # test_path_teacher.
    assert clear(lab, [lab.world.start]).all()


def test_the_route_is_clear_for_the_body_all_the_way_into_the_goal(lab):
    route = Polyline(lab.world.route)
    poses = []
    for along in np.arange(0.0, route.length, 0.05):
        segment, (x, y) = route.locate(along)
        # Route starts (training) head along the route within 0.2 rad.
        poses += [(x, y, route.heading(segment) + turn) for turn in (-0.2, 0.0, 0.2)]
    assert clear(lab, poses).all()
    assert goal_reached(route.points[-1], lab.world.goal)
    # The doorway: the route passes the partition at x = 2.9 - 3.05 through its opening.
    crossing = next(point for point in route.points if point[0] > 3.05)
    assert 4.6 < crossing[1] < 5.4
    assert route.length - lab.world.goal.radius < 8.0  # the 500-step horizon: 10 m


def test_the_lab_starts_from_circuits_sim_weights():
    assert default_checkpoint('lab') == default_checkpoint('circuit')
    assert default_checkpoint('lab').is_file()
    assert default_checkpoint('circuit2').name == 'circuit2.safetensors'


def test_the_lab_task_is_in_the_core_for_the_goal_checker():
    task = TASKS['lab']
    assert task.goal_reward == 500.0 and task.start[2] == pytest.approx(math.pi / 2)
    assert not goal_reached(task.start, task.goal)
