"""
The start curriculum: episodes begun on the route, the start region turned round, or anywhere.

All are training aids (the policy is scored from the world's own starts only): a route start
puts the robot anywhere on the centre line to the goal clear of obstacles, so the goal reward
is found early; a reversed start puts it in the start region heading the other way, so a route
that begins behind the robot (circuit2's long way round) is driven from the first episodes
instead of waiting for a random U-turn; a free start (exploring starts) puts it anywhere clear
of every obstacle, heading anywhere, so every place and heading is seen without a drawn path.
"""

import math
from typing import Optional, Tuple

from macn_nav.goal import region_bounds
from macn_nav.robot import ScarabConfig
from macn_nav.tasks import Polyline
from macn_nav.training.settings import TrainError
import numpy as np
from sim_bridge.geometry import bounds


START_SHARES = ('route_start_fraction', 'reverse_start_fraction', 'free_start_fraction')
"""The settings (:class:`~macn_nav.training.settings.TrainSettings` fields, ``bench/peers.py``
flags) that give each kind of curriculum start its share of the episodes, in draw order."""

FREE_CLEARANCE = 0.35
"""Least distance in metres from a free or route start to any obstacle: twice the collision
range (:attr:`macn_nav.robot.ScarabConfig.collision_range`, 0.18 m) less a centimetre."""

FREE_GOAL_MARGIN = 0.5
"""Free starts stay this far (metres) outside the goal region's bounding box."""


class Obstacles:
    """A world's walls and its blocker (as if it were there), for the distance to the nearest."""

    def __init__(self, world):
        boxes = tuple(world.walls) + tuple(world.blocker)
        self.area = bounds(boxes)
        self.centres = np.array([(box.cx, box.cy) for box in boxes])
        self.halves = 0.5 * np.array([(box.sx, box.sy) for box in boxes])
        self.turns = np.array([box.yaw for box in boxes])

    def clearance_at(self, x: float, y: float) -> float:
        """Distance in metres from ``(x, y)`` to the nearest obstacle (0 inside one)."""
        offset = np.array([x, y]) - self.centres
        cos, sin = np.cos(self.turns), np.sin(self.turns)
        local = np.stack([cos * offset[:, 0] + sin * offset[:, 1],
                          -sin * offset[:, 0] + cos * offset[:, 1]], axis=1)
        outside = np.maximum(np.abs(local) - self.halves, 0.0)
        return float(np.hypot(outside[:, 0], outside[:, 1]).min())


class FreeStarts:
    """
    Start poses drawn uniformly over a world's free floor, any heading (exploring starts).

    ``obstacles`` is the world's :class:`Obstacles` when the caller has built it already.
    """

    def __init__(self, world, clearance: float = FREE_CLEARANCE,
                 goal_margin: float = FREE_GOAL_MARGIN, draws: int = 10_000,
                 obstacles: Optional[Obstacles] = None):
        if clearance <= ScarabConfig().collision_range:
            raise TrainError(f'a free start needs more clearance than the collision range, '
                             f'got {clearance}')
        self.obstacles = obstacles if obstacles is not None else Obstacles(world)
        x_min, y_min, x_max, y_max = region_bounds(world.goal)
        self.goal = (x_min - goal_margin, y_min - goal_margin, x_max + goal_margin,
                     y_max + goal_margin)
        self.clearance, self.draws = clearance, draws

    def sample(self, rng) -> tuple:
        """``(x, y, yaw)`` with ``rng`` a numpy generator (rejection sampling)."""
        x_min, y_min, x_max, y_max = self.obstacles.area
        g_x0, g_y0, g_x1, g_y1 = self.goal
        for _ in range(self.draws):
            x, y = rng.uniform(x_min, x_max), rng.uniform(y_min, y_max)
            yaw = rng.uniform(-math.pi, math.pi)
            near_goal = g_x0 <= x <= g_x1 and g_y0 <= y <= g_y1
            if not near_goal and self.obstacles.clearance_at(x, y) >= self.clearance:
                return float(x), float(y), float(yaw)
        raise TrainError(f'no free start in {self.draws} draws: the world has no floor '
                         f'{self.clearance} m clear of its obstacles')


class RouteStarts:
    """
    Start poses drawn uniformly along a polyline route, heading along it (with jitter).

    With ``obstacles`` a draw closer than ``clearance`` to one is drawn again: a centre line can
    pass a piece of furniture (levine_world's runs 0.175 m from a chair, inside the robot's
    collision range), and a start there would end on its first step.
    """

    def __init__(self, route, goal_margin: float, heading_jitter: float = 0.2,
                 obstacles: Optional[Obstacles] = None, clearance: float = FREE_CLEARANCE,
                 draws: int = 1_000):
        try:
            self.route = Polyline(route)
        except ValueError as error:
            raise TrainError(str(error)) from None
        self.usable = self.route.length - goal_margin
        if self.usable <= 0.0:
            raise TrainError('the route is shorter than its goal margin')
        self.heading_jitter = heading_jitter
        self.obstacles, self.clearance, self.draws = obstacles, clearance, draws

    def sample(self, rng) -> tuple:
        """``(x, y, yaw)`` with ``rng`` a numpy generator (rejection sampling with obstacles)."""
        for _ in range(self.draws):
            along = rng.uniform(0.0, self.usable)
            segment, (x, y) = self.route.locate(along)
            heading = self.route.heading(segment)
            yaw = heading + rng.uniform(-1.0, 1.0) * self.heading_jitter
            if self.obstacles is None or self.obstacles.clearance_at(x, y) >= self.clearance:
                return float(x), float(y), yaw
        raise TrainError(f'no route start in {self.draws} draws: the route is nowhere '
                         f'{self.clearance} m clear of its obstacles')


class StartCurriculum:
    """
    Which start each episode gets: a route point, a reversed or free start, or the world's own.

    One uniform draw per episode from the caller's generator decides: below ``route_fraction``
    a :class:`RouteStarts` point, then (the next ``reverse_fraction``) a start drawn from the
    world's start region with its heading turned by pi, then (the next ``free_fraction``) a
    :class:`FreeStarts` pose, otherwise the world's own start (the simulator's, drawn as
    without a curriculum). With every fraction 0 nothing is drawn, so runs without a
    curriculum keep their random stream.
    """

    def __init__(self, world, route_fraction: float = 0.0, reverse_fraction: float = 0.0,
                 free_fraction: float = 0.0):
        if route_fraction + reverse_fraction + free_fraction > 1.0:
            raise TrainError('route_start_fraction + reverse_start_fraction + '
                             'free_start_fraction must be at most 1, got '
                             f'{route_fraction} + {reverse_fraction} + {free_fraction}')
        obstacles = Obstacles(world) if route_fraction + free_fraction > 0.0 else None
        self.route = None
        if route_fraction > 0.0:
            if not world.route:
                raise TrainError(f'world {world.name} has no route for route starts')
            self.route = RouteStarts(world.route,
                                     goal_margin=getattr(world.goal, 'radius', 0.5) + 0.3,
                                     obstacles=obstacles)
        if reverse_fraction > 0.0 and world.start_region is None:
            raise TrainError(f'world {world.name} has no start region to reverse')
        self.region = world.start_region
        self.free = FreeStarts(world, obstacles=obstacles) if free_fraction > 0.0 else None
        self.route_fraction, self.reverse_fraction = route_fraction, reverse_fraction
        self.free_fraction = free_fraction
        self.total = route_fraction + reverse_fraction + free_fraction

    @classmethod
    def from_settings(cls, world, settings) -> 'StartCurriculum':
        """Build the curriculum of ``settings``' :data:`START_SHARES` (any object with them)."""
        return cls(world, *(getattr(settings, name) for name in START_SHARES))

    @property
    def every_episode(self) -> bool:
        """Whether every episode begins at a curriculum start (none at the world's own)."""
        return self.total >= 1.0

    def draw(self, rng) -> Optional[Tuple[float, float, float]]:
        """Draw the start ``(x, y, yaw)`` of a curriculum episode; None: the world's own start."""
        if self.total <= 0.0:
            return None
        choice = rng.random()
        if choice < self.route_fraction:
            return self.route.sample(rng)
        if choice < self.route_fraction + self.reverse_fraction:
            x, y, yaw = self.region.sample(rng)
            return x, y, math.remainder(yaw + math.pi, 2.0 * math.pi)
        if choice < self.total:
            return self.free.sample(rng)
        return None
