"""
The on-robot learner's settings and the paper's rewards (ROS-free).

:class:`LearnerConfig` (rewards, the A2C + AR update, the gate's :class:`GateConfig`) is what
the fine-tuner learns with; :class:`LearnerNodeSettings` is what ``learner_node`` needs beside
it (files, timing, threads). The two are the single source of ``learner_node``'s parameters, of
``params/learner.yaml`` and of ``macn_learn_bag --config``
(:mod:`macn_nav.finetune.parameters`): a field's docstring is its parameter's description and
``metadata['range']`` its range.
"""

from dataclasses import dataclass, field
import math
from typing import List

from macn_nav.rl.config import A2CConfig
from macn_nav.rl.update import success_annealed
import numpy as np


class LearningError(ValueError):
    """A learner configuration, saved learner state or recorded run that cannot be used."""


def _check_margin(owner: str, name: str, value):
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
        raise LearningError(f'{owner}.{name} must be a finite number >= 0, got {value!r}')


@dataclass(frozen=True)
class GateConfig:
    """When the evaluation gate (:class:`~macn_nav.finetune.gate.Gate`) rolls back."""

    episodes: int = field(default=5, metadata={'range': (1, 1000)})
    """``K``: episodes of new weights compared with ``K`` of the last good weights."""

    return_margin: float = field(default=0.2, metadata={'range': (0.0, 100.0)})
    """Rollback when the new mean return is below the good one by this fraction of its size."""

    success_margin: float = field(default=0.2, metadata={'range': (0.0, 1.0)})
    """Rollback when the new success rate is below the good one by more than this."""

    def __post_init__(self):
        if (isinstance(self.episodes, bool) or not isinstance(self.episodes, int)
                or self.episodes < 1):
            raise LearningError(f'GateConfig.episodes must be an integer >= 1, got '
                                f'{self.episodes!r}')
        _check_margin('GateConfig', 'return_margin', self.return_margin)
        _check_margin('GateConfig', 'success_margin', self.success_margin)


A2C_RANGES = {
    'rollout_steps': (1, 1000), 'discount': (0.01, 1.0), 'value_coefficient': (0.0, 100.0),
    'entropy_coefficient': (0.0, 100.0), 'state_prediction_weight': (0.0, 100.0),
    'reward_prediction_weight': (0.0, 100.0), 'action_prediction_weight': (0.0, 100.0),
    'state_prediction_bound': (0.0, 1e6), 'reward_prediction_bound': (0.0, 1e6),
    'reward_scale': (1e-6, 1e3), 'learning_rate': (1e-7, 1.0), 'max_grad_norm': (1e-3, 100.0),
    'trace_decay': (0.0, 1.0), 'epochs': (1, 100), 'clip_range': (1e-3, 10.0),
    'anchor_coefficient': (0.0, 1e3), 'target_kl': (0.0, 10.0)}
"""Ranges of the A2C parameters (``A2CConfig`` itself refuses only what no update can use)."""


@dataclass(frozen=True)
class LearnerConfig:
    """Rewards, update and gate settings of the on-robot learner."""

    a2c: A2CConfig = field(
        default=A2CConfig(
            discount=0.99, reward_scale=0.01, normalize_advantages=True,
            state_prediction_per_feature=True, reward_prediction_scaled=True,
            value_coefficient=0.0, state_prediction_weight=0.0, reward_prediction_weight=0.0,
            action_prediction_weight=0.0),
        # No ``a2c.`` prefix: learner_node's names from the start, and rclpy silently ignores
        # overrides of undeclared names, so a rename would drop old settings unnoticed. No
        # imitation weight: the robot's rollouts have no expert labels for it to act on; no
        # truncation bootstrap: a robot episode ends by goal, collision or abort, never a cap;
        # no minibatches: they split environments, and a robot is one; no exploration
        # persistence: the policy node chooses the robot's actions, not the learner; no anchor
        # average: the learner anchors to its last good weights, not to an average.
        metadata={'prefix': '', 'ranges': A2C_RANGES,
                  'fixed': ('imitation_weight', 'bootstrap_truncation', 'minibatches',
                            'exploration_persistence', 'anchor_average')})
    """
    The update's hyper-parameters (``T`` = 30-step returns, gamma, alpha, beta, lambdas).

    The fields of :data:`RECIPE` as the shipped weights were trained (``params/train_*``):
    fine-tuning on another reward scale or loss starts with large, harmful steps. Fine-tuning
    deviations: Adam at 1e-4 (constant), and ``alpha`` and the auxiliary weights 0, so that
    only the policy term moves the weights and the sim-trained critic stays the baseline: with
    the training's 0.5 / 0.2 / 0.1 / 0.1 the value and prediction errors of a few unseen
    episodes reshape the shared encoder, and success fell below the frozen weights' on every
    setting tried (BENCHMARKS.md).
    """

    step_reward: float = field(default=1.0, metadata={'range': (-1e4, 1e4)})
    """``r_t`` of a step that ends without collision (paper: +1 for staying alive)."""

    goal_reward: float = field(default=500.0, metadata={'range': (-1e6, 1e6)})
    """Added to ``r_t`` on the step that reaches the goal (paper: 500 circuit, 1000 circuit2)."""

    collision_reward: float = field(default=-100.0, metadata={'range': (-1e6, 1e6)})
    """
    ``r_t`` of the step that collides (it ends the episode, like in simulation); -100 as the
    shipped weights were trained (their critic's scale of a crash).
    """

    gate: GateConfig = GateConfig()
    """The evaluation gate: when new weights count as worse than the last good ones."""

    success_annealing_from: float = field(default=0.5, metadata={'range': (0.0, 1.0)})
    """
    Success rate over the last ``success_annealing_window`` scored episodes above which the
    step size is scaled by ``min(1, (1 - s) / (1 - success_annealing_from))``, as training's
    ``success_annealing_from`` (full rate until the window is full): weights that reach the
    goal every time stand still, a failure gives the update its step back (not in the
    paper); 1: off. 0.5: through the nodes on the stand-in robot 93 % of episodes 21-30 reached
    the goal over 3 seeds, against 63 % with it off (BENCHMARKS.md).
    """

    success_annealing_window: int = field(default=10, metadata={'range': (1, 1000)})
    """Scored episodes (driven by this learner's lineage) that the annealing's success counts."""

    def __post_init__(self):
        for name in ('step_reward', 'goal_reward', 'collision_reward'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise LearningError(f'LearnerConfig.{name} must be a number, got {value!r}')
        if not 0.0 <= self.success_annealing_from <= 1.0:
            raise LearningError('LearnerConfig.success_annealing_from must be in [0, 1], got '
                                f'{self.success_annealing_from!r}')
        window = self.success_annealing_window
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise LearningError('LearnerConfig.success_annealing_window must be an int >= 1, '
                                f'got {window!r}')

    def learning_rate(self, recent_successes: List[bool]) -> float:
        """Return the step size after the scored episodes ``recent_successes`` (oldest first)."""
        rate = self.a2c.learning_rate
        window = recent_successes[-self.success_annealing_window:]
        if self.success_annealing_from >= 1.0 or len(window) < self.success_annealing_window:
            return rate
        return success_annealed(rate, sum(window) / len(window), self.success_annealing_from)


RECIPE = ('rollout_steps', 'discount', 'reward_scale', 'normalize_advantages',
          'state_prediction_per_feature', 'reward_prediction_scaled', 'entropy_coefficient',
          'state_prediction_bound', 'reward_prediction_bound', 'max_grad_norm')
"""
The :class:`A2CConfig` fields that must be as the weights were trained (with
``collision_reward`` and ``step_reward``): they define the reward the critic and policy were
fitted to and the update's scale. :func:`recipe_differences` compares them with a checkpoint's
provenance.
"""


def recipe_differences(config: LearnerConfig, provenance: dict) -> List[str]:
    """
    Say where ``config`` differs from the training recipe in a checkpoint's ``provenance``.

    One ``'name: learner X, weights trained with Y'`` per field of :data:`RECIPE`,
    ``collision_reward`` and ``step_reward``; empty when they match or the provenance names no
    training settings (weights not from ``macn_train``).
    """
    settings = provenance.get('settings')
    if not isinstance(settings, dict) or not isinstance(settings.get('a2c'), dict):
        return []
    pairs = [(name, getattr(config.a2c, name), settings['a2c'].get(name)) for name in RECIPE]
    pairs.append(('collision_reward', config.collision_reward,
                  settings.get('collision_reward')))
    pairs.append(('step_reward', config.step_reward, settings.get('step_reward')))
    return [f'{name}: learner {mine!r}, weights trained with {theirs!r}'
            for name, mine, theirs in pairs if theirs is not None and mine != theirs]


@dataclass(frozen=True)
class LearnerNodeSettings:
    """What ``learner_node`` needs beside :class:`LearnerConfig`: files, timing, threads."""

    checkpoint: str = ''
    """
    Weights the policy starts with (the same file as its checkpoint parameter); empty: the
    shipped circuit weights.
    """

    output_dir: str = 'runs/finetune'
    """
    Directory of the learner state, published checkpoints, best.safetensors and
    episodes.jsonl; resumed when present.
    """

    end_grace: float = field(default=0.5, metadata={'range': (0.0, 10.0)})
    """Seconds to wait after an end event for late decisions."""

    publish_best_on_exit: bool = True
    """On a clean stop, hand the policy the best weights when others drive."""

    torch_threads: int = field(default=1, metadata={'range': (1, 16)})
    """
    Threads torch may use for the updates (leave the other cores to the policy); learning
    from the run's bag gives the same weights only with the same count.
    """


def episode_rewards(length: int, outcome: str, config: LearnerConfig) -> np.ndarray:
    """
    Environment rewards ``r_t`` of an episode of ``length`` steps, float32 ``(length,)``.

    As in simulation (``sim_bridge.episodes``): ``step_reward`` for every step that ends alive,
    plus ``goal_reward`` on the last step when the outcome is ``goal``; the colliding step gets
    ``collision_reward``. Non-finite settings give non-finite rewards, which the update skips.
    """
    if outcome not in ('goal', 'collision', 'timeout'):
        raise LearningError(f'unknown episode outcome {outcome!r}')
    rewards = np.full(length, config.step_reward, dtype=np.float32)
    if length:
        if outcome == 'goal':
            rewards[-1] += np.float32(config.goal_reward)
        elif outcome == 'collision':
            rewards[-1] = config.collision_reward
    return rewards
