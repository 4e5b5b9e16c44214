"""The simulator as the A2C trainer steps it: episode outcomes queued, curriculum starts drawn."""

from typing import List, NamedTuple, Optional

from macn_nav.training.starts import StartCurriculum
import numpy as np
from sim_bridge.env import VectorScarabEnv


class EndedEpisode(NamedTuple):
    """One episode the simulator ended, as the training log records it."""

    env: int
    """Index of the env that played it."""

    outcome: str
    """'goal', 'collision' or 'timeout'."""

    curriculum_start: bool
    """It began at a curriculum start (a route point, a reversed or a free start)."""

    demonstrated: bool
    """The teacher drove it."""

    blocker: bool
    """circuit2's bookshelf blocked the short route."""

    end_x: float
    """World x (m) of the robot on the episode's last step: where it crashed, timed out or won."""

    end_y: float
    """World y (m) of the robot on the episode's last step."""


class TrainingEnv:
    """
    :class:`VectorScarabEnv` in the form :class:`~macn_nav.rl.trainer.Trainer` expects.

    The trainer wants ``info['final_obs']`` (rows per env, masked by ``info['_final_obs']``);
    the simulator gives a list of per-env dicts with ``final_observation``. The outcome of each
    ended episode ('goal', 'collision', 'timeout') is queued in env order, the order in which
    the trainer reports the episodes, as an :class:`EndedEpisode` (curriculum starts drawn by
    ``starts``); a
    ``demonstration_fraction`` share is marked ``demonstrating`` (both drawn from ``seed``).
    """

    metadata = {'autoreset_mode': 'same-step'}

    def __init__(self, env: VectorScarabEnv, starts: Optional[StartCurriculum] = None,
                 demonstration_fraction: float = 0.0):
        self.env = env
        self.num_envs = env.num_envs
        self.outcomes: List[EndedEpisode] = []
        self.starts = starts
        self.demonstration_fraction = demonstration_fraction
        self.rng = np.random.default_rng(0)
        self.curriculum_started = np.zeros(self.num_envs, dtype=bool)
        self.demonstrating = np.zeros(self.num_envs, dtype=bool)

    def _begin_episode(self, observations, index):
        pose = self.starts.draw(self.rng) if self.starts is not None else None
        self.curriculum_started[index] = pose is not None
        if pose is not None:
            observations[index] = self.env.batch.reset_one(index, {'start': pose})[0]
        self.demonstrating[index] = (self.demonstration_fraction > 0.0
                                     and self.rng.random() < self.demonstration_fraction)

    def reset(self, seed=None):
        """Reset every env (env ``i`` seeded with ``seed + i``); returns observations."""
        self.rng = np.random.default_rng(seed)
        observations = self.env.reset(seed=seed)[0]
        for index in range(self.num_envs):
            self._begin_episode(observations, index)
        return observations

    def step(self, actions):
        """Step all envs; ``info`` is the trainer's dict form."""
        observations, rewards, terminated, truncated, infos = self.env.step(np.asarray(actions))
        finals = [info.get('final_observation') for info in infos]
        for index, info in enumerate(infos):
            if info['outcome'] is not None:
                self.outcomes.append(EndedEpisode(
                    index, info['outcome'], bool(self.curriculum_started[index]),
                    bool(self.demonstrating[index]), bool(info['blocker']),
                    float(info['pose'][0]), float(info['pose'][1])))
                self._begin_episode(observations, index)
        return observations, rewards, terminated, truncated, {
            'final_obs': finals, '_final_obs': np.array([row is not None for row in finals])}

    def close(self):
        """Release the simulator."""
        self.env.close()
