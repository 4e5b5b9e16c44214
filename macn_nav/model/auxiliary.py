"""
Auxiliary tasks on the shared encoding (paper §II.B) and their bounded pseudo-rewards.

For a transition ``(s_t, a_t, r_t, s_{t+1})`` with encodings ``phi_t = phi(s_t)`` and
``phi_{t+1} = phi(s_{t+1})``:

* SP, next-state prediction (paper §II.B, eq. (9)): ``phi_hat_{t+1} = SP(phi_t, a_t)``,
  ``L_SP = 1/2 ||phi_hat_{t+1} - phi_{t+1}||^2``;
* RP, reward prediction (paper §II.B, eq. (11)): ``r_hat_t = RP(phi_t, a_t, phi_{t+1})``,
  ``L_RP = 1/2 (r_hat_t - r_t)^2``;
* AP, action prediction: logits ``AP(phi_t, phi_{t+1})`` over the discrete actions,
  ``L_AP`` = cross-entropy against ``a_t``.

Pseudo-rewards (no gradient, none from AP): ``r = L`` if ``-eta <= L <= eta`` else ``1.5``
(paper §II.B, eqs. (10) and (12); the paper names both ``r_SP``, the second is ``r_RP``).
SP sees the encoding as data only (``phi_t`` and the target ``phi_{t+1}`` are constants for it,
so ``L_SP`` trains ``theta_SP`` alone): otherwise the encoder could zero ``L_SP``, and with it
the exploration bonus, by collapsing ``phi`` instead of the predictor learning the transition.
This departs from the paper, whose shared encoding (§II.B, Fig. 2) is trained through all
three losses; RP and AP train the shared encoder, as the paper intends.
"""

from typing import NamedTuple

import torch
from torch import nn
from torch.nn import functional

OUT_OF_BOUND_PSEUDO_REWARD = 1.5
"""
Pseudo-reward when the auxiliary loss leaves ``[-eta, eta]``.

Paper §II.B, eqs. (10) and (12): ``r_SP = L_SP if -eta_SP <= L_SP <= eta_SP else 1.5``, and
likewise ``r_RP`` from ``L_RP`` and ``eta_RP``.
"""


class AuxiliaryLosses(NamedTuple):
    """Per-transition auxiliary losses, each of shape ``(N,)``, with gradient."""

    state_prediction: torch.Tensor
    """``L_SP = 1/2 ||phi_hat(s_{t+1}) - phi(s_{t+1})||_2^2`` (paper §II.B, eq. (9))."""

    reward_prediction: torch.Tensor
    """``L_RP = 1/2 (r_hat_t - r_t)^2`` (paper §II.B, eq. (11))."""

    action_prediction: torch.Tensor
    """``L_AP``, cross-entropy against ``a_t`` (paper §II.B, text; no numbered equation)."""


def bounded_pseudo_reward(loss: torch.Tensor, bound: float,
                          outside: float = OUT_OF_BOUND_PSEUDO_REWARD) -> torch.Tensor:
    """``r = L if -eta <= L <= eta else outside`` elementwise, detached from the graph."""
    loss = loss.detach()
    return torch.where((loss >= -bound) & (loss <= bound), loss, torch.full_like(loss, outside))


def _mlp(inputs: int, hidden: int, outputs: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inputs, hidden), nn.ReLU(), nn.Linear(hidden, outputs))


class AuxiliaryHeads(nn.Module):
    """The networks ``theta_SP``, ``theta_RP`` and ``theta_AP``."""

    def __init__(self, feature_size: int, action_count: int, hidden: int):
        super().__init__()
        self.action_count = action_count
        self.state_prediction = _mlp(feature_size + action_count, hidden, feature_size)
        self.reward_prediction = _mlp(2 * feature_size + action_count, hidden, 1)
        self.action_prediction = _mlp(2 * feature_size, hidden, action_count)

    def forward(self, features: torch.Tensor, actions: torch.Tensor,
                next_features: torch.Tensor, rewards: torch.Tensor) -> AuxiliaryLosses:
        """
        Losses for ``N`` transitions.

        :param features: ``phi(s_t)``, ``(N, F)``.
        :param actions: ``a_t``, integer ``(N,)``.
        :param next_features: ``phi(s_{t+1})``, ``(N, F)``.
        :param rewards: environment reward ``r_t``, ``(N,)``.
        """
        one_hot = functional.one_hot(actions, self.action_count).to(features.dtype)
        predicted_next = self.state_prediction(torch.cat((features.detach(), one_hot), dim=1))
        state_loss = 0.5 * (predicted_next - next_features.detach()).pow(2).sum(dim=1)
        predicted_reward = self.reward_prediction(
            torch.cat((features, one_hot, next_features), dim=1)).squeeze(1)
        reward_loss = 0.5 * (predicted_reward - rewards).pow(2)
        action_logits = self.action_prediction(torch.cat((features, next_features), dim=1))
        action_loss = functional.cross_entropy(action_logits, actions, reduction='none')
        return AuxiliaryLosses(state_loss, reward_loss, action_loss)
