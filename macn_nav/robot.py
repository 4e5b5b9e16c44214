"""
The Scarab robot's physical figures (paper §IV, DESIGN §4), shared by the robot and the simulator.

The goal checker takes its collision threshold from here, the map worlds their footprint check
and :mod:`sim_bridge` the body, lidar mount and control period it simulates.
"""

from dataclasses import dataclass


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
    """Seconds each (linear, angular) command is held: one environment step (10 Hz, paper §IV)."""

    lidar_height: float = 0.15
    """Height of the scan plane above the floor in metres."""

    lidar_forward: float = 0.0
    """Lidar mount ahead of the body centre in metres."""

    collision_range: float = 0.18
    """A beam shorter than this (metres, from the lidar) counts as a collision, like contact."""
