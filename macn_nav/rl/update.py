"""
The A2C + auxiliary-reward update (paper §II): losses, pseudo-rewards, one guarded step.

For a rollout of ``T x B`` transitions the update

1. recomputes the policy from the rollout's saved recurrent state (:meth:`MACNPolicy.unroll`);
2. for AR variants, evaluates SP / RP / AP on ``(phi(s_t), a_t, r_t, phi(s_{t+1}))`` and forms
   the trained reward ``r_t + r_SP + r_RP`` (pseudo-rewards bounded by ``eta``, no gradient;
   paper §II.B, eq. (14) prints ``r_t + r_SP + r_AP``, but its text gives AP no pseudo-reward:
   the second term is the reward-prediction one of eq. (12), which the paper also calls
   ``r_SP``), centred on the rollout's mean with ``centre_pseudo_rewards``; with
   ``state_prediction_per_feature`` ``L_SP`` is the mean over the features
   instead of the sum, and with ``reward_prediction_scaled`` RP predicts
   ``reward_scale * r_t`` (both not in the paper, see :class:`A2CConfig`);
3. computes the n-step returns ``V_t^targ`` of the trained reward times ``reward_scale``
   (lambda-returns with ``trace_decay < 1``),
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

With ``anchor_coefficient > 0`` and ``anchor_logits`` (an anchor policy's logits on the
rollout's steps, not in the paper) ``L_total`` gains ``anchor_coefficient *
E_t[KL(pi_anchor || pi)]``: a trust region around the anchor (the learner's last good weights).

With ``epochs`` or ``minibatches`` above 1 (not in the paper) steps 1–3 run once without
gradient and the rollout is then reused: ``epochs`` passes, each over ``minibatches`` groups of
whole env sequences, each group one step 4–5 with the policy term replaced by PPO's clipped
surrogate against the collecting policy (Schulman et al. 2017), so that more than one step can
be taken per collected sample without leaving its neighbourhood; with ``target_kl`` the passes
stop early once the policy has moved that far from the collecting one.
"""

import copy
from dataclasses import dataclass
import math
from typing import NamedTuple, Optional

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

    anchor_kl: Optional[float] = None
    """``E_t[KL(pi_anchor || pi)]`` before the step; None without an anchor term."""

    reuse_steps: Optional[int] = None
    """Gradient steps a reused rollout took (fewer than planned after a ``target_kl`` stop)."""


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


class _Targets(NamedTuple):
    """What one rollout's update trains towards, computed once, without gradient."""

    returns: torch.Tensor
    """``V_t^targ`` ``(T, B)``, in the critic's (scaled) units."""

    advantages: torch.Tensor
    """``A_t`` ``(T, B)``, standardised with ``normalize_advantages``."""


def _auxiliary_terms(policy: MACNPolicy, rollout: Rollout, features: torch.Tensor,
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
    next_features = _next_features(policy, rollout, features).flatten(0, 1)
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
    state_loss = _masked_mean(losses.state_prediction, valid)
    reward_loss = _masked_mean(losses.reward_prediction, valid)
    action_loss = _masked_mean(losses.action_prediction, valid)
    weighted = (config.state_prediction_weight * state_loss
                + config.reward_prediction_weight * reward_loss
                + config.action_prediction_weight * action_loss)
    figures = {
        'state_prediction_loss': _number(state_loss),
        'reward_prediction_loss': _number(reward_loss),
        'action_prediction_loss': _number(action_loss),
        'mean_state_pseudo_reward': _number(state_reward.mean()),
        'mean_reward_pseudo_reward': _number(reward_reward.mean()),
    }
    pseudo_rewards = state_reward + reward_reward
    if config.centre_pseudo_rewards:
        pseudo_rewards = (pseudo_rewards - _masked_mean(pseudo_rewards, valid)) * valid
    return pseudo_rewards.view(steps, envs), weighted, figures


def _next_features(policy: MACNPolicy, rollout: Rollout, features: torch.Tensor):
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


def _targets(rollout: Rollout, pseudo_rewards: torch.Tensor, values: torch.Tensor,
             bootstrap: torch.Tensor, config: A2CConfig) -> _Targets:
    """Step 3: returns and advantages of the trained reward, from the critic's ``values``."""
    rewards = rollout.rewards + pseudo_rewards
    values = values.detach()
    returns = n_step_returns(rewards * config.reward_scale, rollout.dones, bootstrap,
                             config.discount, rollout.truncation_values, values,
                             config.trace_decay)
    advantages = returns - values
    if config.normalize_advantages and advantages.numel() > 1:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    return _Targets(returns, advantages)


def _chosen(log_probabilities: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """``log pi(a_t | s_t)`` ``(T, B)`` from log-probabilities ``(T, B, actions)``."""
    return log_probabilities.gather(-1, actions.unsqueeze(-1)).squeeze(-1)


def _actor_critic_terms(logits: torch.Tensor, values: torch.Tensor, actions: torch.Tensor,
                        targets: _Targets, config: A2CConfig,
                        behaviour: Optional[torch.Tensor] = None):
    """
    ``(policy loss, value loss, entropy)`` of ``L_AC`` (step 4).

    With ``behaviour`` (``log pi_old(a_t | s_t)`` ``(T, B)``, the policy that collected the
    rollout) the policy loss is PPO's clipped surrogate
    ``-E[min(rho_t A_t, clip(rho_t, 1 - eps, 1 + eps) A_t)]``, ``rho_t = pi / pi_old``
    (Schulman et al. 2017, eq. (7)), which equals A2C's gradient at ``rho_t = 1``.
    """
    log_probabilities = functional.log_softmax(logits, dim=-1)
    chosen = _chosen(log_probabilities, actions)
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


def _weighted_sum(policy_loss, value_loss, entropy, auxiliary_loss, config: A2CConfig):
    """``L_AC + lambda_SP L_SP + lambda_RP L_RP + lambda_AP L_AP`` (step 4)."""
    return (policy_loss + config.value_coefficient * value_loss
            - config.entropy_coefficient * entropy + auxiliary_loss)


def _imitation_term(rollout: Rollout, logits: torch.Tensor, config: A2CConfig, figures: dict):
    """``lambda_IM L_IM`` where the rollout carries expert labels (0 otherwise)."""
    if rollout.expert_actions is None or config.imitation_weight <= 0.0:
        return torch.zeros(())
    imitation_loss = functional.cross_entropy(logits.flatten(0, 1),
                                              rollout.expert_actions.flatten())
    figures['imitation_loss'] = _number(imitation_loss)
    figures['expert_agreement'] = _number(
        (logits.argmax(dim=-1) == rollout.expert_actions).float().mean())
    return config.imitation_weight * imitation_loss


def _anchor_term(logits: torch.Tensor, anchor_logits: Optional[torch.Tensor],
                 config: A2CConfig, figures: dict):
    """``anchor_coefficient * E_t[KL(pi_anchor || pi)]`` with anchor logits (0 otherwise)."""
    if anchor_logits is None or config.anchor_coefficient <= 0.0:
        return torch.zeros(())
    anchor = functional.log_softmax(anchor_logits.detach(), dim=-1)
    divergence = (anchor.exp() * (anchor - functional.log_softmax(logits, dim=-1))).sum(
        dim=-1).mean()
    figures['anchor_kl'] = _number(divergence)
    return config.anchor_coefficient * divergence


def _guarded_step(policy: MACNPolicy, optimizer: torch.optim.Optimizer,
                  total_loss: torch.Tensor, config: A2CConfig):
    """Step 5: ``(None, grad norm)`` after a clipped Adam step, or ``(reason, norm)``."""
    if not math.isfinite(_number(total_loss)):
        optimizer.zero_grad(set_to_none=True)
        return f'non-finite loss {_number(total_loss)}; update skipped', math.nan
    total_loss.backward()
    grad_norm = float(torch.nn.utils.clip_grad_norm_(policy.parameters(), config.max_grad_norm))
    if not math.isfinite(grad_norm):
        optimizer.zero_grad(set_to_none=True)
        return f'non-finite gradient norm {grad_norm}; update skipped', grad_norm
    optimizer.step()
    return None, grad_norm


def a2c_update(policy: MACNPolicy, optimizer: torch.optim.Optimizer, rollout: Rollout,
               config: A2CConfig, generator: Optional[torch.Generator] = None,
               anchor_logits: Optional[torch.Tensor] = None) -> UpdateStats:
    """
    Update on ``rollout``, guarded (see the module docstring): one gradient step (A2C).

    With ``config.epochs`` or ``config.minibatches`` above 1 the rollout is reused instead
    (:func:`_reused_update`); ``generator`` then shuffles the minibatches. ``anchor_logits``
    ``(T, B, actions)``: the anchor policy's logits on ``scans[:-1]``, for
    ``config.anchor_coefficient``.
    """
    _check_rollout(policy, rollout)
    if anchor_logits is not None and tuple(anchor_logits.shape) != (
            *rollout.actions.shape, policy.action_count):
        raise RLError(f'anchor_logits has shape {tuple(anchor_logits.shape)}, expected '
                      f'{(*rollout.actions.shape, policy.action_count)}')
    if config.epochs * config.minibatches > 1:
        return _reused_update(policy, optimizer, rollout, config, generator, anchor_logits)
    policy.train()
    optimizer.zero_grad(set_to_none=True)
    unroll = policy.unroll(rollout.scans, rollout.initial_state, rollout.episode_starts)
    logits, values = unroll.logits[:-1], unroll.values[:-1]
    pseudo_rewards, auxiliary_loss, figures = _auxiliary_terms(policy, rollout,
                                                               unroll.features, config)
    targets = _targets(rollout, pseudo_rewards, values, unroll.values[-1], config)
    policy_loss, value_loss, entropy = _actor_critic_terms(logits, values, rollout.actions,
                                                           targets, config)
    total_loss = (_weighted_sum(policy_loss, value_loss, entropy, auxiliary_loss, config)
                  + _imitation_term(rollout, logits, config, figures)
                  + _anchor_term(logits, anchor_logits, config, figures))
    reason, grad_norm = _guarded_step(policy, optimizer, total_loss, config)
    return UpdateStats(reason is None, reason, _number(total_loss), _number(policy_loss),
                       _number(value_loss), _number(entropy), grad_norm,
                       _number(targets.returns.mean()), **figures)


def _reused_update(policy: MACNPolicy, optimizer: torch.optim.Optimizer, rollout: Rollout,
                   config: A2CConfig, generator: Optional[torch.Generator],
                   anchor_logits: Optional[torch.Tensor]) -> UpdateStats:
    """
    ``epochs`` passes over ``rollout``, each in ``minibatches`` groups of whole env sequences.

    Targets, pseudo-rewards and ``log pi_old`` come from one pass without gradient before any
    step (the policy that collected the rollout); every group is then unrolled again from its
    saved recurrent state and takes one guarded step on the clipped surrogate, the value error
    to the fixed targets and its own auxiliary losses. A non-finite step restores the weights
    and optimizer state of before the update: nothing of it is applied. Losses reported are
    the means over the steps; the gradient norm is the largest.
    """
    envs = rollout.actions.shape[1]
    if envs % config.minibatches:
        raise RLError(f'A2CConfig.minibatches ({config.minibatches}) must divide the '
                      f"rollout's {envs} environments")
    policy.train()
    with torch.no_grad():
        unroll = policy.unroll(rollout.scans, rollout.initial_state, rollout.episode_starts)
        pseudo_rewards, _, figures = _auxiliary_terms(policy, rollout, unroll.features,
                                                      config)
        targets = _targets(rollout, pseudo_rewards, unroll.values[:-1], unroll.values[-1],
                           config)
        behaviour = _chosen(functional.log_softmax(unroll.logits[:-1], dim=-1),
                            rollout.actions)
        _imitation_term(rollout, unroll.logits[:-1], config, figures)
        _anchor_term(unroll.logits[:-1], anchor_logits, config, figures)
    saved = (copy.deepcopy(policy.state_dict()), copy.deepcopy(optimizer.state_dict()))
    sums = {'total': 0.0, 'policy': 0.0, 'value': 0.0, 'entropy': 0.0}
    largest_norm, steps = 0.0, 0
    for group in _reuse_groups(envs, config, generator):
        part = rollout.envs(group)
        part_targets = _Targets(*(field[:, group] for field in targets))
        optimizer.zero_grad(set_to_none=True)
        unroll = policy.unroll(part.scans, part.initial_state, part.episode_starts)
        logits, values = unroll.logits[:-1], unroll.values[:-1]
        if steps and _past_target_kl(logits, part.actions, behaviour[:, group], config):
            break
        _, auxiliary_loss, step_figures = _auxiliary_terms(policy, part, unroll.features,
                                                           config)
        policy_loss, value_loss, entropy = _actor_critic_terms(
            logits, values, part.actions, part_targets, config, behaviour[:, group])
        total_loss = (_weighted_sum(policy_loss, value_loss, entropy, auxiliary_loss,
                                    config)
                      + _imitation_term(part, logits, config, step_figures)
                      + _anchor_term(logits, None if anchor_logits is None
                                     else anchor_logits[:, group], config, step_figures))
        reason, grad_norm = _guarded_step(policy, optimizer, total_loss, config)
        if reason is not None:
            policy.load_state_dict(saved[0])
            optimizer.load_state_dict(saved[1])
            return UpdateStats(False, f'{reason} (pass step {steps + 1}; the whole '
                               'update undone)', _number(total_loss),
                               _number(policy_loss), _number(value_loss),
                               _number(entropy), grad_norm,
                               _number(targets.returns.mean()), **figures)
        for key, value in (('total', total_loss), ('policy', policy_loss),
                           ('value', value_loss), ('entropy', entropy)):
            sums[key] += _number(value)
        largest_norm, steps = max(largest_norm, grad_norm), steps + 1
    return UpdateStats(True, None, sums['total'] / steps, sums['policy'] / steps,
                       sums['value'] / steps, sums['entropy'] / steps, largest_norm,
                       _number(targets.returns.mean()), reuse_steps=steps, **figures)


def _reuse_groups(envs: int, config: A2CConfig, generator: Optional[torch.Generator]):
    """Yield the env indices of each step of a reuse: ``epochs`` shuffles in ``minibatches``."""
    for _ in range(config.epochs):
        yield from torch.randperm(envs, generator=generator).view(config.minibatches, -1)


def _past_target_kl(logits: torch.Tensor, actions: torch.Tensor, behaviour: torch.Tensor,
                    config: A2CConfig) -> bool:
    """Whether ``E_t[(rho_t - 1) - log rho_t]`` on these steps exceeds ``1.5 * target_kl``."""
    if config.target_kl <= 0.0:
        return False
    with torch.no_grad():
        log_ratio = _chosen(functional.log_softmax(logits, dim=-1), actions) - behaviour
        return _number((log_ratio.exp() - 1.0 - log_ratio).mean()) > 1.5 * config.target_kl
