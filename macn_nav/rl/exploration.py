"""
Temporally persistent sampling of the policy's actions (not in the paper; off by default).

Where ``pi(. | s_t)`` is close to uniform, independent samples make the robot dither: a turn
that only pays once it is complete (circuit2's U-turn at the bookshelf takes ~30 steps at the
fastest rate, across states the critic rates below the ones it leaves) is almost never sampled.
:class:`PersistentSampler` keeps each environment's sampling noise for a while instead:

    a_t = argmax_a (log pi(a | s_t) + g_a),   g ~ Gumbel(0, 1)^A,

with ``g`` redrawn at every episode start and otherwise with probability ``1 / persistence``
per step (held for ``persistence`` steps on average). By the Gumbel-max trick each step's
action, over a fresh ``g``, is distributed as ``pi(. | s_t)``; a held ``g`` makes consecutive
steps choose alike where ``pi`` hardly prefers, and defers to ``pi`` where it does.
"""

from macn_nav.rl.config import RLError
import numpy as np


class PersistentSampler:
    """Gumbel-max action sampling with noise held ``persistence`` steps on average, per env."""

    def __init__(self, envs: int, actions: int, persistence: float, seed: int = 0):
        """Hold each env's noise ``persistence`` >= 1 steps on average (1: fresh every step)."""
        if not persistence >= 1.0:
            raise RLError(f'exploration persistence must be >= 1 step, got {persistence!r}')
        self.redraw_probability = 1.0 / persistence
        self.rng = np.random.default_rng(seed)
        self.noise = self.rng.gumbel(size=(envs, actions))
        """``g``, float64 ``(B, A)``: each environment's held Gumbel noise."""

    def choose(self, probabilities: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        """
        Return int64 actions ``(B,)`` for ``pi(. | s_t)``, float ``(B, A)``.

        :param episode_start: bool ``(B,)``: those environments begin an episode (fresh noise).
        """
        envs, actions = self.noise.shape
        if probabilities.shape != (envs, actions):
            raise RLError(f'probabilities must be ({envs}, {actions}), got '
                          f'{probabilities.shape}')
        redraw = np.asarray(episode_start, dtype=bool) | (
            self.rng.random(envs) < self.redraw_probability)
        self.noise[redraw] = self.rng.gumbel(size=(int(redraw.sum()), actions))
        with np.errstate(divide='ignore'):  # an impossible action: log 0 = -inf, never chosen
            scores = np.log(probabilities.astype(np.float64)) + self.noise
        return scores.argmax(axis=1).astype(np.int64)
