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
        rates = np.asarray(self.action_set.angular_rates)
        return int(np.argmin(np.abs(rates - np.clip(rate, rates.min(), rates.max()))))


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
