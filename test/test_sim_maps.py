"""
map_server maps: modes, negate, thresholds, origin yaw, box merging, real maps, map worlds.

A map world refuses a task that cannot go right: the robot's body off the map or on an occupied
cell at the start, a goal with no room for the robot, a start inside the goal.
"""

import math
from pathlib import Path

from macn_nav.goal import CircleRegion, RectRegion
from macn_nav.robot import ScarabConfig
import numpy as np
from PIL import Image
import pytest
from sim_bridge.env import ScarabNavEnv
from sim_bridge.geometry import Box, Pose, SimError
from sim_bridge.map_loader import (cell_centre, footprint_cells, map_boxes, merge_cells,
                                   obstacle_mask, occupancy_grid, read_map_yaml, world_to_cell)
from sim_bridge.simulator import BulletWorld
from sim_bridge.worlds import get_world, WorldSpec

SHARED_MAPS = Path(__file__).resolve().parents[2] / 'shared' / 'data' / 'maps'


def _write_map(tmp_path, pixels, suffix='.pgm', mode='trinary', negate=0, origin=(0.0, 0.0, 0.0),
               resolution=0.1, extra=''):
    image = tmp_path / f'map{suffix}'
    Image.fromarray(np.asarray(pixels, dtype=np.uint8)).save(image)
    yaml_path = tmp_path / 'map.yaml'
    yaml_path.write_text(f'image: {image.name}\nresolution: {resolution}\n'
                         f'origin: [{origin[0]}, {origin[1]}, {origin[2]}]\nmode: {mode}\n'
                         f'negate: {negate}\noccupied_thresh: 0.65\nfree_thresh: 0.196\n{extra}')
    return yaml_path


def test_trinary_mode_thresholds_and_row_order(tmp_path):
    # Top image row: black (occupied), white (free), mid grey 128 (p = 0.498: unknown).
    pixels = [[0, 255, 128], [255, 255, 255]]
    info = read_map_yaml(_write_map(tmp_path, pixels))
    grid = occupancy_grid(info)
    assert grid.tolist() == [[0, 0, 0], [100, 0, -1]]  # row 0 is the image's bottom row


def test_negate_swaps_black_and_white(tmp_path):
    info = read_map_yaml(_write_map(tmp_path, [[0, 255]], negate=1))
    assert occupancy_grid(info).tolist() == [[0, 100]]


def test_scale_mode_interpolates_between_thresholds(tmp_path):
    # p = (255 - v) / 255: v = 100 -> 0.608 -> 99 * (0.608 - 0.196) / (0.65 - 0.196) = 90.
    info = read_map_yaml(_write_map(tmp_path, [[0, 100, 255]], suffix='.png', mode='scale'))
    grid = occupancy_grid(info)
    expected = round(99 * ((255 - 100) / 255 - 0.196) / (0.65 - 0.196))
    assert grid.tolist() == [[100, expected, 0]]
    # Walls are cells at or above occupied_thresh as a percentage: 90 >= 65.
    assert obstacle_mask(grid, info).tolist() == [[True, True, False]]


def test_raw_mode_reads_values_as_occupancy(tmp_path):
    info = read_map_yaml(_write_map(tmp_path, [[0, 100, 70, 255]], suffix='.bmp', mode='raw',
                                    negate=1))
    assert occupancy_grid(info).tolist() == [[0, 100, 70, -1]]


def test_merged_boxes_cover_exactly_the_occupied_cells():
    rng = np.random.default_rng(0)
    mask = rng.random((40, 50)) < 0.3
    mask[5:25, 10:14] = True  # a thick wall becomes one rectangle
    covered = np.zeros_like(mask, dtype=int)
    rectangles = merge_cells(mask)
    for row, col, rows, cols in rectangles:
        covered[row:row + rows, col:col + cols] += 1
    np.testing.assert_array_equal(covered, mask.astype(int))
    assert len(rectangles) < mask.sum()
    wall_only = np.zeros((30, 30), dtype=bool)
    wall_only[3:27, 4:6] = True
    assert merge_cells(wall_only) == [(3, 4, 24, 2)]


def test_origin_yaw_rotates_the_walls_and_the_lidar_sees_them(tmp_path):
    # A 20 x 20 map at 0.1 m with one occupied column at col 15: x_local in [1.5, 1.6].
    pixels = np.full((20, 20), 255)
    pixels[:, 15] = 0
    yaw = math.pi / 2
    origin = (3.0, -1.0, yaw)
    path = _write_map(tmp_path, pixels, origin=origin, extra='start: [2.0, 0.0, 1.5708]\n'
                      'goal: [2.0, 0.5, 0.3]\n')
    info, grid, boxes = map_boxes(path)
    assert len(boxes) == 1 and boxes[0].yaw == pytest.approx(yaw)
    # Local x maps to world +y with yaw 90 deg: the wall runs at world y = -1 + 1.55 = 0.55.
    assert boxes[0].cy == pytest.approx(0.55) and boxes[0].cx == pytest.approx(3.0 - 1.0)
    assert world_to_cell(info, *cell_centre(info, 7, 15)) == (7, 15)
    sim = BulletWorld(get_world(f'map:{path}'))
    ahead = sim.scan(np.array([(2.0, 0.0, math.pi / 2)]))[0][50]  # looking at world +y
    assert ahead == pytest.approx(0.5, abs=0.01)
    sim.close()


def test_a_map_world_runs_as_an_env_and_needs_start_and_goal(tmp_path):
    pixels = np.full((40, 40), 255)
    pixels[[0, -1], :] = 0
    pixels[:, [0, -1]] = 0
    path = _write_map(tmp_path, pixels)
    with pytest.raises(SimError, match='start'):
        get_world(f'map:{path}')
    options = {'start': (1.0, 2.0, 0.0), 'goal': CircleRegion(2.0, 2.0, 0.3)}
    env = ScarabNavEnv(f'map:{path}', world_options=options)
    env.reset(seed=0)
    for _ in range(40):
        _, reward, terminated, _, info = env.step(2)
        if terminated:
            break
    assert info['outcome'] == 'goal' and reward == 501.0


def write_room_map(folder, extra=''):
    """
    Write a 4 m x 2 m room at 0.05 m per cell: walls 0.1 m thick, a pillar [2, 2.2] x [0.8, 1.2].

    Its free corridor along y = 1 leads from x = 0.1 to the pillar and on to x = 3.9.
    """
    pixels = np.full((40, 80), 255)
    pixels[:2, :], pixels[-2:, :], pixels[:, :2], pixels[:, -2:] = 0, 0, 0, 0
    pixels[16:24, 40:44] = 0
    return _write_map(folder, pixels, resolution=0.05, extra=extra)


@pytest.mark.parametrize('start, goal, message', [
    ((0.6, 1.5, 0.0), (3.0, 0.5, 0.3), None),
    ((1.0, 1.0, 0.0), (1.2, 1.0, 0.5), 'inside the goal'),
    ((-1.0, 1.0, 0.0), (3.0, 1.0, 0.3), 'off the map, which spans x 0 to 4 and y 0 to 2'),
    ((3.9, 1.0, 0.0), (3.0, 1.0, 0.3), 'off the map'),  # the nose pokes out through the wall
    ((2.1, 1.0, 0.0), (3.0, 1.0, 0.3), 'on an occupied map cell'),  # in the pillar
    ((0.245, 1.0, 0.0), (3.0, 1.0, 0.3), 'on an occupied map cell'),  # 0.145 m behind, 0.15 needed
    ((0.245, 1.0, math.pi / 2), (3.0, 1.0, 0.3), None),  # turned: 0.14 m to the side
    ((1.0, 1.0, 0.0), (2.1, 1.0, 0.05), 'lies in a wall'),
    ((1.0, 1.0, 0.0), (2.1, 1.0, 0.2), 'lies in a wall'),  # the pillar's edge: no room
    ((1.0, 1.0, 0.0), (2.1, 1.0, 0.4), None),  # beside the pillar there is room
    ((1.0, 1.0, 0.0), (9.0, 1.0, 0.5), 'lies in a wall or off the map'),
])
def test_a_map_world_refuses_a_task_that_cannot_go_right(tmp_path, start, goal, message):
    path = write_room_map(tmp_path)
    if message is None:
        assert get_world(f'map:{path}', start=start, goal=goal).goal == CircleRegion(*goal)
        return
    with pytest.raises(SimError, match=message) as refusal:
        get_world(f'map:{path}', start=start, goal=goal)
    assert '\n' not in str(refusal.value)


def test_the_yaml_task_is_checked_too_and_a_rect_goal_works(tmp_path):
    path = write_room_map(tmp_path, 'start: [2.1, 1.0, 0.0]\ngoal: [3.0, 1.0, 0.3]\n')
    with pytest.raises(SimError, match='occupied'):
        get_world(f'map:{path}')
    world = get_world(f'map:{path}', start=(0.6, 1.0, 0.0), goal=RectRegion(3.5, 0.5, 3.8, 1.5))
    assert world.start == (0.6, 1.0, 0.0)
    with pytest.raises(SimError, match='inside the goal'):
        get_world(f'map:{path}', start=(3.6, 1.0, 0.0), goal=RectRegion(3.5, 0.5, 3.8, 1.5))
    with pytest.raises(SimError, match='three numbers'):
        get_world(f'map:{path}', goal=(3.0, 1.0))


def test_the_footprint_check_agrees_with_pybullet_contacts(tmp_path):
    path = write_room_map(tmp_path)
    info, grid, boxes = map_boxes(path)
    occupied, robot = obstacle_mask(grid, info), ScarabConfig()
    sim = BulletWorld(WorldSpec('room', tuple(boxes), CircleRegion(3.0, 1.0, 0.3),
                                Pose(1.0, 1.0, 0.0), 500.0), num_robots=100)
    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.uniform(0.15, 3.85, 100), rng.uniform(0.15, 1.85, 100),
                             rng.uniform(-math.pi, math.pi, 100)])
    touching = sim.contacts(poses)
    sim.close()
    checked = []
    for x, y, yaw in poses:
        within, rows, cols = footprint_cells(
            info, grid.shape, Box(x, y, robot.length, robot.width, yaw).corners())
        checked.append(not within or bool(occupied[rows, cols].any()))
    assert 10 < touching.sum() < 90
    np.testing.assert_array_equal(checked, touching)


def test_bad_map_files_raise_sim_error(tmp_path):
    (tmp_path / 'bad.yaml').write_text('image: nowhere.pgm\nresolution: 0.05\n')
    with pytest.raises(SimError, match='origin'):
        read_map_yaml(tmp_path / 'bad.yaml')
    (tmp_path / 'bad.yaml').write_text('image: nowhere.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n')
    with pytest.raises(SimError, match='cannot read map image'):
        map_boxes(tmp_path / 'bad.yaml')
    path = _write_map(tmp_path, [[255, 255]], mode='fancy')
    with pytest.raises(SimError, match='mode'):
        read_map_yaml(path)


@pytest.mark.skipif(not SHARED_MAPS.is_dir(), reason='../shared/data/maps is not available')
@pytest.mark.parametrize('name', sorted(str(path.relative_to(SHARED_MAPS))
                                        for path in SHARED_MAPS.glob('*/*.yaml'))
                         if SHARED_MAPS.is_dir() else [])
def test_real_maps_load_into_few_boxes_that_the_lidar_sees(name):
    path = SHARED_MAPS / name
    info, grid, boxes = map_boxes(path)
    occupied = obstacle_mask(grid, info)
    assert 0 < len(boxes) < 5000 and len(boxes) <= occupied.sum()
    # Wall cells with three free cells above them (towards +row): probe from the third one.
    free = grid == 0
    candidates = occupied[:-3] & free[1:-2] & free[2:-1] & free[3:]
    rows, cols = np.nonzero(candidates)
    assert rows.size > 0
    picks = np.linspace(0, rows.size - 1, min(rows.size, 60)).astype(int)
    # The walls alone: probes stand anywhere, no task is checked.
    sim = BulletWorld(WorldSpec(f'map:{path}', tuple(boxes), CircleRegion(0.0, 0.0, 0.1),
                                Pose(0.0, 0.0, 0.0), 500.0))
    heading = info.origin[2] - math.pi / 2  # the map's -row direction in the world
    probes = np.array([(*cell_centre(info, row + 3, col), heading)
                       for row, col in zip(rows[picks], cols[picks])])
    ahead = sim.scan(probes)[:, 49:51]  # the two beams 1.2 degrees either side of ahead
    np.testing.assert_allclose(ahead, 2.5 * info.resolution, atol=0.2 * info.resolution)
    sim.close()
