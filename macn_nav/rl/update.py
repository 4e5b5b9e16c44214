"""
The A2C + auxiliary-reward update (paper §II): losses, pseudo-rewards, one guarded step.

For a rollout of ``T x B`` transitions the update

1. recomputes the policy from the rollout's saved recurrent state (:meth:`MACNPolicy.unroll`);
2. for AR variants, evaluates SP / RP / AP on ``(phi(s_t), a_t, r_t, phi(s_{t+1}))`` and forms
   the trained reward ``r_t + r_SP + r_RP`` (pseudo-rewards bounded by ``eta``, no gradient;
   paper §II.B, eq. (14) prints ``r_t + r_SP + r_AP``, but its text gives AP no pseudo-reward:
   the second term is the reward-prediction one of eq. (12), which the paper also calls
   ``r_SP``); with ``state_prediction_per_feature`` ``L_SP`` is the mean over the features
   instead of the sum, and with ``reward_prediction_scaled`` RP predicts
   ``reward_scale * r_t`` (both not in the paper, see :class:`A2CConfig`);
3. computes the n-step returns ``V_t^targ`` of the trained reward times ``reward_scale``,
   bootstrapped from ``V(s_T)`` (and, with ``bootstrap_truncation``, from
   ``gamma V(s_final)`` where the step cap cut an episode) and the advantage
   ``A_t = V_t^targ - V(s_t)`` (no gradient through the target), standardised over the
   rollout with ``normalize_advantages``;
4. minimises ``L_total = L_AC + lambda_SP L_SP + lambda_RP L_RP + lambda_AP L_AP`` with
   ``L_AC = -E[log pi(a_t | s_t) A_t] + alpha E[(V(s_t) - V_t^targ)^2] - beta E[S[pi](s_t)]``,
   the negated objective that the paper maximises, ``L^enc_AC = E_t[log pi(a_t | phi(s_t)) A_t
   - alpha (V(phi(s_t)) - V_t^targ)^2 + beta S[pi](phi(s_t))]`` (paper §II.A, eq. (8): eq. (7)
   with the state read through the encoding ``phi(s_t)``). Paper §II.B, eq. (13) writes
   ``min L_total = L^enc_AC + ...`` without the minus, a sign slip against eq. (8). Plus
   ``lambda_IM L_IM``, the cross-entropy to a scripted expert's actions, when the rollout
   carries them and ``lambda_IM > 0`` (an imitation warm start, not in the paper);
5. clips the global gradient norm and takes one Adam step, unless the loss or any gradient is
   non-finite: then nothing is applied (weights and optimizer state stay as they were) and
   :class:`UpdateStats` says why.
"""

from dataclasses import dataclass
import math
from typing import Optional

from macn_nav.model.auxiliary import bounded_pseudo_reward
from macn_nav.model.policy import MACNPolicy
from macn_nav.rl.config import A2CConfig, RLError
from macn_nav.rl.rollout import n_step_returns, Rollout
import torch
from torch.nn import functional


@dataclass(frozen=True)
class UpdateStats:
    """What one update computed and whether it was applied (losses are batch means)."""

    applied: bool
    """False when the update was skipped; ``skip_reason`` then says why."""

    skip_reason: Optional[str]
    """``None``, or a message naming the non-finite quantity."""

    total_loss: float
    """``L_total``."""

    policy_loss: float
    """``-E[log pi(a_t | s_t) A_t]``."""

    value_loss: float
    """``E[(V(s_t) - V_t^targ)^2]`` (before the factor ``alpha``)."""

    entropy: float
    """``E[S[pi](s_t)]`` in nats."""

    grad_norm: float
    """Global gradient norm before clipping (NaN when the loss was non-finite)."""

    mean_return: float
    """Mean n-step return ``V_t^targ`` (trained rewards, pseudo-rewards included)."""

    state_prediction_loss: Optional[float] = None
    """``L_SP`` over the transitions with a known ``s_{t+1}``; None without AR heads."""

    reward_prediction_loss: Optional[float] = None
    """``L_RP``, likewise."""

    action_prediction_loss: Optional[float] = None
    """``L_AP``, likewise."""

    mean_state_pseudo_reward: Optional[float] = None
    """Mean ``r_SP`` per transition."""

    mean_reward_pseudo_reward: Optional[float] = None
    """Mean ``r_RP`` per transition."""

    imitation_loss: Optional[float] = None
    """``L_IM``; None when the update had no expert term."""

    expert_agreement: Optional[float] = None
    """Share of steps where the most likely action is the expert's; None without expert."""


def make_optimizer(policy: MACNPolicy, config: A2CConfig) -> torch.optim.Adam:
    """Adam over all policy parameters (paper: Adam, learning rate 1e-4)."""
    return torch.optim.Adam(policy.parameters(), lr=config.learning_rate)


def _check_rollout(policy: MACNPolicy, rollout: Rollout):
    steps, envs = rollout.actions.shape
    expected = {
        'scans': (steps + 1, envs, policy.config.beams),
        'episode_starts': (steps + 1, envs),
        'rewards': (steps, envs),
        'next_scans': (steps, envs, policy.config.beams),
        'next_valid': (steps, envs),
    }
    for name, shape in expected.items():
        if tuple(getattr(rollout, name).shape) != shape:
            raise RLError(f'rollout.{name} has shape {tuple(getattr(rollout, name).shape)}, '
                          f'expected {shape}')
    if int(rollout.actions.min()) < 0 or int(rollout.actions.max()) >= policy.action_count:
        raise RLError(f'rollout actions outside 0..{policy.action_count - 1}')


def _number(tensor: torch.Tensor) -> float:
    return float(tensor.detach())


def _masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return (values * mask).sum() / mask.sum().clamp(min=1.0)


def a2c_update(policy: MACNPolicy, optimizer: torch.optim.Optimizer, rollout: Rollout,
               config: A2CConfig) -> UpdateStats:
    """One guarded gradient step on ``rollout`` (see the module docstring)."""
    _check_rollout(policy, rollout)
    steps, envs = rollout.actions.shape
    policy.train()
    optimizer.zero_grad(set_to_none=True)
    unroll = policy.unroll(rollout.scans, rollout.initial_state, rollout.episode_starts)
    logits, values = unroll.logits[:-1], unroll.values[:-1]
    actions = rollout.actions
    rewards = rollout.rewards
    auxiliary = {}
    auxiliary_loss = torch.zeros(())
    if policy.auxiliary is not None:
        valid = rollout.next_valid.flatten().to(torch.float32)
        next_features = policy.encode(rollout.next_scans.flatten(0, 1))
        predicted_rewards = rewards.flatten() * (config.reward_scale
                                                 if config.reward_prediction_scaled else 1.0)
        losses = policy.auxiliary(unroll.features[:-1].flatten(0, 1), actions.flatten(),
                                  next_features, predicted_rewards)
        if config.state_prediction_per_feature:
            losses = losses._replace(
                state_prediction=losses.state_prediction / next_features.shape[1])
        state_reward = bounded_pseudo_reward(losses.state_prediction,
                                             config.state_prediction_bound) * valid
        reward_reward = bounded_pseudo_reward(losses.reward_prediction,
                                              config.reward_prediction_bound) * valid
        rewards = rewards + (state_reward + reward_reward).view(steps, envs)
        state_loss = _masked_mean(losses.state_prediction, valid)
        reward_loss = _masked_mean(losses.reward_prediction, valid)
        action_loss = _masked_mean(losses.action_prediction, valid)
        auxiliary_loss = (config.state_prediction_weight * state_loss
                          + config.reward_prediction_weight * reward_loss
                          + config.action_prediction_weight * action_loss)
        auxiliary = {
            'state_prediction_loss': _number(state_loss),
            'reward_prediction_loss': _number(reward_loss),
            'action_prediction_loss': _number(action_loss),
            'mean_state_pseudo_reward': _number(state_reward.mean()),
            'mean_reward_pseudo_reward': _number(reward_reward.mean()),
        }

    returns = n_step_returns(rewards * config.reward_scale, rollout.dones, unroll.values[-1],
                             config.discount, rollout.truncation_values)
    advantages = returns - values.detach()
    if config.normalize_advantages and advantages.numel() > 1:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    log_probabilities = functional.log_softmax(logits, dim=-1)
    chosen = log_probabilities.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    entropy = -(log_probabilities.exp() * log_probabilities).sum(dim=-1).mean()
    policy_loss = -(chosen * advantages).mean()
    value_loss = (values - returns).pow(2).mean()
    total_loss = (policy_loss + config.value_coefficient * value_loss
                  - config.entropy_coefficient * entropy + auxiliary_loss)
    if rollout.expert_actions is not None and config.imitation_weight > 0.0:
        imitation_loss = functional.cross_entropy(logits.flatten(0, 1),
                                                  rollout.expert_actions.flatten())
        total_loss = total_loss + config.imitation_weight * imitation_loss
        auxiliary['imitation_loss'] = _number(imitation_loss)
        auxiliary['expert_agreement'] = _number(
            (logits.argmax(dim=-1) == rollout.expert_actions).float().mean())

    def stats(applied, reason, grad_norm):
        return UpdateStats(applied, reason, _number(total_loss), _number(policy_loss),
                           _number(value_loss), _number(entropy), grad_norm,
                           _number(returns.mean()), **auxiliary)

    if not math.isfinite(_number(total_loss)):
        optimizer.zero_grad(set_to_none=True)
        return stats(False, f'non-finite loss {_number(total_loss)}; update skipped', math.nan)
    total_loss.backward()
    grad_norm = float(torch.nn.utils.clip_grad_norm_(policy.parameters(), config.max_grad_norm))
    if not math.isfinite(grad_norm):
        optimizer.zero_grad(set_to_none=True)
        return stats(False, f'non-finite gradient norm {grad_norm}; update skipped', grad_norm)
    optimizer.step()
    return stats(True, None, grad_norm)
