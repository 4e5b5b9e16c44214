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
stop early once the policy has moved that far from the collecting one. With
``clip_to_behaviour`` and a rollout that recorded ``log pi_b(a_t | s_t)`` (the robot's
decisions) that surrogate, in one step or in reuse, is taken against the recorded ``pi_b``.
"""

import copy
from dataclasses import dataclass
import math
from typing import Optional, Sequence

from macn_nav.model.policy import MACNPolicy
from macn_nav.rl.config import A2CConfig, RLError
from macn_nav.rl.losses import (actor_critic_terms, anchor_term, auxiliary_terms,
                                chosen_log_probability, imitation_term, number, Targets,
                                training_targets, weighted_sum)
from macn_nav.rl.rollout import Rollout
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


def summarise_updates(updates: Sequence[UpdateStats]) -> dict:
    """
    One episode's updates in brief, for a log line (JSON-ready; None where no update had it).

    ``updates`` and ``applied`` count them; ``policy_loss``, ``entropy`` and ``anchor_kl`` are
    means over the applied ones, ``grad_norm`` their largest, ``reuse_steps`` their sum.
    """
    applied = [stats for stats in updates if stats.applied]

    def over(name, reduce):
        values = [getattr(stats, name) for stats in applied if getattr(stats, name) is not None]
        return reduce(values) if values else None

    def mean(values):
        return float(sum(values) / len(values))
    return {'updates': len(updates), 'applied': len(applied),
            'policy_loss': over('policy_loss', mean), 'entropy': over('entropy', mean),
            'grad_norm': over('grad_norm', max), 'anchor_kl': over('anchor_kl', mean),
            'reuse_steps': over('reuse_steps', sum)}


def make_optimizer(policy: MACNPolicy, config: A2CConfig) -> torch.optim.Adam:
    """Adam over all policy parameters (paper: Adam, learning rate 1e-4)."""
    return torch.optim.Adam(policy.parameters(), lr=config.learning_rate)


def success_annealed(rate: float, success: float, anneal_from: float) -> float:
    """
    Step size ``rate * min(1, (1 - success) / (1 - anneal_from))`` (not in the paper).

    Full below a success rate of ``anneal_from`` (in ``[0, 1)``), falling linearly to 0 at 100 %:
    a policy that succeeds stands still, and each failure gives the update its step back.
    """
    return rate * min(1.0, (1.0 - success) / (1.0 - anneal_from))


def _check_rollout(policy: MACNPolicy, rollout: Rollout):
    steps, envs = rollout.actions.shape
    expected = {
        'scans': (steps + 1, envs, policy.config.beams),
        'episode_starts': (steps + 1, envs),
        'rewards': (steps, envs),
        'next_scans': (steps, envs, policy.config.beams),
        'next_valid': (steps, envs),
    }
    behaviour = rollout.behaviour_log_probabilities
    if behaviour is not None:
        expected['behaviour_log_probabilities'] = (steps, envs)
    for name, shape in expected.items():
        if tuple(getattr(rollout, name).shape) != shape:
            raise RLError(f'rollout.{name} has shape {tuple(getattr(rollout, name).shape)}, '
                          f'expected {shape}')
    if int(rollout.actions.min()) < 0 or int(rollout.actions.max()) >= policy.action_count:
        raise RLError(f'rollout actions outside 0..{policy.action_count - 1}')
    if behaviour is not None and not (bool(torch.isfinite(behaviour).all())
                                      and bool((behaviour <= 0.0).all())):
        raise RLError('rollout.behaviour_log_probabilities must be finite and <= 0')


def _guarded_step(policy: MACNPolicy, optimizer: torch.optim.Optimizer,
                  total_loss: torch.Tensor, config: A2CConfig):
    """Step 5: ``(None, grad norm)`` after a clipped Adam step, or ``(reason, norm)``."""
    if not math.isfinite(number(total_loss)):
        optimizer.zero_grad(set_to_none=True)
        return f'non-finite loss {number(total_loss)}; update skipped', math.nan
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
    pseudo_rewards, auxiliary_loss, figures = auxiliary_terms(policy, rollout,
                                                              unroll.features, config)
    targets = training_targets(rollout, pseudo_rewards, values, unroll.values[-1], config)
    policy_loss, value_loss, entropy = actor_critic_terms(
        logits, values, rollout.actions, targets, config, _recorded_behaviour(rollout, config))
    total_loss = (weighted_sum(policy_loss, value_loss, entropy, auxiliary_loss, config)
                  + imitation_term(rollout, logits, config, figures)
                  + anchor_term(logits, anchor_logits, config, figures))
    reason, grad_norm = _guarded_step(policy, optimizer, total_loss, config)
    return UpdateStats(reason is None, reason, number(total_loss), number(policy_loss),
                       number(value_loss), number(entropy), grad_norm,
                       number(targets.returns.mean()), **figures)


def _reused_update(policy: MACNPolicy, optimizer: torch.optim.Optimizer, rollout: Rollout,
                   config: A2CConfig, generator: Optional[torch.Generator],
                   anchor_logits: Optional[torch.Tensor]) -> UpdateStats:
    """
    ``epochs`` passes over ``rollout``, each in ``minibatches`` groups of whole env sequences.

    Targets, pseudo-rewards and ``log pi_old`` come from one pass without gradient before any
    step (the policy that collected the rollout; ``log pi_old`` is the recorded ``pi_b`` with
    ``clip_to_behaviour``); every group is then unrolled again from its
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
        pseudo_rewards, _, figures = auxiliary_terms(policy, rollout, unroll.features,
                                                     config)
        targets = training_targets(rollout, pseudo_rewards, unroll.values[:-1],
                                   unroll.values[-1], config)
        behaviour = _recorded_behaviour(rollout, config)
        if behaviour is None:
            behaviour = chosen_log_probability(
                functional.log_softmax(unroll.logits[:-1], dim=-1), rollout.actions)
        imitation_term(rollout, unroll.logits[:-1], config, figures)
        anchor_term(unroll.logits[:-1], anchor_logits, config, figures)
    saved = (copy.deepcopy(policy.state_dict()), copy.deepcopy(optimizer.state_dict()))
    sums = {'total': 0.0, 'policy': 0.0, 'value': 0.0, 'entropy': 0.0}
    largest_norm, steps = 0.0, 0
    for group in _reuse_groups(envs, config, generator):
        part = rollout.envs(group)
        part_targets = Targets(*(field[:, group] for field in targets))
        optimizer.zero_grad(set_to_none=True)
        unroll = policy.unroll(part.scans, part.initial_state, part.episode_starts)
        logits, values = unroll.logits[:-1], unroll.values[:-1]
        if steps and _past_target_kl(logits, part.actions, behaviour[:, group], config):
            break
        _, auxiliary_loss, step_figures = auxiliary_terms(policy, part, unroll.features,
                                                          config)
        policy_loss, value_loss, entropy = actor_critic_terms(
            logits, values, part.actions, part_targets, config, behaviour[:, group])
        total_loss = (weighted_sum(policy_loss, value_loss, entropy, auxiliary_loss,
                                   config)
                      + imitation_term(part, logits, config, step_figures)
                      + anchor_term(logits, None if anchor_logits is None
                                    else anchor_logits[:, group], config, step_figures))
        reason, grad_norm = _guarded_step(policy, optimizer, total_loss, config)
        if reason is not None:
            policy.load_state_dict(saved[0])
            optimizer.load_state_dict(saved[1])
            return UpdateStats(False, f'{reason} (pass step {steps + 1}; the whole '
                               'update undone)', number(total_loss),
                               number(policy_loss), number(value_loss),
                               number(entropy), grad_norm,
                               number(targets.returns.mean()), **figures)
        for key, value in (('total', total_loss), ('policy', policy_loss),
                           ('value', value_loss), ('entropy', entropy)):
            sums[key] += number(value)
        largest_norm, steps = max(largest_norm, grad_norm), steps + 1
    return UpdateStats(True, None, sums['total'] / steps, sums['policy'] / steps,
                       sums['value'] / steps, sums['entropy'] / steps, largest_norm,
                       number(targets.returns.mean()), reuse_steps=steps, **figures)


def _recorded_behaviour(rollout: Rollout, config: A2CConfig) -> Optional[torch.Tensor]:
    """``log pi_b`` ``(T, B)`` the surrogate is clipped against, when the rollout recorded it."""
    if not config.clip_to_behaviour:
        return None
    return rollout.behaviour_log_probabilities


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
        log_ratio = (chosen_log_probability(functional.log_softmax(logits, dim=-1), actions)
                     - behaviour)
        return number((log_ratio.exp() - 1.0 - log_ratio).mean()) > 1.5 * config.target_kl
