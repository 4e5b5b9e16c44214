"""
pybullet side of the simulator: one headless ``BulletClient`` holding a world and B robots.

All robots share one copy of the world. Collision groups keep them apart: walls are group 1, the
optional obstacles (circuit2's bookshelf) group 2, robots group 4. A robot's contact mask and its
rays' mask include group 2 only in episodes where the optional obstacles are present, and never
group 4, so robots neither see nor touch each other and B robots cost one ray batch.
"""

from contextlib import contextmanager
import ctypes
import math
import os
import sys

from macn_nav.robot import ScarabConfig
from macn_nav.scan import ScanSpec
import numpy as np
import pybullet
from pybullet_utils import bullet_client
from sim_bridge.lidar import Lidar
from sim_bridge.worlds import WorldSpec

WALLS, OPTIONAL, ROBOTS = 1, 2, 4
WALL_HEIGHT = 1.0
MAX_COMPOUND_SHAPES = 16
PARK = (0.0, 0.0, -10.0)  # robots wait here, below the floor and any scan plane


@contextmanager
def _stdout_to_stderr():
    """Send what C code writes to file descriptor 1 to descriptor 2 instead, while inside."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        ctypes.CDLL(None).fflush(None)  # C stdio may still hold the text for descriptor 1
        os.dup2(saved, 1)
        os.close(saved)


def bullet_client_direct() -> bullet_client.BulletClient:
    """
    Connect a headless pybullet client without a word on stdout.

    pybullet prints ``argv[0]=`` from C on connecting, which would break the one JSON line that
    ``macn_eval --json`` and the other CLIs end their stdout with; it goes to stderr instead.
    """
    with _stdout_to_stderr():
        return bullet_client.BulletClient(connection_mode=pybullet.DIRECT)


def _quaternion(yaw):
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


class BulletWorld:
    """A world's obstacles and ``num_robots`` kinematic Scarab bodies in one DIRECT client."""

    def __init__(self, world: WorldSpec, num_robots: int = 1,
                 robot: ScarabConfig = ScarabConfig(), spec: ScanSpec = ScanSpec(),
                 ray_threads: int = 1):
        """Build the bodies; ``ray_threads`` is pybullet's ``numThreads`` for ray batches."""
        self.world, self.robot = world, robot
        self.client = bullet_client_direct()
        self._static_body(world.walls, WALLS)
        if world.blocker:
            self._static_body(world.blocker, OPTIONAL)
        shape = self.client.createCollisionShape(
            pybullet.GEOM_BOX, halfExtents=[0.5 * robot.length, 0.5 * robot.width,
                                            0.5 * robot.height])
        self._robots = []
        for _ in range(num_robots):
            body = self.client.createMultiBody(robot.mass, shape, basePosition=PARK)
            self._robots.append(body)
        self._robot_index = {body: index for index, body in enumerate(self._robots)}
        self.masks = np.full(num_robots, WALLS, dtype=np.int64)
        for index in range(num_robots):
            self.set_optional_present(index, False)
        self.lidar = Lidar(self.client, spec, robot.lidar_height, robot.lidar_forward,
                           ray_threads)

    def _static_body(self, boxes, group):
        """
        Add fixed multibodies made of ``boxes``, at most 16 per compound shape.

        16 is pybullet's limit: ``createCollisionShapeArray`` silently drops further shapes.
        """
        for first in range(0, len(boxes), MAX_COMPOUND_SHAPES):
            chunk = boxes[first:first + MAX_COMPOUND_SHAPES]
            shape = self.client.createCollisionShapeArray(
                [pybullet.GEOM_BOX] * len(chunk),
                halfExtents=[[0.5 * box.sx, 0.5 * box.sy, 0.5 * WALL_HEIGHT] for box in chunk],
                collisionFramePositions=[[box.cx, box.cy, 0.5 * WALL_HEIGHT] for box in chunk],
                collisionFrameOrientations=[_quaternion(box.yaw) for box in chunk])
            body = self.client.createMultiBody(0.0, shape)
            # The mask must not contain ROBOTS: pybullet pairs bodies when either side's mask
            # accepts the other's group, so only the robot's mask may decide.
            self.client.setCollisionFilterGroupMask(body, -1, group, WALLS | OPTIONAL)

    @property
    def num_robots(self) -> int:
        """Return the number of robots (B)."""
        return len(self._robots)

    def set_optional_present(self, index: int, present: bool):
        """Whether robot ``index`` lives in an episode with the optional obstacles."""
        self.masks[index] = WALLS | OPTIONAL if present else WALLS
        self.client.setCollisionFilterGroupMask(self._robots[index], -1, ROBOTS,
                                                int(self.masks[index]))

    def contacts(self, poses: np.ndarray) -> np.ndarray:
        """
        ``(B,)`` bool: robot body touching (or inside) an obstacle at ``poses`` ``(B, 3)``.

        Robots are parked below the floor except during this check: ray batches slow down ~8x
        when they must skip the robots' bodies, even filtered out.
        """
        z = 0.5 * self.robot.height
        for body, (x, y, yaw) in zip(self._robots, poses):
            self.client.resetBasePositionAndOrientation(body, (x, y, z), _quaternion(yaw))
        self.client.performCollisionDetection()
        touching = np.zeros(self.num_robots, dtype=bool)
        for point in self.client.getContactPoints():
            if point[8] <= 0.0:
                for body in (point[1], point[2]):
                    if body in self._robot_index:
                        touching[self._robot_index[body]] = True
        self._park()
        return touching

    def _park(self):
        for body in self._robots:
            self.client.resetBasePositionAndOrientation(body, PARK, (0, 0, 0, 1))

    def scan(self, poses: np.ndarray, indices=None) -> np.ndarray:
        """
        Noise-free REP 117 ranges ``(len(poses), beams)`` of robots ``indices`` at ``poses``.

        ``indices`` default to all robots.
        """
        masks = self.masks if indices is None else self.masks[np.asarray(indices)]
        return self.lidar.cast(poses, masks)

    def close(self):
        """Disconnect the pybullet client."""
        if self.client is not None:
            self.client.disconnect()
            self.client = None
