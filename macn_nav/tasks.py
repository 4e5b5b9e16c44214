"""
Each world's navigation task without its walls: goal, starts, route and the teacher's paths.

The robot side reads its goal region from here (the goal checker's ``world`` parameter) and
training its starts, route and teacher paths, without pybullet or Gymnasium;
:mod:`sim_bridge.worlds` builds the walls and obstacles around these tasks (its world functions'
docstrings give the geometry and the path lengths). A map world (``map:<yaml>``) keeps its task
in its YAML's ``start`` and ``goal`` keys; :func:`world_goal` reads only the goal.

Poses are ``(x, y, yaw)`` tuples and points ``(x, y)`` tuples in the world frame (REP 103):
metres, yaw counter-clockwise in radians. A route or path is read as a :class:`Polyline`.
"""

from dataclasses import dataclass
import math
from pathlib import PurePath
from typing import Dict, Optional, Tuple

from macn_nav.goal import as_region, CircleRegion, GoalError, GoalRegion
from macn_nav.params_files import read_yaml
import numpy as np

MAP_PREFIX = 'map:'
"""World names that start with this name a map_server YAML: ``map:<path to map yaml>``."""

Point = Tuple[float, float]
Waypoints = Tuple[Point, ...]


class Polyline:
    """
    Straight segments through ``points``, parametrised by the arc length from the first point.

    The point at arc length ``s`` on segment ``k`` is ``points[k] + (s - starts[k]) / lengths[k]
    * vectors[k]``. The segment lengths and the arc lengths at which the segments start are
    summed once, in order, so route starts and the path teacher read a route alike.
    """

    def __init__(self, points):
        """``points``: ``(x, y)`` waypoints, at least two; raises ValueError otherwise."""
        self.points = np.asarray(points, dtype=np.float64)
        if self.points.ndim != 2 or self.points.shape[0] < 2 or self.points.shape[1] != 2:
            raise ValueError(f'a route needs at least two (x, y) points, got {points!r}')
        self.vectors = np.diff(self.points, axis=0)
        self.lengths = [float(np.hypot(*vector)) for vector in self.vectors]
        self.starts = [0.0]
        for length in self.lengths[:-1]:
            self.starts.append(self.starts[-1] + length)
        self.length = self.starts[-1] + self.lengths[-1]

    def locate(self, along) -> Tuple[int, np.ndarray]:
        """Return the segment that holds arc length ``along`` and the point there."""
        for index, (start, length) in enumerate(zip(self.starts, self.lengths)):
            if along <= start + length:
                return index, self.points[index] + max(along - start, 0.0) / length \
                    * self.vectors[index]
        return len(self.lengths) - 1, self.points[-1]  # beyond the end: the last point

    def point_at(self, along) -> np.ndarray:
        """Return the point ``along`` metres from the first point (the last point beyond it)."""
        return self.locate(along)[1]

    def heading(self, segment: int) -> float:
        """Direction of segment ``segment`` in radians."""
        return math.atan2(self.vectors[segment][1], self.vectors[segment][0])

    def project(self, position, low, high) -> float:
        """Arc length in ``[low, high]`` of the point nearest to ``position`` (``(2,)`` array)."""
        best, best_distance = low, math.inf
        for begin, vector, start, length in zip(self.points[:-1], self.vectors, self.starts,
                                                self.lengths):
            along = start + np.clip(np.dot(position - begin, vector) / length ** 2, 0.0, 1.0) \
                * length
            along = min(max(along, low), high)
            if start - 1e-9 <= along <= start + length + 1e-9:
                point = begin + (along - start) / length * vector
                distance = float(np.hypot(*(position - point)))
                if distance < best_distance:
                    best, best_distance = along, distance
        return best


@dataclass(frozen=True)
class StartRegion:
    """Where randomised starts are drawn: a corridor centre-line segment, heading along it."""

    x0: float
    """Segment start x in metres."""

    y0: float
    """Segment start y in metres."""

    x1: float
    """Segment end x in metres; the nominal heading points from (x0, y0) to (x1, y1)."""

    y1: float
    """Segment end y in metres."""

    lateral: float = 0.2
    """Largest sideways offset from the segment in metres (uniform)."""

    heading_jitter: float = 0.3
    """Largest heading deviation from the segment direction in radians (uniform)."""

    def sample(self, rng) -> Tuple[float, float, float]:
        """One start pose ``(x, y, yaw)`` drawn with the numpy generator ``rng``."""
        along, side, turn = rng.uniform(0.0, 1.0), rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0)
        heading = math.atan2(self.y1 - self.y0, self.x1 - self.x0)
        x = self.x0 + along * (self.x1 - self.x0) - math.sin(heading) * side * self.lateral
        y = self.y0 + along * (self.y1 - self.y0) + math.cos(heading) * side * self.lateral
        return x, y, heading + turn * self.heading_jitter


@dataclass(frozen=True)
class WorldTask:
    """The task of one built-in world: where episodes start and what ends them at the goal."""

    goal: GoalRegion
    """Goal region; an episode ends with +``goal_reward`` when the robot is inside."""

    start: Tuple[float, float, float]
    """The fixed start pose ``(x, y, yaw)``."""

    goal_reward: float
    """
    Reward for reaching the goal (paper §IV.B: 500 on circuit and levine_world, 1000 on
    circuit2)."""

    start_region: Optional[StartRegion] = None
    """Where randomised starts come from; ``None``: the world has only its fixed start."""

    route: Waypoints = ()
    """Centre-line waypoints ``(x, y)`` from the start to the goal; training can start episodes
    anywhere along it (``macn_train``'s ``route_start_fraction``). Empty: no route known."""

    teacher_route: Waypoints = ()
    """The path teacher's waypoints where they leave the centre line (around furniture);
    empty: the teacher follows ``route``."""

    blocked_route: Waypoints = ()
    """The path teacher's waypoints in episodes with the blocker present (a detour); empty:
    the same path as without it."""

    @property
    def teacher_paths(self) -> Dict[bool, Waypoints]:
        """Return the path teacher's waypoints by blocker presence (``{False: .., True: ..}``)."""
        free = self.teacher_route or self.route
        return {False: free, True: self.blocked_route or free}


TASKS = {
    'circuit': WorldTask(
        goal=CircleRegion(5.0, 5.0, 0.5), start=(0.7, 2.85, math.pi / 2), goal_reward=500.0,
        start_region=StartRegion(0.7, 1.5, 0.7, 3.0, lateral=0.25, heading_jitter=0.3),
        route=((0.7, 1.5), (0.7, 5.0), (5.0, 5.0))),
    'circuit2': WorldTask(
        goal=CircleRegion(3.8, 2.5, 0.4), start=(0.65, 1.25, math.pi / 2), goal_reward=1000.0,
        start_region=StartRegion(0.65, 0.6, 0.65, 1.25, lateral=0.05, heading_jitter=0.2),
        route=((0.65, 0.6), (0.65, 2.5), (3.8, 2.5)),
        # The same as unblocked until the bookshelf shows in several beams (from y ~ 1.65: the
        # pursuit looks 0.4 m ahead of the first bend), then a right swing, a left U-turn in the
        # north-west corner and the long way round (south, east, north).
        blocked_route=((0.65, 0.6), (0.65, 2.05), (0.95, 2.35), (0.65, 2.65), (0.4, 2.3),
                       (0.45, 0.5), (3.8, 0.5), (3.8, 2.5))),
    'levine_world': WorldTask(
        goal=CircleRegion(10.9, 9.3, 0.6), start=(5.5, 6.9, 0.0), goal_reward=500.0,
        start_region=StartRegion(5.0, 6.9, 6.5, 6.9, lateral=0.3, heading_jitter=0.3),
        route=((5.0, 6.9), (10.9, 6.9), (10.9, 9.3)),
        # Past the chair on its south side and the trash can on its north side.
        teacher_route=((5.0, 6.9), (6.3, 6.85), (7.0, 6.65), (7.8, 6.8), (8.6, 7.1),
                       (9.6, 7.0), (10.9, 7.0), (10.9, 9.3))),
    'lab': WorldTask(
        goal=CircleRegion(5.0, 3.3, 0.5), start=(0.7, 3.2, math.pi / 2), goal_reward=500.0,
        start_region=StartRegion(0.7, 2.9, 0.7, 3.5, lateral=0.2, heading_jitter=0.3),
        route=((0.7, 2.9), (0.7, 5.0), (5.0, 5.0), (5.0, 3.3))),
}
"""The built-in worlds' tasks by world name (:data:`sim_bridge.worlds.WORLDS` has the walls)."""


def map_goal(path) -> GoalRegion:
    """Return a map world's goal: its map YAML's ``goal: [x, y, radius]`` key, read alone."""
    data = read_yaml(path, GoalError, 'map YAML')
    if not isinstance(data, dict) or 'goal' not in data:
        raise GoalError(f"map YAML {path} has no 'goal: [x, y, radius]' key")
    return as_region(data['goal'])


def world_goal(name: str) -> GoalRegion:
    """Return the goal of world ``name``: a key of :data:`TASKS` or ``map:<path to map yaml>``."""
    if isinstance(name, str) and name.startswith(MAP_PREFIX):
        return map_goal(name[len(MAP_PREFIX):])
    if name not in TASKS:
        raise GoalError(f'unknown world {name!r}; choose one of {sorted(TASKS)} or '
                        f"'{MAP_PREFIX}<path to map yaml>'")
    return TASKS[name].goal


def world_label(name: str) -> str:
    """
    Return world ``name`` as one file-name component, for run directories and figures.

    A named world is its own label; ``map:<dir>/<stem>.yaml`` becomes ``map_<dir>_<stem>``
    (map_server YAMLs are often all called ``map.yaml``, so the folder names the map).
    """
    if isinstance(name, str) and name.startswith(MAP_PREFIX):
        path = PurePath(name[len(MAP_PREFIX):])
        return '_'.join(part for part in ('map', path.parent.name, path.stem) if part)
    return name


def world_options(source) -> dict:
    """Return the map-world options (``start``, ``goal``) that ``source`` (flags, preset) sets."""
    return {key: getattr(source, key) for key in ('start', 'goal')
            if getattr(source, key, None) is not None}
