"""
Value-iteration module (paper §III.A, after VIN): K steps of convolution + channel max.

One step is the Bellman backup of paper §III.A, eq. (15),
``V_{k+1}(s) = max_a [R(s, a) + gamma sum_{s'} f(s' | s, a) V_k(s')]``, on the local grid,
in two parts,

    Q_k(s, a) = R(s, a) + gamma * sum_{s'} f(s' | s, a) V_k(s'),    V_{k+1}(s) = max_a Q_k(s, a),

where the sum over neighbours is a 3x3 convolution with the transition kernel
``f(. | ., a)`` (the windowed convolution ``V(x) = sum_{k=x-w}^{x+w} V(k) f(k)`` of paper
§III.A, eq. (16), with ``w = 1``), and cells beyond the grid have value 0 (zero padding).
``V_0 = 0``, so after ``K`` steps ``V_K`` is the K-step optimal value. Each scan brings its
own kernel, so the convolution is grouped by sample.

The paper prints ``V_k(s)``, not ``V_k(s')``, inside the sum of eq. (15) (and in the sentence
after eq. (16)); as ``sum_{s'} f(s' | s, a) = 1`` that would drop ``f`` from the backup, so
this module uses the ``V_k(s')`` of VIN and of standard value iteration.
"""

from typing import NamedTuple

from macn_nav.model.config import ModelError
import torch
from torch import nn
from torch.nn import functional


class ValueMaps(NamedTuple):
    """Result of K value-iteration steps for ``N`` grids of ``H x W`` cells."""

    values: torch.Tensor
    """``V_K``, shape ``(N, 1, H, W)``."""

    q_values: torch.Tensor
    """``Q_{K-1}``, shape ``(N, A, H, W)``; its argmax over ``A`` is the greedy local action."""


class ValueIteration(nn.Module):
    """
    K value-iteration backups (paper §III.A, eq. (15)); no parameters of its own.

    ``V_{k+1}(s) = max_a [R(s, a) + gamma sum_{s'} f(s' | s, a) V_k(s')]``, where ``R`` and
    ``f`` come from the encoder.
    """

    def __init__(self, iterations: int, discount: float):
        super().__init__()
        if iterations < 1:
            raise ModelError(f'value iteration needs K >= 1 iterations, got {iterations}')
        self.iterations = iterations
        self.discount = discount

    def forward(self, reward: torch.Tensor, kernel: torch.Tensor) -> ValueMaps:
        """
        Run ``K`` backups of paper §III.A, eq. (15) from ``V_0 = 0``.

        :param reward: ``R(s, a)``, shape ``(N, A, H, W)``, or ``(N, 1, H, W)`` for ``R(s)``.
        :param kernel: ``f(s' | s, a)`` as cross-correlation weights, shape ``(N, A, k, k)``
            with odd ``k``: ``kernel[n, a, k//2 + dy, k//2 + dx]`` is the probability of
            moving from cell ``(y, x)`` to ``(y + dy, x + dx)``.
        """
        count, actions, size, _ = kernel.shape
        height, width = reward.shape[-2:]
        weights = (self.discount * kernel).reshape(count * actions, 1, size, size)
        values = reward.new_zeros(1, count, height, width)
        for _ in range(self.iterations):
            expected = functional.conv2d(values, weights, padding=size // 2, groups=count)
            q_values = reward + expected.view(count, actions, height, width)
            # max, not amax: the same values, and its backward is a scatter to the argmax
            # where amax's compares every action with the maximum (a tenth of the VI's time).
            values = q_values.max(dim=1).values.view(1, count, height, width)
        return ValueMaps(values.view(count, 1, height, width), q_values)
