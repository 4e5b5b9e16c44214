"""
The start curriculum: episodes begun on a world's route or its start region turned round.

Both are training aids (the policy is scored from the world's own starts only): a route start
puts the robot anywhere on the centre line to the goal, so the goal reward is found early; a
reversed start puts it in the start region heading the other way, so a route that begins
behind the robot (circuit2's long way round) is driven from the first episodes instead of
waiting for a random U-turn.
"""

import math
from typing import Optional, Tuple

from macn_nav.tasks import Polyline
from macn_nav.training.settings import TrainError


class RouteStarts:
    """Start poses drawn uniformly along a polyline route, heading along it (with jitter)."""

    def __init__(self, route, goal_margin: float, heading_jitter: float = 0.2):
        try:
            self.route = Polyline(route)
        except ValueError as error:
            raise TrainError(str(error)) from None
        self.usable = self.route.length - goal_margin
        if self.usable <= 0.0:
            raise TrainError('the route is shorter than its goal margin')
        self.heading_jitter = heading_jitter

    def sample(self, rng) -> tuple:
        """``(x, y, yaw)`` with ``rng`` a numpy generator."""
        along = rng.uniform(0.0, self.usable)
        segment, (x, y) = self.route.locate(along)
        heading = self.route.heading(segment)
        return float(x), float(y), heading + rng.uniform(-1.0, 1.0) * self.heading_jitter


class StartCurriculum:
    """
    Which start each episode gets: a route point, a reversed start, or the world's own.

    One uniform draw per episode from the caller's generator decides: below ``route_fraction``
    a :class:`RouteStarts` point, below ``route_fraction + reverse_fraction`` a start drawn from
    the world's start region with its heading turned by pi, otherwise the world's own start
    (the simulator's, drawn as without a curriculum). With both fractions 0 nothing is drawn,
    so runs without a curriculum keep their random stream.
    """

    def __init__(self, world, route_fraction: float = 0.0, reverse_fraction: float = 0.0):
        if route_fraction + reverse_fraction > 1.0:
            raise TrainError('route_start_fraction + reverse_start_fraction must be at most 1, '
                             f'got {route_fraction} + {reverse_fraction}')
        self.route = None
        if route_fraction > 0.0:
            if not world.route:
                raise TrainError(f'world {world.name} has no route for route starts')
            self.route = RouteStarts(world.route,
                                     goal_margin=getattr(world.goal, 'radius', 0.5) + 0.3)
        if reverse_fraction > 0.0 and world.start_region is None:
            raise TrainError(f'world {world.name} has no start region to reverse')
        self.region = world.start_region
        self.route_fraction, self.reverse_fraction = route_fraction, reverse_fraction

    @property
    def every_episode(self) -> bool:
        """Whether every episode begins at a curriculum start (none at the world's own)."""
        return self.route_fraction + self.reverse_fraction >= 1.0

    def draw(self, rng) -> Optional[Tuple[float, float, float]]:
        """Draw the start ``(x, y, yaw)`` of a curriculum episode; None: the world's own start."""
        if self.route_fraction + self.reverse_fraction <= 0.0:
            return None
        choice = rng.random()
        if choice < self.route_fraction:
            return self.route.sample(rng)
        if choice < self.route_fraction + self.reverse_fraction:
            x, y, yaw = self.region.sample(rng)
            return x, y, math.remainder(yaw + math.pi, 2.0 * math.pi)
        return None
