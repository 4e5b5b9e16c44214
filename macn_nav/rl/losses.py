"""
The terms of the A2C + auxiliary-reward objective, steps 2-4 of :mod:`macn_nav.rl.update`.

Each function computes one part of ``L_total`` for an unrolled rollout (``T`` steps of ``B``
envs): the auxiliary losses and bounded pseudo-rewards (paper §II.B, eqs. (10)-(12)), the
returns and advantages the update trains towards, ``L_AC`` (eq. (8); PPO's clipped surrogate
when a rollout is reused or clipped to its recorded behaviour), and the optional imitation and
anchor terms (not in the paper).
:mod:`macn_nav.rl.update` composes them into guarded optimizer steps.
"""

from typing import NamedTuple, Optional

from macn_nav.model.auxiliary import bounded_pseudo_reward
from macn_nav.model.policy import MACNPolicy
from macn_nav.rl.config import A2CConfig
from macn_nav.rl.rollout import n_step_returns, Rollout
import torch
from torch.nn import functional


def number(tensor: torch.Tensor) -> float:
    """Return a one-element tensor as a Python float, outside the graph."""
    return float(tensor.detach())


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``values`` where ``mask`` is 1 (0 when it is nowhere)."""
    return (values * mask).sum() / mask.sum().clamp(min=1.0)


class Targets(NamedTuple):
    """What one rollout's update trains towards, computed once, without gradient."""

    returns: torch.Tensor
    """``V_t^targ`` ``(T, B)``, in the critic's (scaled) units."""

    advantages: torch.Tensor
    """``A_t`` ``(T, B)``, standardised with ``normalize_advantages``."""


def auxiliary_terms(policy: MACNPolicy, rollout: Rollout, features: torch.Tensor,
                    config: A2CConfig):
    """
    ``(pseudo-rewards (T, B), lambda-weighted auxiliary loss, their figures)`` (step 2).

    ``features``: the unroll's ``phi(s_t)`` for all ``T + 1`` scans. All zero and empty for
    variants without AR heads; the pseudo-rewards carry no gradient.
    """
    steps, envs = rollout.actions.shape
    if policy.auxiliary is None:
        return torch.zeros(steps, envs), torch.zeros(()), {}
    valid = rollout.next_valid.flatten().to(torch.float32)
    next_features = following_features(policy, rollout, features).flatten(0, 1)
    predicted_rewards = rollout.rewards.flatten() * (config.reward_scale
                                                     if config.reward_prediction_scaled else 1.0)
    losses = policy.auxiliary(features[:-1].flatten(0, 1), rollout.actions.flatten(),
                              next_features, predicted_rewards)
    if config.state_prediction_per_feature:
        losses = losses._replace(
            state_prediction=losses.state_prediction / next_features.shape[1])
    state_reward = bounded_pseudo_reward(losses.state_prediction,
                                         config.state_prediction_bound) * valid
    reward_reward = bounded_pseudo_reward(losses.reward_prediction,
                                          config.reward_prediction_bound) * valid
    state_loss = masked_mean(losses.state_prediction, valid)
    reward_loss = masked_mean(losses.reward_prediction, valid)
    action_loss = masked_mean(losses.action_prediction, valid)
    weighted = (config.state_prediction_weight * state_loss
                + config.reward_prediction_weight * reward_loss
                + config.action_prediction_weight * action_loss)
    figures = {
        'state_prediction_loss': number(state_loss),
        'reward_prediction_loss': number(reward_loss),
        'action_prediction_loss': number(action_loss),
        'mean_state_pseudo_reward': number(state_reward.mean()),
        'mean_reward_pseudo_reward': number(reward_reward.mean()),
    }
    pseudo_rewards = state_reward + reward_reward
    if config.centre_pseudo_rewards:
        pseudo_rewards = (pseudo_rewards - masked_mean(pseudo_rewards, valid)) * valid
    return pseudo_rewards.view(steps, envs), weighted, figures


def following_features(policy: MACNPolicy, rollout: Rollout, features: torch.Tensor):
    """
    ``phi(s_{t+1})`` ``(T, B, F)`` from the unroll's ``features`` ``(T + 1, B, F)``.

    Wherever ``next_scans[t]`` is ``scans[t + 1]`` (every step but an episode's last, whose
    ``scans[t + 1]`` starts the next one) that scan's encoding is already in ``features``; the
    encoder runs again only on the others.
    """
    following = features[1:]
    fresh = ~(rollout.next_scans == rollout.scans[1:]).all(dim=-1)
    if not bool(fresh.any()):
        return following
    following = following.clone()
    following[fresh] = policy.encode(rollout.next_scans[fresh])
    return following


def training_targets(rollout: Rollout, pseudo_rewards: torch.Tensor, values: torch.Tensor,
                     bootstrap: torch.Tensor, config: A2CConfig) -> Targets:
    """Step 3: returns and advantages of the trained reward, from the critic's ``values``."""
    rewards = rollout.rewards + pseudo_rewards
    values = values.detach()
    returns = n_step_returns(rewards * config.reward_scale, rollout.dones, bootstrap,
                             config.discount, rollout.truncation_values, values,
                             config.trace_decay)
    advantages = returns - values
    if config.normalize_advantages and advantages.numel() > 1:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    return Targets(returns, advantages)


def chosen_log_probability(log_probabilities: torch.Tensor,
                           actions: torch.Tensor) -> torch.Tensor:
    """``log pi(a_t | s_t)`` ``(T, B)`` from log-probabilities ``(T, B, actions)``."""
    return log_probabilities.gather(-1, actions.unsqueeze(-1)).squeeze(-1)


def actor_critic_terms(logits: torch.Tensor, values: torch.Tensor, actions: torch.Tensor,
                       targets: Targets, config: A2CConfig,
                       behaviour: Optional[torch.Tensor] = None):
    """
    ``(policy loss, value loss, entropy)`` of ``L_AC`` (step 4).

    With ``behaviour`` (``log pi_old(a_t | s_t)`` ``(T, B)``, the policy that collected the
    rollout: recomputed, or recorded by the robot) the policy loss is PPO's clipped surrogate
    ``-E[min(rho_t A_t, clip(rho_t, 1 - eps, 1 + eps) A_t)]``, ``rho_t = pi / pi_old``
    (Schulman et al. 2017, eq. (7)), which equals A2C's gradient at ``rho_t = 1``.
    """
    log_probabilities = functional.log_softmax(logits, dim=-1)
    chosen = chosen_log_probability(log_probabilities, actions)
    entropy = -(log_probabilities.exp() * log_probabilities).sum(dim=-1).mean()
    if behaviour is None:
        policy_loss = -(chosen * targets.advantages).mean()
    else:
        ratio = (chosen - behaviour).exp()
        clipped = ratio.clamp(1.0 - config.clip_range, 1.0 + config.clip_range)
        policy_loss = -torch.min(ratio * targets.advantages,
                                 clipped * targets.advantages).mean()
    value_loss = (values - targets.returns).pow(2).mean()
    return policy_loss, value_loss, entropy


def weighted_sum(policy_loss, value_loss, entropy, auxiliary_loss, config: A2CConfig):
    """``L_AC + lambda_SP L_SP + lambda_RP L_RP + lambda_AP L_AP`` (step 4)."""
    return (policy_loss + config.value_coefficient * value_loss
            - config.entropy_coefficient * entropy + auxiliary_loss)


def imitation_term(rollout: Rollout, logits: torch.Tensor, config: A2CConfig, figures: dict):
    """``lambda_IM L_IM`` where the rollout carries expert labels (0 otherwise)."""
    if rollout.expert_actions is None or config.imitation_weight <= 0.0:
        return torch.zeros(())
    imitation_loss = functional.cross_entropy(logits.flatten(0, 1),
                                              rollout.expert_actions.flatten())
    figures['imitation_loss'] = number(imitation_loss)
    figures['expert_agreement'] = number(
        (logits.argmax(dim=-1) == rollout.expert_actions).float().mean())
    return config.imitation_weight * imitation_loss


def anchor_term(logits: torch.Tensor, anchor_logits: Optional[torch.Tensor],
                config: A2CConfig, figures: dict):
    """``anchor_coefficient * E_t[KL(pi_anchor || pi)]`` with anchor logits (0 otherwise)."""
    if anchor_logits is None or config.anchor_coefficient <= 0.0:
        return torch.zeros(())
    anchor = functional.log_softmax(anchor_logits.detach(), dim=-1)
    divergence = (anchor.exp() * (anchor - functional.log_softmax(logits, dim=-1))).sum(
        dim=-1).mean()
    figures['anchor_kl'] = number(divergence)
    return config.anchor_coefficient * divergence
