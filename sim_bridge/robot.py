"""The Scarab robot: body, lidar mount and differential-drive kinematics (paper §V, DESIGN §4)."""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ScarabConfig:
    """Physical figures of the Scarab and of its control loop."""

    length: float = 0.30
    """Body length along the heading in metres (Scarab: 30 cm)."""

    width: float = 0.28
    """Body width in metres (Scarab: 28 cm)."""

    height: float = 0.20
    """Body height in metres (Scarab: 20 cm)."""

    mass: float = 8.0
    """Mass in kg (Scarab: 8 kg); recorded on the pybullet body, the motion is kinematic."""

    control_period: float = 0.1
    """Seconds each (linear, angular) command is held: one environment step (10 Hz, §V)."""

    lidar_height: float = 0.15
    """Height of the scan plane above the floor in metres."""

    lidar_forward: float = 0.0
    """Lidar mount ahead of the body centre in metres."""

    collision_range: float = 0.18
    """A beam shorter than this (metres, from the lidar) counts as a collision, like contact."""


def drive(poses: np.ndarray, linear: np.ndarray, angular: np.ndarray, dt: float) -> np.ndarray:
    """
    Move robots whose (linear, angular) commands are held for ``dt``, exactly on the arc.

    Differential drive is a unicycle in the plane.

    ``poses`` ``(B, 3)`` of ``(x, y, yaw)``; ``linear`` and ``angular`` ``(B,)`` in m/s and
    rad/s. With ``w = angular``: ``x' = x + v/w (sin(yaw + w dt) - sin(yaw))``,
    ``y' = y - v/w (cos(yaw + w dt) - cos(yaw))``, ``yaw' = yaw + w dt`` (wrapped to [-pi, pi));
    a straight line when ``w`` is 0. Returns the new ``(B, 3)`` poses.
    """
    yaw = poses[:, 2]
    turn = angular * dt
    # sin(a + t) - sin(a) = 2 cos(a + t/2) sin(t/2): the chord is v dt sinc(t / 2 pi), exact and
    # well conditioned down to t = 0 (np.sinc(x) = sin(pi x) / (pi x)).
    chord = linear * dt * np.sinc(turn / (2.0 * np.pi))
    mid = yaw + 0.5 * turn
    wrapped = np.mod(yaw + turn + np.pi, 2.0 * np.pi) - np.pi
    return np.stack([poses[:, 0] + chord * np.cos(mid), poses[:, 1] + chord * np.sin(mid),
                     wrapped], axis=1)
