"""
A scripted wall-following controller: a sanity check that the worlds are navigable.

It keeps the wall on one side at ``target`` metres (proportional on the nearest range in the
side sector) and turns away at full rate at inside corners (something closer than
``front_limit`` ahead while the wall is still beside it).
It reads only the observation, like the learned policy, and answers with action indices.
"""

from dataclasses import dataclass
import math
from typing import NamedTuple, Optional, Tuple

from macn_nav.actions import ActionSet
from macn_nav.scan import ScanSpec
from macn_nav.tasks import Polyline
import numpy as np


@dataclass(frozen=True)
class WallFollower:
    """Follows the wall on the ``side`` (+1 left, -1 right) of the robot."""

    side: int = -1
    """+1 keeps the wall on the left, -1 on the right."""

    target: float = 0.55
    """Desired distance to the wall in metres."""

    gain: float = 2.5
    """Angular rate (rad/s) per metre of distance error."""

    front_limit: float = 0.6
    """Ahead closer than this (metres) -> turn away from the wall at full rate."""

    action_set: ActionSet = ActionSet()
    """The discrete actions to answer with."""

    spec: ScanSpec = ScanSpec()
    """How to read the observation."""

    def act(self, observation: np.ndarray) -> int:
        """Choose the action index for one normalised observation ``(beams,)``."""
        ranges = np.asarray(observation, dtype=np.float64) * self.spec.range_max
        angles = self.spec.angles()
        ahead = ranges[np.abs(angles) <= math.radians(20.0)].min()
        sector = (self.side * angles >= math.radians(30.0)) & \
            (self.side * angles <= math.radians(110.0))
        beside = ranges[sector].min()
        rate = self.side * self.gain * (beside - self.target)
        if ahead < self.front_limit and beside < 2.0 * self.target:
            # Blocked ahead with the wall beside us: an inside corner, turn away from the wall.
            rate = -self.side * max(abs(rate), 1.0)
        return self.action_set.nearest(self.action_set.forward_speed, rate)


class Demo(NamedTuple):
    """A scripted episode: fixed opening actions, then a wall follower."""

    world: str
    """World name."""

    controller: WallFollower
    """Controller after the opening."""

    opening: Tuple[int, ...] = ()
    """Action indices played first."""

    options: Optional[dict] = None
    """Reset options (e.g. ``{'blocker': True}``)."""


DEMOS = {
    'circuit': Demo('circuit', WallFollower(side=-1, target=0.55, gain=2.5, front_limit=0.5)),
    'circuit2': Demo('circuit2', WallFollower(side=-1, target=0.45, front_limit=0.5),
                     options={'blocker': False}),
    # Blocked (the script knows it): a right swing and a left U-turn in the wide west hallway,
    # then the right-hand wall takes the robot the long way round.
    'circuit2_blocked': Demo('circuit2', WallFollower(side=-1, target=0.4),
                             opening=(0,) * 4 + (4,) * 31, options={'blocker': True}),
    'levine_world': Demo('levine_world',
                         WallFollower(side=1, target=0.5, gain=2.5, front_limit=0.5)),
}
"""Scripted episodes that reach the goal from each world's fixed start (tests, figures)."""


def run_demo(env, demo: Demo, seed: int = 0):
    """Play ``demo`` in ``env`` (a ScarabNavEnv of ``demo.world``); returns (info, return)."""
    observation, _ = env.reset(seed=seed, options=demo.options)
    total = 0.0
    for step in range(env.batch.max_steps):
        action = demo.opening[step] if step < len(demo.opening) else \
            demo.controller.act(observation)
        observation, reward, terminated, truncated, info = env.step(action)
        total += reward
        if terminated or truncated:
            break
    return info, total


def _wrap(angle):
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class PathTeacher:
    """
    Pure pursuit along a hand-made path from the *true* pose: a privileged teacher.

    It sees what the learner cannot (the pose, and whether the blocker is in the world) and is
    meant only to label states for imitation: its actions follow the expert path of the
    episode (:attr:`macn_nav.tasks.WorldTask.teacher_paths`), so a learner that imitates it has
    to infer from its scans (and memory) what the teacher knew. Pure pursuit: steer towards the
    path point ``lookahead`` metres beyond the robot's progress along the path, with the rate
    ``v * 2 sin(alpha) / lookahead`` (alpha: bearing of that point), rounded to the nearest
    action. Progress only moves forward, so paths may double back (a U-turn).
    """

    def __init__(self, paths, lookahead: float = 0.4, action_set: ActionSet = ActionSet()):
        """``paths``: ``{blocker present (bool): ((x, y), ...)}``, or one path for both."""
        if not isinstance(paths, dict):
            paths = {False: paths, True: paths}
        self.paths = {key: Polyline(points) for key, points in paths.items()}
        self.lookahead, self.action_set = lookahead, action_set
        self.progress = {}

    def act(self, robot: int, pose, blocker: bool, new_episode: bool) -> int:
        """Choose the action index for robot ``robot`` at ``pose`` (x, y, yaw)."""
        path = self.paths[bool(blocker)]
        position = np.asarray(pose[:2], dtype=np.float64)
        if new_episode or robot not in self.progress:
            self.progress[robot] = path.project(position, 0.0, math.inf)
        along = self.progress[robot]
        along = max(along, path.project(position, along - 0.3, along + 0.8))
        self.progress[robot] = along
        target = path.point_at(along + self.lookahead)
        bearing = _wrap(math.atan2(target[1] - position[1], target[0] - position[0]) - pose[2])
        if abs(bearing) >= math.pi / 2:
            rate = math.copysign(max(self.action_set.angular_rates), bearing)
        else:
            rate = self.action_set.forward_speed * 2.0 * math.sin(bearing) / self.lookahead
        return self.action_set.nearest(self.action_set.forward_speed, rate)
