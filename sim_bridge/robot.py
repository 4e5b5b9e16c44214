"""
Differential-drive kinematics of the simulated Scarab.

Its figures, :class:`~macn_nav.robot.ScarabConfig`, live in the core (the goal checker needs
them without the simulator).
"""

import numpy as np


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
