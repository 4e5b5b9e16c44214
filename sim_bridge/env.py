"""
Gymnasium environments: :class:`ScarabNavEnv` (one robot) and :class:`VectorScarabEnv`.

Observation: the model input of the 100-beam scan, float32 ``(100,)`` in [0, 1] (see
:mod:`sim_bridge.lidar`); action: ``Discrete(len(ActionSet))``; rewards and episode ends as in
:mod:`sim_bridge.episodes` (paper §IV). ``info``: ``pose`` (x, y, yaw), raw ``ranges`` (REP 117),
``outcome`` in {'goal', 'collision', 'timeout', None}, ``steps``, ``blocker``.
"""

from typing import Optional

import gymnasium as gym
from macn_nav.actions import ActionSet
from macn_nav.robot import ScarabConfig
from macn_nav.scan import ScanSpec
import numpy as np
from sim_bridge.episodes import EpisodeBatch, MAX_STEPS
from sim_bridge.geometry import SimError
from sim_bridge.render import as_array, draw_world


def _spaces(action_set: ActionSet, spec: ScanSpec):
    return (gym.spaces.Box(0.0, 1.0, shape=(spec.beams,), dtype=np.float32),
            gym.spaces.Discrete(len(action_set)))


class ScarabNavEnv(gym.Env):
    """One Scarab in one world; ``render_mode='rgb_array'`` draws the top-down picture."""

    metadata = {'render_modes': ['rgb_array'], 'render_fps': 10}

    def __init__(self, world='circuit', action_set: ActionSet = ActionSet(),
                 spec: ScanSpec = ScanSpec(), robot: ScarabConfig = ScarabConfig(),
                 randomization='nominal', random_start: bool = False,
                 max_steps: int = MAX_STEPS, render_mode: Optional[str] = None,
                 world_options: Optional[dict] = None, collision_reward: float = 0.0,
                 step_reward: float = 1.0):
        """See :class:`~sim_bridge.episodes.EpisodeBatch` for the arguments."""
        if render_mode not in (None, 'rgb_array'):
            raise SimError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.batch = EpisodeBatch(world, 1, action_set, spec, robot, randomization,
                                  random_start, max_steps, world_options=world_options,
                                  collision_reward=collision_reward,
                                  step_reward=step_reward)
        self.observation_space, self.action_space = _spaces(action_set, spec)
        self.render_mode = render_mode
        self.trajectory = []

    @property
    def world(self):
        """Return the :class:`~sim_bridge.worlds.WorldSpec` being simulated."""
        return self.batch.world

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Start a new episode; ``options`` as :meth:`EpisodeBatch.reset_one`."""
        super().reset(seed=seed)
        self.batch.rngs[0] = self.np_random
        observation, info = self.batch.reset_one(0, options)
        self.trajectory = [info['pose']]
        return observation, info

    def step(self, action):
        """One 0.1 s control step with action index ``action``."""
        if not (isinstance(action, (int, np.integer)) and 0 <= action < self.action_space.n):
            raise SimError(f'action must be an integer in 0..{self.action_space.n - 1}, '
                           f'got {action!r}')
        if not self.batch.running[0]:
            raise SimError('the episode has ended (or never started): call reset() first')
        observations, rewards, terminated, truncated, infos = self.batch.step(
            np.array([int(action)]))
        self.trajectory.append(infos[0]['pose'])
        return (observations[0], float(rewards[0]), bool(terminated[0]), bool(truncated[0]),
                infos[0])

    def render(self):
        """Top-down RGB image ``(H, W, 3)`` uint8 of the world, goal and trajectory so far."""
        if self.render_mode != 'rgb_array':
            return None
        return as_array(draw_world(self.world, self.trajectory,
                                   blocker=bool(self.batch.blocker[0])))

    def close(self):
        """Release the pybullet client."""
        self.batch.close()


class VectorScarabEnv:
    """
    ``num_envs`` robots stepped together with same-step automatic reset.

    ``reset(seed)`` seeds env ``i`` with ``seed + i`` and returns ``(observations (B, beams),
    infos)``; ``step(actions (B,))`` returns ``observations (B, beams) float32, rewards (B,),
    terminated (B,), truncated (B,), infos`` (list of B dicts). An env whose episode ended is
    reset inside the same call: its row of ``observations`` is the new episode's first
    observation, and its info (that of the final step) gains ``final_observation`` and
    ``reset_info``.
    """

    def __init__(self, world='circuit', num_envs: int = 8, action_set: ActionSet = ActionSet(),
                 spec: ScanSpec = ScanSpec(), robot: ScarabConfig = ScarabConfig(),
                 randomization='nominal', random_start: bool = False,
                 max_steps: int = MAX_STEPS, ray_threads: int = 1,
                 world_options: Optional[dict] = None, collision_reward: float = 0.0,
                 step_reward: float = 1.0):
        """``ray_threads``: pybullet threads per ray batch (0: let Bullet decide)."""
        self.batch = EpisodeBatch(world, num_envs, action_set, spec, robot, randomization,
                                  random_start, max_steps, ray_threads, world_options,
                                  collision_reward, step_reward)
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = _spaces(action_set, spec)
        self.observation_space = gym.spaces.Box(0.0, 1.0, shape=(num_envs, spec.beams),
                                                dtype=np.float32)
        self.action_space = gym.spaces.MultiDiscrete([len(action_set)] * num_envs)

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None):
        """Reset every env; ``options`` apply to all of them."""
        if seed is not None:
            self.batch.rngs = [np.random.default_rng(seed + index)
                               for index in range(self.num_envs)]
        results = [self.batch.reset_one(index, options) for index in range(self.num_envs)]
        return np.stack([obs for obs, _ in results]), [info for _, info in results]

    def step(self, actions):
        """Step all envs, resetting those whose episode ended."""
        observations, rewards, terminated, truncated, infos = self.batch.step(actions)
        for index in np.flatnonzero(terminated | truncated):
            infos[index]['final_observation'] = observations[index].copy()
            observations[index], infos[index]['reset_info'] = self.batch.reset_one(index)
        return observations, rewards, terminated, truncated, infos

    def close(self):
        """Release the pybullet client."""
        self.batch.close()
