"""
The navigation task on B robots at once: actions, rewards, episode ends, randomisation.

Per step (paper §IV): each robot's action index becomes ``(forward_speed, angular_rate)`` from the
:class:`~macn_nav.actions.ActionSet`, held for one control period. Reward ``r_t``:
``step_reward`` (the paper's +1 for staying alive, the default) for a step that ends without
a collision, plus the world's goal reward (500 or 1000) on the step that reaches
the goal; a collision step earns ``collision_reward`` (default 0, the paper's text; its Table I
has negative averages, so its environment most likely penalised crashes) and ends the episode.
Episode ends, checked in this order: collision (body contact, or a true beam shorter than
``ScarabConfig.collision_range``) -> ``outcome = 'collision'``; goal
(:func:`~macn_nav.goal.goal_reached` on the true pose) -> ``'goal'``; otherwise after
``max_steps`` steps ``truncated`` with ``'timeout'``; ``None`` while running.

Observations are the model input of the delivered scan (latency, noise and dropouts applied),
float32 ``(B, beams)``; ``info`` holds the delivered raw ``ranges`` (REP 117), the true ``pose``
``(x, y, yaw)``, the ``outcome``, the ``steps`` so far and whether the ``blocker`` is present.
"""

from typing import List, Optional

from macn_nav.actions import ActionSet
from macn_nav.goal import inside
from macn_nav.robot import ScarabConfig
from macn_nav.scan import ScanSpec
import numpy as np
from sim_bridge.geometry import as_pose, SimError
from sim_bridge.lidar import normalise_ranges
from sim_bridge.randomization import get_randomization
from sim_bridge.robot import drive
from sim_bridge.simulator import BulletWorld
from sim_bridge.worlds import get_world, WorldSpec

MAX_STEPS = 500
"""Episode cap in steps (paper §IV)."""


class EpisodeBatch:
    """B independent episodes in one world, stepped together; no automatic reset."""

    def __init__(self, world='circuit', num_envs: int = 1, action_set: ActionSet = ActionSet(),
                 spec: ScanSpec = ScanSpec(), robot: ScarabConfig = ScarabConfig(),
                 randomization='nominal', random_start: bool = False,
                 max_steps: int = MAX_STEPS, ray_threads: int = 1, world_options=None,
                 collision_reward: float = 0.0, step_reward: float = 1.0):
        """
        ``world``: a name for :func:`~sim_bridge.worlds.get_world` or a WorldSpec.

        ``collision_reward``: the reward of a step that ends in a collision (finite, <= 0);
        ``step_reward``: of a step that ends without one (in [-1e3, 1e3]; paper: +1).
        """
        self.world: WorldSpec = world if isinstance(world, WorldSpec) else get_world(
            world, **(world_options or {}))
        if not (isinstance(num_envs, (int, np.integer)) and num_envs >= 1):
            raise SimError(f'num_envs must be a positive integer, got {num_envs!r}')
        if not (isinstance(max_steps, (int, np.integer)) and max_steps >= 1):
            raise SimError(f'max_steps must be a positive integer, got {max_steps!r}')
        if isinstance(collision_reward, bool) or not isinstance(
                collision_reward, (int, float)) or not -1e6 <= collision_reward <= 0.0:
            raise SimError(f'collision_reward must be a number in [-1e6, 0], got '
                           f'{collision_reward!r}')
        self.collision_reward = float(collision_reward)
        if isinstance(step_reward, bool) or not isinstance(
                step_reward, (int, float)) or not -1e3 <= step_reward <= 1e3:
            raise SimError(f'step_reward must be a number in [-1e3, 1e3], got {step_reward!r}')
        self.step_reward = float(step_reward)
        if random_start and self.world.start_region is None:
            raise SimError(f'world {self.world.name} has no start region for random starts')
        self.num_envs, self.action_set, self.spec, self.robot = num_envs, action_set, spec, robot
        self.randomization = get_randomization(randomization)
        self.random_start, self.max_steps = random_start, max_steps
        self.sim = BulletWorld(self.world, num_envs, robot, spec, ray_threads)
        self._commands = np.array([action_set.command(i) for i in range(len(action_set))])
        self.rngs = [np.random.default_rng(index) for index in range(num_envs)]
        self.poses = np.zeros((num_envs, 3))
        self.steps = np.zeros(num_envs, dtype=np.int64)
        self.blocker = np.zeros(num_envs, dtype=bool)
        self.running = np.zeros(num_envs, dtype=bool)
        self._dynamics = np.zeros((num_envs, 4))  # linear/angular gain, linear/angular bias
        self._command_latency = np.zeros(num_envs, dtype=np.int64)
        self._scan_latency = np.zeros(num_envs, dtype=np.int64)
        self._command_history = np.zeros(
            (num_envs, self.randomization.max_command_latency + 1, 2))
        self._scan_history = np.zeros((num_envs, self.randomization.max_scan_latency + 1,
                                       spec.beams))

    def reset_one(self, index: int, options: Optional[dict] = None):
        """
        Start a new episode for env ``index``; returns ``(observation, info)``.

        ``options``: ``start`` (x, y, yaw) overrides the start pose, ``blocker`` (bool) forces
        the optional obstacles in or out. Draws come from ``self.rngs[index]`` in a fixed order.
        """
        if options is not None and not isinstance(options, dict):
            raise SimError(f'reset options must be a dict, got {options!r}')
        options = dict(options or {})
        unknown = set(options) - {'start', 'blocker'}
        if unknown:
            raise SimError(f'unknown reset options {sorted(unknown)}; known: blocker, start')
        rng = self.rngs[index]
        present = bool(rng.random() < self.world.blocker_probability)
        start = self.world.start_region.sample(rng) if self.random_start else self.world.start
        dynamics = self.randomization.sample(rng)
        if options.get('blocker') is not None:
            present = bool(options['blocker']) and bool(self.world.blocker)
        if options.get('start') is not None:
            start = as_pose(options['start'], 'start option')
        self.blocker[index] = present
        self.sim.set_optional_present(index, present)
        self.poses[index] = start
        self._dynamics[index] = dynamics[:4]
        self._command_latency[index] = dynamics.command_latency
        self._scan_latency[index] = dynamics.scan_latency
        self._command_history[index] = 0.0  # the robot stands still before its first command
        self._scan_history[index] = self.sim.scan(self.poses[index:index + 1], [index])[0]
        self.steps[index] = 0
        self.running[index] = True
        ranges = self.randomization.corrupt(self._scan_history[index, 0].copy(), rng, self.spec)
        return normalise_ranges(ranges, self.spec), self._info(index, ranges, None)

    def _info(self, index, ranges, outcome):
        return {'pose': self.poses[index].copy(), 'ranges': ranges, 'outcome': outcome,
                'steps': int(self.steps[index]), 'blocker': bool(self.blocker[index])}

    def step(self, actions):
        """
        Advance every env one control period; ``actions`` ``(B,)`` integer indices.

        Returns ``observations (B, beams) float32, rewards (B,) float64, terminated (B,) bool,
        truncated (B,) bool, infos`` (a list of B dicts). Envs must have been reset since their
        last episode ended.
        """
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,) or actions.dtype.kind not in 'iu':
            raise SimError(f'actions must be {self.num_envs} integers, got {actions!r}')
        if actions.min() < 0 or actions.max() >= len(self.action_set):
            raise SimError(f'actions must be in 0..{len(self.action_set) - 1}, got {actions}')
        return self.step_commands(self._commands[actions])

    def step_commands(self, commands):
        """
        Advance every env one control period under ``(B, 2)`` ``(linear, angular)`` commands.

        The continuous form of :meth:`step`, for the ROS bridge that is driven by any Twist;
        same returns.
        """
        applied = np.asarray(commands, dtype=np.float64)
        if applied.shape != (self.num_envs, 2) or not np.all(np.isfinite(applied)):
            raise SimError(f'commands must be {self.num_envs} finite (linear, angular) pairs')
        if not self.running.all():
            raise SimError(f'envs {np.flatnonzero(~self.running).tolist()} ended: reset them')
        envs = np.arange(self.num_envs)
        if self.randomization.max_command_latency:
            history = self._command_history
            history[:, 1:] = history[:, :-1]
            history[:, 0] = applied
            applied = history[envs, self._command_latency]
        linear = applied[:, 0] * self._dynamics[:, 0] + self._dynamics[:, 2]
        angular = self.randomization.turn(applied[:, 1] * self._dynamics[:, 1]
                                          + self._dynamics[:, 3])
        if self.randomization.wheel_slip:
            slip = np.array([self.randomization.slip_factor(rng) for rng in self.rngs])
            linear, angular = linear * slip, angular * slip
        self.poses = drive(self.poses, linear, angular, self.robot.control_period)
        true_ranges = self.sim.scan(self.poses)
        collided = (self.sim.contacts(self.poses)
                    | (true_ranges < self.robot.collision_range).any(axis=1))
        delivered = true_ranges
        if self.randomization.max_scan_latency:
            scans = self._scan_history
            scans[:, 1:] = scans[:, :-1]
            scans[:, 0] = true_ranges
            delivered = scans[envs, self._scan_latency]
        if self.randomization.corrupts_scans:
            delivered = np.stack([self.randomization.corrupt(delivered[index], rng, self.spec)
                                  for index, rng in enumerate(self.rngs)])
        observations = normalise_ranges(delivered, self.spec)
        self.steps += 1
        reached = ~collided & inside(self.poses[:, 0], self.poses[:, 1], self.world.goal)
        terminated = collided | reached
        truncated = ~terminated & (self.steps >= self.max_steps)
        rewards = (np.where(collided, self.collision_reward, self.step_reward)
                   + np.where(reached, self.world.goal_reward, 0.0))
        self.running &= ~(terminated | truncated)
        infos: List[dict] = []
        for index in envs:
            outcome = ('collision' if collided[index] else 'goal' if reached[index]
                       else 'timeout' if truncated[index] else None)
            infos.append(self._info(index, delivered[index], outcome))
        return observations, rewards, terminated, truncated, infos

    def close(self):
        """Release the pybullet client."""
        self.sim.close()
