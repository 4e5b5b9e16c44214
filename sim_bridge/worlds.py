"""
World definitions by name: ``circuit``, ``circuit2``, ``levine_world`` and ``map:<yaml>``.

All worlds are sized for the paper's task: the robot always drives forward at 0.2 m/s and an
episode ends after 500 steps of 0.1 s, i.e. at most 10 m of travel. Each world's docstring in
:data:`WORLDS` states the path length from the fixed start to the goal; randomised starts are
drawn from a segment of the start corridor (position along it, a lateral offset and a heading
jitter) and keep that path under ~8 m. The built-in worlds' tasks (goal, starts, route) are
:data:`macn_nav.tasks.TASKS`; this module adds their walls and obstacles.

Walls are 0.15 m thick (the gym-gazebo circuits'); coordinates are the inner faces' positions.
"""

from dataclasses import dataclass
from typing import Optional, Tuple

from macn_nav.goal import as_region, goal_reached, GoalError, GoalRegion, inside, region_bounds
from macn_nav.robot import ScarabConfig
from macn_nav.tasks import MAP_PREFIX, StartRegion, TASKS, Waypoints
import numpy as np
from sim_bridge.geometry import as_pose, Box, Pose, SimError, solid, wall
from sim_bridge.map_loader import cell_centre, clear_of, footprint_cells, map_boxes
from sim_bridge.map_loader import map_corners, MapInfo, obstacle_mask

T = 0.075  # half a wall thickness: a wall's centre line sits this far behind its inner face


@dataclass(frozen=True)
class WorldSpec:
    """Everything the simulator needs to build and score one world."""

    name: str
    """World name as selected (``circuit``, ``map:/path/to/map.yaml``, ...)."""

    walls: Tuple[Box, ...]
    """Static obstacles: walls, blocks, furniture."""

    goal: GoalRegion
    """Goal region; the episode ends with +``goal_reward`` when the robot is inside."""

    start: Pose
    """The fixed start pose."""

    goal_reward: float
    """Reward for reaching the goal (:attr:`macn_nav.tasks.WorldTask.goal_reward`)."""

    start_region: Optional[StartRegion] = None
    """Where randomised starts come from; ``None``: the world has only its fixed start."""

    blocker: Tuple[Box, ...] = ()
    """Obstacles present only in some episodes (circuit2's bookshelf)."""

    blocker_probability: float = 0.0
    """Probability that ``blocker`` is present in an episode (circuit2: 0.4, paper §IV.B)."""

    route: Waypoints = ()
    """Centre line from the start to the goal (:attr:`macn_nav.tasks.WorldTask.route`); empty
    for map worlds."""


def _built_in(name, walls, blocker=(), blocker_probability=0.0) -> WorldSpec:
    """Build world ``name``: ``walls`` (and a ``blocker``) around its task in :data:`TASKS`."""
    task = TASKS[name]
    return WorldSpec(name=name, walls=walls, goal=task.goal, start=Pose(*task.start),
                     goal_reward=task.goal_reward, start_region=task.start_region,
                     blocker=blocker, blocker_probability=blocker_probability, route=task.route)


def _ring(x_max, y_max, island):
    """Four outer walls around the free rectangle [0, x_max] x [0, y_max] and a solid island."""
    return (wall(-T, -T, x_max + T, -T), wall(x_max + T, -T, x_max + T, y_max + T),
            wall(x_max + T, y_max + T, -T, y_max + T), wall(-T, y_max + T, -T, -T), island)


def circuit() -> WorldSpec:
    """
    Build a square corridor loop on the 6 m x 6 m footprint of gym-gazebo's Circuit_ql_1.

    Free space [0, 5.7]^2 around a 2.9 m square island: 1.4 m wide corridors, a centre line of
    4 x 4.3 m = 17.2 m around. The robot starts on the west corridor heading north; the goal
    disc (r = 0.5 m) sits in the north-east corner. Path: 2.15 m north + 4.3 m east - 0.5 m =
    5.95 m (about 300 steps at 0.2 m/s); the other way round is 10.25 m, beyond the 500-step
    horizon. Randomised starts: west corridor, y in [1.5, 3.0], path at most 7.3 m; route
    starts anywhere on the path (west then north corridor centre line).
    """
    return _built_in('circuit', _ring(5.7, 5.7, solid(1.4, 1.4, 4.3, 4.3)))


def circuit2() -> WorldSpec:
    """
    Build a corridor loop with a bookshelf that blocks the short route in 40 % of episodes.

    Free space [0, 4.3] x [0, 3] around a 2 m x 1 m island: a 1.3 m west hallway (room for a
    U-turn at 0.2 m/s and 1 rad/s, radius 0.2 m) and 1 m hallways elsewhere. Start on the west
    hallway 0.75 m below the island's top, heading north; goal disc (r = 0.4 m) in the north-east
    corner. Short route (north then east): 1.25 + 3.15 - 0.4 = 4.0 m (~200 steps). Long route
    (south, east, north): 0.75 + 3.15 + 2.0 - 0.4 = 5.5 m. The bookshelf fills the north hallway
    1 m past the island's west end; it is hidden behind the island at the fixed start and comes
    into view after ~0.2 m of driving north, and out of view again during the U-turn, so a
    policy must remember it. Seeing it, turning back (~1.5 m with the U-turn) and taking the
    long route is about 7 m (~350 steps), inside the 500-step cap.

    Scaling: gym-gazebo's Circuit_ql_2 is 9.2 m x 9.35 m with 1.4-1.9 m hallways; its detour
    would take ~25 m, which a 0.2 m/s robot cannot drive in 500 steps (10 m). This world keeps
    its idea (a loop, a blocked short route, backtracking) at under half its size.
    """
    return _built_in('circuit2', _ring(4.3, 3.0, solid(1.3, 1.0, 3.3, 2.0)),
                     blocker=(solid(2.3, 2.0, 2.65, 3.0),), blocker_probability=0.4)


def _furniture(x, y, size):
    """Make a square piece of furniture (chair 0.45 m, trash can 0.3 m) centred at (x, y)."""
    return solid(x - 0.5 * size, y - 0.5 * size, x + 0.5 * size, y + 0.5 * size)


CHAIR, TRASH_CAN = 0.45, 0.3


def levine_world() -> WorldSpec:
    """
    Build an office floor of 23 m x 13 m: hallways 1.8 m wide between solid room blocks.

    A main east-west hallway (y in [6, 7.8]), two north-south hallways (x in [2, 3.8] and
    [10, 11.8]), a north hallway joining them (a loop) and a lobby off the east part of the main
    hallway, with chairs and trash cans in the way. Start in the main hallway at x = 5.5 heading
    east; goal disc (r = 0.6 m) in the cross hallway 1.5 m north of the junction. Path: 5.4 m
    east + 2.4 m north - 0.6 m = 7.2 m (~360 steps), weaving past a chair and a trash can.
    Randomised starts: x in [5, 6.5] along the main hallway, path at most 7.7 m. The floor keeps
    the scale of a real building; only the start-goal distance is chosen to fit 500 steps.
    """
    x0, y0, x1, y1 = 0.5, 0.5, 23.5, 13.5
    outer = (wall(x0 - T, y0 - T, x1 + T, y0 - T), wall(x1 + T, y0 - T, x1 + T, y1 + T),
             wall(x1 + T, y1 + T, x0 - T, y1 + T), wall(x0 - T, y1 + T, x0 - T, y0 - T))
    rooms = (solid(0.5, 0.5, 2.0, 6.0), solid(3.8, 0.5, 10.0, 6.0), solid(11.8, 0.5, 23.5, 6.0),
             solid(0.5, 7.8, 2.0, 13.5), solid(3.8, 7.8, 10.0, 11.7),
             solid(11.8, 7.8, 16.0, 13.5), solid(21.0, 7.8, 23.5, 13.5),
             solid(16.0, 12.0, 21.0, 13.5))
    furniture = tuple(_furniture(x, y, size) for x, y, size in (
        (7.0, 7.3, CHAIR), (8.6, 6.35, TRASH_CAN), (11.45, 8.3, TRASH_CAN),
        (17.0, 9.0, CHAIR), (19.0, 10.5, CHAIR), (18.5, 8.6, CHAIR), (14.0, 7.45, TRASH_CAN),
        (3.45, 9.5, TRASH_CAN), (2.35, 3.0, CHAIR), (10.4, 2.5, CHAIR), (6.5, 12.3, CHAIR),
        (20.5, 6.4, TRASH_CAN)))
    return _built_in('levine_world', outer + rooms + furniture)


def lab() -> WorldSpec:
    """
    Build a furnished lab on circuit's 5.7 m x 5.7 m free floor: the stand-in real arena.

    The paper's robot ran in "an environment approximately similar in scale and size to circuit
    world ... set up using furniture" (§V.C). Here the island is two rows of desks with a 0.5 m
    gap, the north corridor has a partition with a 0.8 m doorway, and the goal disc (r = 0.5 m)
    is on the east side instead of the north-east corner, so the circuit-trained turn into the
    north-east corner overshoots it. A trash can stands against the west wall 1.3 m ahead of
    the start, a cabinet against the east wall south of the goal, a chair in the south-east
    corner. Start on the west corridor heading north; path: 1.8 m north + 4.3 m east through
    the doorway + 1.7 m south - 0.5 m = 7.3 m (~365 steps). Randomised starts: west corridor,
    y in [2.9, 3.5], path at most 7.6 m.
    """
    desks = (solid(1.4, 1.4, 2.6, 4.3), solid(3.1, 1.4, 4.3, 4.3))
    partition = (solid(2.9, 4.3, 3.05, 4.6), solid(2.9, 5.4, 3.05, 5.7))
    furniture = (_furniture(0.15, 4.5, TRASH_CAN), solid(5.2, 1.0, 5.7, 2.0),
                 _furniture(5.45, 0.25, CHAIR))
    return _built_in('lab', _ring(5.7, 5.7, desks[0]) + desks[1:] + partition + furniture)


WORLDS = {'circuit': circuit, 'circuit2': circuit2, 'levine_world': levine_world, 'lab': lab}
"""Built-in worlds by name; each function's docstring gives the geometry and path lengths."""


def map_world(path, start=None, goal=None, goal_reward: float = 500.0,
              unknown_is_obstacle: bool = False,
              robot: ScarabConfig = ScarabConfig()) -> WorldSpec:
    """
    Build a world from a map_server YAML; ``start``/``goal`` override the YAML's keys.

    ``start``: ``(x, y, yaw)``; ``goal``: a region or ``(x, y, radius)`` of a disc. An impossible
    task is refused with a :class:`SimError` that says why: ``robot``'s body at the start off
    the map or on an occupied cell, a goal with no free spot that the robot fits on, or a start
    already inside the goal.
    """
    info, grid, boxes = map_boxes(path, unknown_is_obstacle)
    start = start if start is not None else info.start
    if start is None:
        raise SimError(f'map world {path} needs a start pose: pass start=(x, y, yaw) or add '
                       "'start: [x, y, yaw]' to the YAML")
    goal = goal if goal is not None else info.goal
    if goal is None:
        raise SimError(f'map world {path} needs a goal: pass goal=(x, y, radius) or a region, '
                       "or add 'goal: [x, y, radius]' to the YAML")
    start = as_pose(start, 'start')
    try:
        goal = as_region(goal)
    except GoalError as error:
        raise SimError(str(error)) from error
    _check_task(info, obstacle_mask(grid, info, unknown_is_obstacle), start, goal, robot)
    return WorldSpec(name=f'{MAP_PREFIX}{path}', walls=tuple(boxes), goal=goal, start=start,
                     goal_reward=float(goal_reward))


def _check_task(info: MapInfo, occupied: np.ndarray, start: Pose, goal: GoalRegion,
                robot: ScarabConfig):
    """Raise :class:`SimError` when no episode of the task could go right (see map_world)."""
    body = Box(start.x, start.y, robot.length, robot.width, start.yaw)
    where = f'start ({start.x:g}, {start.y:g}, {start.yaw:g}) puts the ' \
            f'{robot.length:g} x {robot.width:g} m robot'
    within, rows, cols = footprint_cells(info, occupied.shape, body.corners())
    if not within:
        corners = map_corners(info, occupied.shape)
        low, high = corners.min(axis=0), corners.max(axis=0)
        raise SimError(f'{where} off the map, which spans x {low[0]:g} to {high[0]:g} and '
                       f'y {low[1]:g} to {high[1]:g}')
    hits = occupied[rows, cols]
    if hits.any():
        x, y = cell_centre(info, int(rows[hits][0]), int(cols[hits][0]))
        raise SimError(f'{where} on an occupied map cell at ({x:.2f}, {y:.2f})')
    # The goal is reachable where the disc inside the robot's body fits: on a point of the region
    # (sampled every half cell, and its centre for regions smaller than a cell) whose cell is
    # half a robot width clear of walls.
    x_min, y_min, x_max, y_max = region_bounds(goal)
    step = 0.5 * info.resolution
    xs, ys = np.meshgrid(np.arange(x_min, x_max + step, step), np.arange(y_min, y_max + step,
                                                                         step))
    points = np.stack([xs.ravel(), ys.ravel()], axis=1)
    points = np.concatenate([[(0.5 * (x_min + x_max), 0.5 * (y_min + y_max))],
                             points[inside(points[:, 0], points[:, 1], goal)]])
    if not clear_of(occupied, info, points, 0.5 * min(robot.length, robot.width)).any():
        raise SimError(f'goal {goal} lies in a wall or off the map: no free spot in it fits '
                       'the robot')
    if goal_reached(start, goal):
        raise SimError(f'start ({start.x:g}, {start.y:g}) is inside the goal {goal}: every '
                       'episode would end at once')


def get_world(name: str, **map_options) -> WorldSpec:
    """
    Return the world called ``name``: a key of :data:`WORLDS` or ``map:<path to map yaml>``.

    ``map_options`` (``start``, ``goal``, ``goal_reward``, ``unknown_is_obstacle``) apply to map
    worlds only.
    """
    if isinstance(name, str) and name.startswith(MAP_PREFIX):
        return map_world(name[len(MAP_PREFIX):], **map_options)
    if name not in WORLDS:
        raise SimError(f'unknown world {name!r}; choose one of {sorted(WORLDS)} or '
                       f"'{MAP_PREFIX}<path to map yaml>'")
    if map_options:
        raise SimError(f'options {sorted(map_options)} apply to map worlds only')
    return WORLDS[name]()
