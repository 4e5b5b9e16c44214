"""
Memory works end to end: a T-maze solved by the MA variants, not by a memoryless policy.

The cue (which arm holds the goal) is visible only in the first observation; the decision is
due ``CORRIDOR`` steps later at a junction that looks the same for both cues (the corridor /
backtracking case of paper §III.B). Training uses the real trainer and update code.
"""

from macn_nav.model.config import ModelConfig
from macn_nav.model.policy import build_policy, MACNPolicy
from macn_nav.rl.config import A2CConfig
from macn_nav.rl.trainer import Trainer
import numpy as np
import pytest
import torch

CORRIDOR = 8
"""Steps from the cue to the junction."""

GOAL_REWARD = 50.0
"""Reward for the right arm (minus for the wrong one): far above the pseudo-rewards (<= 2)."""

ENVS = 64
SMALL_MODEL = ModelConfig(encoder_channels=8, feature_size=32, vi_iterations=2,
                          controller_size=64, memory_slots=16, word_size=8, read_heads=1,
                          dense_size=64, auxiliary_size=32)
TRAINING = A2CConfig(rollout_steps=CORRIDOR + 1, learning_rate=3e-3, entropy_coefficient=0.05,
                     max_grad_norm=1.0)
CUE, CORRIDOR_VIEW, JUNCTION_VIEW = 0.0, 0.5, 0.2


class TMaze:
    """``num_envs`` T-mazes with same-step autoreset; action 0 = left arm, 1 = right arm."""

    def __init__(self, num_envs: int, balanced_goals: bool = False):
        self.num_envs = num_envs
        self.balanced_goals = balanced_goals

    def _observations(self) -> np.ndarray:
        observations = np.full((self.num_envs, 100), CORRIDOR_VIEW, dtype=np.float32)
        at_cue = self.position == 0
        # The cue lights the half of the scan on the goal's side.
        observations[at_cue] = CUE
        observations[at_cue & (self.goal == 0), :50] = 1.0
        observations[at_cue & (self.goal == 1), 50:] = 1.0
        observations[self.position == CORRIDOR] = JUNCTION_VIEW
        return observations

    def _draw_goals(self, count: int) -> np.ndarray:
        if self.balanced_goals:
            return np.arange(count) % 2
        return self.rng.integers(0, 2, count)

    def reset(self, seed=None):
        self.rng = np.random.default_rng(seed)
        self.position = np.zeros(self.num_envs, dtype=np.int64)
        self.goal = self._draw_goals(self.num_envs)
        return self._observations()

    def step(self, actions):
        decided = self.position == CORRIDOR
        rewards = np.where(decided, np.where(actions == self.goal, GOAL_REWARD, -GOAL_REWARD),
                           0.0).astype(np.float32)
        self.position += 1
        final = np.full(self.num_envs, None, dtype=object)
        past_junction = self._observations()
        for env in np.flatnonzero(decided):
            final[env] = past_junction[env]
        self.position[decided] = 0
        self.goal[decided] = self._draw_goals(int(decided.sum()))
        no_truncation = np.zeros(self.num_envs, dtype=bool)
        return self._observations(), rewards, decided, no_truncation, {'final_obs': final}


class MemorylessPolicy(MACNPolicy):
    """The ``ac`` network with its recurrent state wiped before every step: feed-forward."""

    def _core_step(self, inputs, state, episode_start):
        return super()._core_step(inputs, state, torch.ones(inputs.shape[0], dtype=torch.bool))


def correct_share(policy, episodes: int = 256) -> float:
    """Share of greedy decisions that pick the goal's arm, half the cues on each side."""
    env = TMaze(episodes, balanced_goals=True)
    observations = env.reset(seed=0)
    state, starts = policy.initial_state(episodes), np.ones(episodes, dtype=bool)
    for _ in range(CORRIDOR + 1):
        decision = policy.act(observations, state, starts, greedy=True)
        observations, rewards, starts, _, _ = env.step(decision.actions)
        state = decision.state
    return float(np.mean(rewards > 0))


def train(policy, max_updates: int, seed: int = 0) -> float:
    """Train until 98 % of the decisions are right (checked every 10 updates)."""
    trainer = Trainer(TMaze(ENVS), policy, TRAINING, seed=seed)
    share = correct_share(policy)
    for update in range(1, max_updates + 1):
        trainer.step()
        if update % 10 == 0:
            share = correct_share(policy)
            if share >= 0.98:
                break
    return share


@pytest.mark.parametrize('variant', ['ma_ac', 'ma_ac_ar'])
def test_memory_variants_solve_the_t_maze(variant):
    policy = build_policy(variant, SMALL_MODEL, action_count=2, seed=1)
    assert train(policy, max_updates=400, seed=1) >= 0.95


def test_memoryless_policy_stays_at_chance():
    policy = MemorylessPolicy('ac', SMALL_MODEL, 2)
    assert train(policy, max_updates=40) <= 0.6
