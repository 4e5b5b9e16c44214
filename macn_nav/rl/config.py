"""Hyper-parameters of the A2C + auxiliary-reward update (paper §II, defaults from §IV.A)."""

from dataclasses import asdict, dataclass, fields
import math


class RLError(ValueError):
    """A training configuration, rollout or environment that the RL core cannot use."""


@dataclass(frozen=True)
class A2CConfig:
    """Everything an update needs besides the policy; saved as training provenance."""

    rollout_steps: int = 30
    """``T``, steps per rollout and the horizon of the n-step returns (paper: 30-step returns)."""

    discount: float = 0.95
    """``gamma``, discount of the returns (paper §IV.A: 0.95)."""

    value_coefficient: float = 0.5
    """
    ``alpha``, weight of the value error ``(V_theta(s_t) - V_t^targ)^2`` (paper §IV.A: 0.5).

    In the actor-critic objective that the paper maximises (§II.A, eq. (7)),
    ``L_AC = E_t[log pi_theta(a_t | s_t) A_t - alpha (V_theta(s_t) - V_t^targ)^2
    + beta S[pi_theta](s_t)]``.
    """

    entropy_coefficient: float = 0.01
    """``beta``, weight of the entropy bonus ``S[pi_theta](s_t)`` in ``L_AC`` (§IV.A: 0.01)."""

    state_prediction_weight: float = 0.2
    """``lambda_SP``, weight of ``L_SP`` in ``L_total`` (paper: 0.2)."""

    reward_prediction_weight: float = 0.1
    """``lambda_RP``, weight of ``L_RP`` in ``L_total`` (paper: 0.1)."""

    action_prediction_weight: float = 0.1
    """``lambda_AP``, weight of ``L_AP`` in ``L_total`` (paper: 0.1)."""

    state_prediction_bound: float = 2.0
    """``eta_SP``, bound on ``L_SP`` for it to be used as pseudo-reward ``r_SP`` (paper: 2)."""

    reward_prediction_bound: float = 2.0
    """``eta_RP``, bound on ``L_RP`` for it to be used as pseudo-reward ``r_RP`` (paper: 2)."""

    reward_scale: float = 1.0
    """
    Factor on the trained reward ``r_t + r_SP + r_RP`` before the returns (not in the paper:
    with the +500 goal the unscaled value error swamps every other gradient; 1 keeps it as is).
    """

    imitation_weight: float = 0.0
    """
    ``lambda_IM``, weight of ``L_IM = -E[log pi(a*_t | s_t)]``, the cross-entropy to the action
    ``a*_t`` a scripted expert would take in the visited state (DAgger-style warm start; not in
    the paper; 0 disables it, and rollouts without expert labels ignore it).
    """

    learning_rate: float = 1e-4
    """Adam step size (paper §IV.A: 0.0001)."""

    normalize_advantages: bool = False
    """
    Standardise the advantages ``A_t`` over the rollout (zero mean, unit deviation) before the
    policy term (not in the paper; PPO/SB3 practice): the policy gradient then has the same
    scale whatever the reward scale, instead of being dwarfed by the value gradient.
    """

    bootstrap_truncation: bool = False
    """
    Where an episode ends by its step cap (``truncated``, not ``terminated``), bootstrap the
    return from ``gamma V(s_final)`` instead of treating the cut as terminal (not in the
    paper; SB3 does it): a time limit is not part of the task, so the critic should not learn
    that surviving step 499 is worth nothing more.
    """

    state_prediction_per_feature: bool = False
    """
    ``L_SP`` as the mean over the ``F`` features, ``1/(2F) ||phi_hat - phi||^2``, instead of
    their sum (paper eq. (9): the sum). With the sum over 64 features in ``[-1, 1]``, ``L_SP``
    leaves ``[-eta_SP, eta_SP]`` within a few updates and ``r_SP`` becomes the constant 1.5 of
    eq. (10) on every step, a survival bonus with no information; the mean stays inside the
    bound, so ``r_SP`` is the prediction error itself (a curiosity bonus).
    """

    reward_prediction_scaled: bool = False
    """
    Train RP on ``reward_scale * r_t``, the reward the returns use, instead of the raw ``r_t``
    (not in the paper, which has no reward scale): the raw +500 goal step alone gives
    ``L_RP`` ~ 125,000 and drives the shared encoder, and ``r_RP`` is then 1.5 everywhere.
    """

    centre_pseudo_rewards: bool = False
    """
    Subtract the rollout's mean ``r_SP + r_RP`` (over the transitions with a known
    ``s_{t+1}``) from every transition's (not in the paper). The paper's pseudo-rewards are
    never negative (a bounded loss, or 1.5), so in an episodic task they are a bonus for every
    step alive, which makes staying alive worth more against an episode-ending goal; centred,
    they still rank surprising transitions above familiar ones but add no survival bonus.
    """

    trace_decay: float = 1.0
    """
    ``lambda`` of the lambda-returns (GAE) used as ``V_t^targ`` (not in the paper, whose
    targets are the plain 30-step returns, ``lambda = 1``); SB3's PPO uses 0.95. Must be in
    [0, 1]; see :func:`macn_nav.rl.rollout.n_step_returns`.
    """

    epochs: int = 1
    """
    Passes over each rollout (not in the paper: 1, one A2C step per rollout). Above 1 the
    rollout is reused with PPO's clipped surrogate (:func:`macn_nav.rl.update.a2c_update`): more
    gradient steps per collected sample, which is what a robot's expensive samples need.
    """

    minibatches: int = 1
    """
    Groups of whole env sequences per pass, one gradient step each (not in the paper: 1); must
    divide the number of environments. Above 1 the rollout is reused as with ``epochs``.
    """

    clip_range: float = 0.2
    """
    ``epsilon`` of the clipped probability ratio ``clip(pi / pi_old, 1 - eps, 1 + eps)`` when a
    rollout is reused (PPO's 0.2), and of ``pi / pi_b`` with :attr:`clip_to_behaviour`; unused
    otherwise with one step per rollout. Must be > 0.
    """

    clip_to_behaviour: bool = False
    """
    Where a rollout carries the recorded ``log pi_b(a_t | s_t)`` of the weights that chose
    (:attr:`Rollout.behaviour_log_probabilities`: the robot's data, which an older version or a
    recorded run collected), the policy term is PPO's clipped surrogate against ``pi_b``
    instead of A2C's (not in the paper). Its gradient is A2C's where ``pi = pi_b`` and 0 once
    ``pi / pi_b`` has left ``[1 - clip_range, 1 + clip_range]`` in the advantage's direction,
    so data of another policy cannot pull the weights far from the one that lived it. Off:
    the data is treated as the current policy's, as in the paper.
    """

    target_kl: float = 0.0
    """
    Early stop of a reused rollout (not in the paper; SB3's PPO ``target_kl``): before each
    step after the first, when the estimate ``E_t[(rho_t - 1) - log rho_t]`` of
    ``KL(pi_old || pi)`` on the step's minibatch exceeds ``1.5 * target_kl``, the remaining
    passes are skipped, so one noisy rollout cannot carry the policy far. 0, the default, never
    stops; unused with one step per rollout.
    """

    exploration_persistence: float = 1.0
    """
    Mean number of steps a rollout's sampling noise is held (not in the paper: 1, a fresh sample
    each step): above 1, actions are drawn by :class:`macn_nav.rl.exploration.PersistentSampler`
    (Gumbel-max with the noise kept ``exploration_persistence`` steps on average), so a near-
    uniform policy explores with sustained turns instead of dithering. Must be >= 1.
    """

    max_grad_norm: float = 0.5
    """Global gradient-norm clip (not given in the paper; the usual A2C value)."""

    anchor_coefficient: float = 0.0
    """
    Weight of ``E_t[KL(pi_anchor(.|s_t) || pi_theta(.|s_t))]``, a penalty on leaving an anchor
    policy whose logits the caller gives the update (not in the paper; the on-robot learner
    anchors to its last good weights). 0, the default, adds nothing: the update is unchanged.
    """

    anchor_average: float = 0.99
    """
    Where the anchor of :attr:`anchor_coefficient` comes from in simulation training
    (:class:`~macn_nav.rl.trainer.Trainer`; not in the paper): an exponential moving average
    of the weights, ``theta_bar <- a theta_bar + (1 - a) theta`` after every applied update,
    with ``a`` this value, so the penalty resists a drift of the policy over about
    ``1 / (1 - a)`` updates rather than a single step. Must be in [0, 1); 0 anchors to the
    weights before the last update. The on-robot learner ignores it (it anchors to its
    last good weights).
    """

    def __post_init__(self):
        for name in ('rollout_steps', 'epochs', 'minibatches'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise RLError(f'A2CConfig.{name} must be a positive integer, got {value!r}')
        for field in fields(self):
            value = getattr(self, field.name)
            if field.type is bool and not isinstance(value, bool):
                raise RLError(f'A2CConfig.{field.name} must be true or false, got {value!r}')
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if field.type is float and not (number and math.isfinite(value) and value >= 0.0):
                raise RLError(f'A2CConfig.{field.name} must be a finite number >= 0, '
                              f'got {value!r}')
        if self.trace_decay > 1.0:
            raise RLError(f'A2CConfig.trace_decay must be in [0, 1], got {self.trace_decay!r}')
        if self.anchor_average >= 1.0:
            raise RLError(f'A2CConfig.anchor_average must be in [0, 1), got '
                          f'{self.anchor_average!r}')
        if self.exploration_persistence < 1.0:
            raise RLError(f'A2CConfig.exploration_persistence must be >= 1 step, got '
                          f'{self.exploration_persistence!r}')
        if not 0.0 < self.discount <= 1.0:
            raise RLError(f'A2CConfig.discount must be in (0, 1], got {self.discount!r}')
        if self.learning_rate == 0.0 or self.max_grad_norm == 0.0 or self.clip_range == 0.0:
            raise RLError('A2CConfig.learning_rate, max_grad_norm and clip_range must be > 0')

    def to_dict(self) -> dict:
        """Plain-JSON form, for checkpoint provenance."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data) -> 'A2CConfig':
        """Inverse of :meth:`to_dict`; unknown keys raise :class:`RLError`."""
        names = {field.name for field in fields(cls)}
        if not isinstance(data, dict) or not set(data) <= names:
            raise RLError(f'A2C config keys must be among {sorted(names)}, got {data!r}')
        return cls(**data)
