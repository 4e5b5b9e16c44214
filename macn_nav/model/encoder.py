"""
Scan encoder (paper §IV.A): the reshaped scan -> ``phi(s_t)``, reward map and transition kernel.

The encoder sees one scan as an ``m x n`` image (paper: 10 x 10, "without any loss in spatial
information"). Two 3x3 convolutions produce a feature map; from it come

* ``phi(s_t)``: the encoding shared by the actor-critic and every auxiliary head (paper §II.A,
  eq. (8), ``L^enc_AC = E_t[log pi_theta(a_t | phi(s_t)) A_t - alpha (V_theta(phi(s_t))
  - V_t^targ)^2 + beta S[pi_theta](phi(s_t))]``; actor and critic read it through the core,
  as in §IV.A), squashed into ``[-1, 1]`` (tanh) so that ``L_SP`` cannot grow by inflating
  the encoding and stays on the scale of its bound ``eta_SP``,
* ``R_bar``: a one-channel reward map over the local grid, the ``R(s, a)`` of the VI backup
  ``V_{k+1}(s) = max_a [R(s, a) + gamma sum_{s'} f(s' | s, a) V_k(s')]`` (paper §III.A,
  eq. (15)), the same ``R_bar(s)`` for every ``a``,
* ``f``: for each VI action a 3x3 transition kernel, a distribution over the neighbouring cells
  (softmax over the 9 offsets), the ``f(s' | s, a)`` of that backup, produced from
  ``phi(s_t)``.
"""

from typing import NamedTuple

from macn_nav.model.config import ModelConfig
import torch
from torch import nn
from torch.nn import functional

KERNEL_SIZE = 3
"""Side of the VI transition kernel: one step reaches the 8 neighbours (and stays)."""


class Encoding(NamedTuple):
    """Encoder outputs for ``N`` scans."""

    features: torch.Tensor
    """``phi(s_t)``, shape ``(N, feature_size)``."""

    reward_map: torch.Tensor
    """``R_bar``, shape ``(N, 1, rows, columns)``."""

    transition_kernel: torch.Tensor
    """``f``, shape ``(N, vi_actions, 3, 3)``; each ``[n, a]`` is non-negative and sums to 1."""


class ScanEncoder(nn.Module):
    """Convolutional encoder of the normalised scan, reshaped to ``rows x columns``."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.grid = (config.grid_rows, config.grid_columns)
        self.vi_actions = config.vi_actions
        channels = config.encoder_channels
        self.convolutions = nn.Sequential(
            nn.Conv2d(1, channels, 3, padding=1), nn.ReLU(),
            nn.Conv2d(channels, channels, 3, padding=1), nn.ReLU())
        self.features = nn.Sequential(
            nn.Flatten(), nn.Linear(channels * config.beams, config.feature_size), nn.Tanh())
        self.reward_map = nn.Conv2d(channels, 1, 1)
        self.transition = nn.Linear(config.feature_size, config.vi_actions * KERNEL_SIZE ** 2)

    def forward(self, scans: torch.Tensor) -> Encoding:
        """Encode ``scans`` of shape ``(N, beams)``, values in ``[0, 1]``."""
        feature_map = self.convolutions(scans.view(-1, 1, *self.grid))
        features = self.features(feature_map)
        logits = self.transition(features).view(-1, self.vi_actions, KERNEL_SIZE ** 2)
        kernel = functional.softmax(logits, dim=-1).view(
            -1, self.vi_actions, KERNEL_SIZE, KERNEL_SIZE)
        return Encoding(features, self.reward_map(feature_map), kernel)

    def encode(self, scans: torch.Tensor) -> torch.Tensor:
        """``phi(s)`` alone, shape ``(N, feature_size)`` (for the auxiliary heads' next state)."""
        return self.features(self.convolutions(scans.view(-1, 1, *self.grid)))
