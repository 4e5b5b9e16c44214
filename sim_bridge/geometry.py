"""
Plain 2-D geometry shared by the worlds, the map loader, the simulator and the renderer.

Coordinates follow REP 103: metres, x forward/east, y left/north, yaw counter-clockwise in radians.
"""

import math
from typing import NamedTuple, Tuple

import numpy as np


class SimError(ValueError):
    """Bad input to the simulator (world, map, pose, region, option); the message says what."""


class Pose(NamedTuple):
    """A planar pose in the world frame."""

    x: float
    """Position along the world x axis in metres."""

    y: float
    """Position along the world y axis in metres."""

    yaw: float
    """Heading in radians, counter-clockwise from the x axis."""


class Box(NamedTuple):
    """A vertical box standing on the floor: an obstacle or a wall piece."""

    cx: float
    """Centre x in metres."""

    cy: float
    """Centre y in metres."""

    sx: float
    """Full length along the box's own x axis in metres."""

    sy: float
    """Full width along the box's own y axis in metres."""

    yaw: float = 0.0
    """Rotation of the box about the vertical axis in radians."""

    def corners(self) -> np.ndarray:
        """Return the four footprint corners, shape ``(4, 2)``, counter-clockwise."""
        half = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * (0.5 * self.sx, 0.5 * self.sy)
        cos, sin = math.cos(self.yaw), math.sin(self.yaw)
        return half @ np.array([[cos, sin], [-sin, cos]]) + (self.cx, self.cy)


def as_pose(value, what: str = 'pose') -> Pose:
    """Return ``value`` (three numbers x, y, yaw) as a finite :class:`Pose`."""
    try:
        pose = Pose(*(float(item) for item in value))
    except (TypeError, ValueError) as error:
        raise SimError(f'{what} must be three numbers (x, y, yaw), got {value!r}') from error
    if not all(math.isfinite(item) for item in pose):
        raise SimError(f'{what} must be finite, got {value!r}')
    return pose


WALL_THICKNESS = 0.15
"""Thickness of a wall in metres (that of the gym-gazebo circuit walls)."""


def wall(x0: float, y0: float, x1: float, y1: float, thickness: float = WALL_THICKNESS) -> Box:
    """
    Make a wall of ``thickness`` whose centre line runs from ``(x0, y0)`` to ``(x1, y1)``.

    The wall is extended by half its thickness at both ends so that walls meeting at a corner
    close it without a gap.
    """
    length = math.hypot(x1 - x0, y1 - y0)
    if length <= 0.0:
        raise SimError(f'wall from ({x0}, {y0}) to ({x1}, {y1}) has no length')
    return Box(0.5 * (x0 + x1), 0.5 * (y0 + y1), length + thickness, thickness,
               math.atan2(y1 - y0, x1 - x0))


def solid(x_min: float, y_min: float, x_max: float, y_max: float) -> Box:
    """Make an axis-aligned solid block filling ``[x_min, x_max] x [y_min, y_max]``."""
    if not (x_max > x_min and y_max > y_min):
        raise SimError(f'block [{x_min}, {x_max}] x [{y_min}, {y_max}] is empty')
    return Box(0.5 * (x_min + x_max), 0.5 * (y_min + y_max), x_max - x_min, y_max - y_min)


def bounds(boxes) -> Tuple[float, float, float, float]:
    """``(x_min, y_min, x_max, y_max)`` of all box footprints."""
    points = np.concatenate([box.corners() for box in boxes])
    return (*points.min(axis=0), *points.max(axis=0))
