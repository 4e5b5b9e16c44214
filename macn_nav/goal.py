"""
Pose-based goal regions and the goal test shared by the ROS goal checker and the simulator.

A goal is reached when the robot's position (the pose's ``x, y``; heading is ignored) lies inside
the region, boundary included. Two region types cover the worlds and the lab:

* :class:`CircleRegion` ``(x, y, radius)``: a disc, the "bullseye" of the paper's figures;
* :class:`RectRegion` ``(x_min, y_min, x_max, y_max)``: an axis-aligned rectangle in the world
  (or motion-capture) frame, e.g. a taped area on the lab floor.

Both have a plain-dict form (``{'type': 'circle', 'x': .., 'y': .., 'radius': ..}`` and
``{'type': 'rect', 'x_min': .., ...}``) for ROS parameters and YAML. Unusable regions raise
:class:`GoalError`; the simulator reports them as its own ``SimError``.
"""

import math
from typing import NamedTuple, Union

import numpy as np


class GoalError(ValueError):
    """A goal region (or a world's goal) that cannot be used; the message says why."""


class CircleRegion(NamedTuple):
    """A disc-shaped goal region."""

    x: float
    """Centre x in metres (world / motion-capture frame)."""

    y: float
    """Centre y in metres."""

    radius: float
    """Radius in metres; positive."""


class RectRegion(NamedTuple):
    """An axis-aligned rectangular goal region."""

    x_min: float
    """Lowest x in metres."""

    y_min: float
    """Lowest y in metres."""

    x_max: float
    """Highest x in metres."""

    y_max: float
    """Highest y in metres."""


GoalRegion = Union[CircleRegion, RectRegion]


def validate_region(region) -> GoalRegion:
    """Return ``region`` if it is a usable region, else raise :class:`GoalError`."""
    if isinstance(region, CircleRegion):
        if not (all(math.isfinite(value) for value in region) and region.radius > 0.0):
            raise GoalError(f'circle goal needs finite centre and radius > 0, got {region}')
        return region
    if isinstance(region, RectRegion):
        if not (all(math.isfinite(value) for value in region)
                and region.x_max > region.x_min and region.y_max > region.y_min):
            raise GoalError('rect goal needs finite x_min < x_max and y_min < y_max, got '
                            f'{region}')
        return region
    raise GoalError(f'goal region must be a CircleRegion or RectRegion, got {region!r}')


def as_region(value) -> GoalRegion:
    """Return ``value``, a region or three numbers ``(x, y, radius)`` of a disc, as a region."""
    if not isinstance(value, (CircleRegion, RectRegion)):
        try:
            value = CircleRegion(*(float(item) for item in value))
        except (TypeError, ValueError) as error:
            raise GoalError(f'goal must be a region or three numbers (x, y, radius), got '
                            f'{value!r}') from error
    return validate_region(value)


def inside(x, y, region: GoalRegion):
    """Whether positions ``(x, y)`` lie inside ``region``: bools, numpy arrays or scalars alike."""
    if isinstance(region, CircleRegion):
        return np.hypot(x - region.x, y - region.y) <= region.radius
    if isinstance(region, RectRegion):
        return ((x >= region.x_min) & (x <= region.x_max)
                & (y >= region.y_min) & (y <= region.y_max))
    raise GoalError(f'goal region must be a CircleRegion or RectRegion, got {region!r}')


def region_bounds(region: GoalRegion):
    """``(x_min, y_min, x_max, y_max)`` of ``region``."""
    if isinstance(region, CircleRegion):
        return (region.x - region.radius, region.y - region.radius, region.x + region.radius,
                region.y + region.radius)
    if isinstance(region, RectRegion):
        return tuple(region)
    raise GoalError(f'goal region must be a CircleRegion or RectRegion, got {region!r}')


def goal_reached(pose, region: GoalRegion) -> bool:
    """Whether the position of ``pose`` (anything with ``[0]`` = x, ``[1]`` = y) is inside."""
    return bool(inside(float(pose[0]), float(pose[1]), region))


def region_to_dict(region: GoalRegion) -> dict:
    """Plain-dict form of a region, for parameters and YAML."""
    kind = 'circle' if isinstance(validate_region(region), CircleRegion) else 'rect'
    return {'type': kind, **region._asdict()}


def region_from_dict(data: dict) -> GoalRegion:
    """Inverse of :func:`region_to_dict`; wrong or missing keys raise :class:`GoalError`."""
    types = {'circle': CircleRegion, 'rect': RectRegion}
    if not isinstance(data, dict) or data.get('type') not in types:
        raise GoalError(f"goal region needs 'type' in {sorted(types)}, got {data!r}")
    cls = types[data['type']]
    fields = set(data) - {'type'}
    if fields != set(cls._fields):
        raise GoalError(f'{data["type"]} goal region needs exactly {list(cls._fields)}, got '
                        f'{sorted(fields)}')
    try:
        return validate_region(cls(**{name: float(data[name]) for name in cls._fields}))
    except (TypeError, ValueError) as error:
        if isinstance(error, GoalError):
            raise
        raise GoalError(f'goal region values must be numbers: {data!r}') from error
