"""Route starts: start poses drawn along a world's route, for a start curriculum."""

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
