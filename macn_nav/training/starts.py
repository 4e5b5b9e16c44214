"""Route starts: start poses drawn along a world's route, for a start curriculum."""

import math

from macn_nav.training.settings import TrainError
import numpy as np


class RouteStarts:
    """Start poses drawn uniformly along a polyline route, heading along it (with jitter)."""

    def __init__(self, route, goal_margin: float, heading_jitter: float = 0.2):
        points = np.asarray(route, dtype=np.float64)
        if points.ndim != 2 or points.shape[0] < 2 or points.shape[1] != 2:
            raise TrainError(f'a route needs at least two (x, y) points, got {route!r}')
        self.points, self.segments = points, np.diff(points, axis=0)
        self.ends = np.cumsum(np.hypot(self.segments[:, 0], self.segments[:, 1]))
        self.usable = self.ends[-1] - goal_margin
        if self.usable <= 0.0:
            raise TrainError('the route is shorter than its goal margin')
        self.heading_jitter = heading_jitter

    def sample(self, rng) -> tuple:
        """``(x, y, yaw)`` with ``rng`` a numpy generator."""
        along = rng.uniform(0.0, self.usable)
        segment = min(int(np.searchsorted(self.ends, along)), len(self.segments) - 1)
        begin = self.ends[segment] - np.hypot(*self.segments[segment])
        fraction = (along - begin) / np.hypot(*self.segments[segment])
        x, y = self.points[segment] + fraction * self.segments[segment]
        heading = math.atan2(self.segments[segment][1], self.segments[segment][0])
        return float(x), float(y), heading + rng.uniform(-1.0, 1.0) * self.heading_jitter
