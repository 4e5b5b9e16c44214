"""
On-policy A2C with auxiliary rewards (paper §II), ROS-free and environment-agnostic.

Training in simulation (any vectorised env, see :mod:`macn_nav.rl.trainer` for the protocol)::

    from macn_nav.model import build_policy, ModelConfig
    from macn_nav.rl import A2CConfig, Trainer

    policy = build_policy('ma_ac_ar', ModelConfig(), action_count=5, seed=0)
    trainer = Trainer(vector_env, policy, A2CConfig(), seed=0)
    for step in trainer.train(updates=1000):
        step.update.applied, step.update.total_loss, step.episodes, step.env_steps

Resuming: ``save_training_state(path, policy, trainer.optimizer, trainer.counters, meta)``
then ``state = load_training_state(path)``, ``optimizer = make_optimizer(state.policy, config)``,
``optimizer.load_state_dict(state.optimizer_state)``, ``Trainer(env, state.policy, config,
seed, optimizer)`` and ``trainer.restore_counters(state.counters)``
(:mod:`macn_nav.checkpoint`).

On the robot, where transitions arrive one at a time, fill a rollout yourself and update::

    storage = RolloutStorage(config.rollout_steps, envs=1, beams=100)
    storage.begin(state, scan[None], [episode_start])
    ...  # per step: decision = policy.act(...); storage.append(actions, rewards, next_scans,
    ...  #           dones, {0: final_scan} if done else None)
    stats = a2c_update(policy, optimizer, storage.rollout(), config)   # optimizer: make_optimizer
    if not stats.applied:
        log(stats.skip_reason)        # non-finite loss or gradient: nothing was changed

Returns are ``T``-step (paper: 30, gamma 0.95) with bootstrap and episode cuts
(:func:`n_step_returns`); pseudo-rewards ``r_SP``, ``r_RP`` are added to the environment
reward without gradient for the ``*_ar`` variants. Bad input raises :class:`RLError`.
"""

from macn_nav.rl.config import A2CConfig, RLError
from macn_nav.rl.rollout import n_step_returns, Rollout, RolloutStorage
from macn_nav.rl.trainer import Episode, Trainer, TrainStep
from macn_nav.rl.update import a2c_update, make_optimizer, UpdateStats

__all__ = ['a2c_update', 'A2CConfig', 'Episode', 'make_optimizer', 'n_step_returns', 'RLError',
           'Rollout', 'RolloutStorage', 'Trainer', 'TrainStep', 'UpdateStats']
