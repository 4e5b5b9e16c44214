"""The world task data of the core: goals, starts, routes, teacher paths and their polyline."""

import math

from macn_nav.goal import CircleRegion, goal_reached, GoalError, RectRegion
from macn_nav.tasks import Polyline, StartRegion, TASKS, world_goal, world_label
import numpy as np
import pytest
from sim_bridge.worlds import get_world, WORLDS


@pytest.mark.parametrize('name', sorted(TASKS))
def test_the_simulator_worlds_take_their_task_from_the_core(name):
    task, world = TASKS[name], get_world(name)
    assert (world.goal, tuple(world.start), world.goal_reward, world.start_region,
            world.route) == (task.goal, task.start, task.goal_reward, task.start_region,
                             task.route)
    assert world_goal(name) == task.goal


def test_every_built_in_world_has_a_task_and_no_task_lacks_a_world():
    assert set(TASKS) == set(WORLDS)


@pytest.mark.parametrize('name', sorted(TASKS))
def test_routes_and_teacher_paths_run_from_the_start_corridor_into_the_goal(name):
    task = TASKS[name]
    region = task.start_region
    for path in (task.route, *task.teacher_paths.values()):
        assert path[0] == (region.x0, region.y0)
        assert goal_reached(path[-1], task.goal)
        assert not any(goal_reached(point, task.goal) for point in path[:-1])
    assert not goal_reached(task.start, task.goal)


def test_one_route_per_world_and_the_teacher_paths_that_leave_it():
    circuit, circuit2, levine = (TASKS[name] for name in ('circuit', 'circuit2', 'levine_world'))
    assert circuit.teacher_paths == {False: circuit.route, True: circuit.route}
    assert circuit2.teacher_paths[False] == circuit2.route
    assert circuit2.teacher_paths[True] == circuit2.blocked_route != circuit2.route
    # levine_world's teacher weaves past a chair and a trash can that the centre line ignores.
    assert levine.teacher_paths == {False: levine.teacher_route, True: levine.teacher_route}
    assert levine.teacher_route[0] == levine.route[0]
    assert levine.teacher_route[-1] == levine.route[-1]


def test_start_region_samples_lie_on_the_segment_within_the_offsets():
    region = StartRegion(1.0, 2.0, 1.0, 4.0, lateral=0.25, heading_jitter=0.3)
    rng = np.random.default_rng(0)
    poses = np.array([region.sample(rng) for _ in range(2000)])
    assert poses[:, 0].min() >= 0.75 and poses[:, 0].max() <= 1.25
    assert poses[:, 1].min() >= 2.0 and poses[:, 1].max() <= 4.0
    assert np.abs(poses[:, 2] - math.pi / 2).max() <= 0.3
    assert np.ptp(poses, axis=0).min() > 0.2  # they do spread over the whole region


def test_a_map_world_goal_is_read_from_its_yaml_alone(tmp_path):
    path = tmp_path / 'room.yaml'
    # No image and no start: the goal checker needs neither, only the goal key.
    path.write_text('image: missing.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n'
                    'goal: [3.0, 1.0, 0.3]\n')
    assert world_goal(f'map:{path}') == CircleRegion(3.0, 1.0, 0.3)
    assert isinstance(world_goal('circuit'), (CircleRegion, RectRegion))


@pytest.mark.parametrize('text, message', [
    (None, 'cannot read map YAML'),
    ('image: a.pgm\n', "no 'goal"),
    ('goal: [1.0, 2.0]\n', 'three numbers'),
    ('goal: [1.0, 2.0, 0.0]\n', 'radius > 0'),
    ('goal: [1.0, 2.0\n', 'is not valid YAML'),
])
def test_a_map_world_without_a_usable_goal_is_refused(tmp_path, text, message):
    path = tmp_path / 'map.yaml'
    if text is not None:
        path.write_text(text)
    with pytest.raises(GoalError, match=message):
        world_goal(f'map:{path}')


def test_an_unknown_world_is_refused_with_the_choices():
    with pytest.raises(GoalError, match="unknown world 'moon'.*circuit2"):
        world_goal('moon')


# An L of a 3 m and a 4 m segment, and a 3-4-5 diagonal.
L_ROUTE = Polyline(((0.0, 0.0), (3.0, 0.0), (3.0, 4.0)))
DIAGONAL = Polyline(((1.0, 1.0), (4.0, 5.0)))


@pytest.mark.parametrize('name, label', [
    ('circuit2', 'circuit2'),
    ('map:../shared/data/maps/turtlebot3_navigation2/map.yaml', 'map_turtlebot3_navigation2_map'),
    ('map:/tmp/lab/office.yaml', 'map_lab_office'),
    ('map:office.yaml', 'map_office'),
])
def test_a_world_label_is_one_file_name_that_names_the_map(name, label):
    assert world_label(name) == label
    assert '/' not in world_label(name) and ':' not in world_label(name)


def test_a_polyline_sums_its_segments_in_order():
    assert L_ROUTE.lengths == [3.0, 4.0] and L_ROUTE.starts == [0.0, 3.0]
    assert L_ROUTE.length == 7.0 and DIAGONAL.length == 5.0
    assert L_ROUTE.heading(0) == 0.0 and L_ROUTE.heading(1) == math.pi / 2
    assert DIAGONAL.heading(0) == pytest.approx(math.atan2(4.0, 3.0))


@pytest.mark.parametrize('polyline, along, segment, point', [
    (L_ROUTE, 0.0, 0, (0.0, 0.0)),
    (L_ROUTE, 1.5, 0, (1.5, 0.0)),
    (L_ROUTE, 3.0, 0, (3.0, 0.0)),  # a corner belongs to the segment that ends there
    (L_ROUTE, 3.5, 1, (3.0, 0.5)),
    (L_ROUTE, 5.0, 1, (3.0, 2.0)),
    (L_ROUTE, 7.0, 1, (3.0, 4.0)),
    (L_ROUTE, 9.0, 1, (3.0, 4.0)),  # beyond the end: the last point
    (L_ROUTE, -1.0, 0, (0.0, 0.0)),  # before the start: the first point
    (DIAGONAL, 2.5, 0, (2.5, 3.0)),
    (DIAGONAL, 4.0, 0, (3.4, 4.2)),
])
def test_points_at_arc_lengths_match_hand_computed_ones(polyline, along, segment, point):
    found, where = polyline.locate(along)
    assert found == segment
    np.testing.assert_allclose(where, point, atol=1e-12)
    np.testing.assert_array_equal(polyline.point_at(along), where)


def test_projection_finds_the_nearest_arc_length_inside_the_window():
    assert L_ROUTE.project(np.array([1.0, 0.5]), 0.0, math.inf) == 1.0
    assert L_ROUTE.project(np.array([3.5, 2.0]), 0.0, math.inf) == 5.0
    assert L_ROUTE.project(np.array([4.0, -1.0]), 0.0, math.inf) == 3.0  # past the corner
    # Outside [4, 8] the first segment is out of reach: the nearest allowed point is (3, 1).
    assert L_ROUTE.project(np.array([1.0, 0.5]), 4.0, 8.0) == 4.0
    assert DIAGONAL.project(np.array([1.0 + 4.0, 1.0 - 3.0]), 0.0, math.inf) == 0.0


def test_a_polyline_needs_two_points():
    for points in (((0.0, 0.0),), ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0))):
        with pytest.raises(ValueError, match='at least two'):
            Polyline(points)


def test_a_map_yaml_that_is_not_text_is_refused_in_one_line(tmp_path):
    path = tmp_path / 'map.yaml'
    path.write_bytes(b'\xff\xfe\x00goal')
    with pytest.raises(GoalError, match=r'^cannot read map YAML .*map.yaml: not UTF-8 text$'):
        world_goal(f'map:{path}')
