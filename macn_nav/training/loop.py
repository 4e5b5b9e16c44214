"""
One seed's training run: the A2C (+AR) loop with its logs, checkpoints and resume.

``--num-envs`` simulated Scarabs collect 30-step rollouts for the update of :mod:`macn_nav.rl`
until the episode (or environment-step) budget is spent. A run directory holds ``episodes.csv``
(:mod:`~macn_nav.training.curves`), TensorBoard scalars (``tensorboard/``), ``last.safetensors``
(written every ``checkpoint_every`` episodes and at the end), ``best.safetensors`` (best rolling
success rate), ``training_state.safetensors`` (weights + optimizer + counters, for a resume;
also written on an interrupt) and ``learning_curve.png``. With ``imitation_episodes`` the run
begins with the imitation phase (the path teacher labels every state) and goes on with the A2C
phase, at ``a2c_phase_learning_rate``.
"""

from dataclasses import dataclass, replace
from pathlib import Path
import subprocess
import sys
import time

from macn_nav.actions import ActionSet
from macn_nav.checkpoint import CheckpointError, CheckpointMeta, load_training_state, \
    save_checkpoint, save_training_state
from macn_nav.model.policy import build_policy, orthogonal_initialise
from macn_nav.params_files import SOURCE_PARAMS_DIR
from macn_nav.rl.trainer import Trainer
from macn_nav.rl.update import make_optimizer, success_annealed
from macn_nav.scan import ScanSpec
from macn_nav.tasks import TASKS, world_options
from macn_nav.training.curves import plot_learning_curves, read_rows, write_rows
from macn_nav.training.env import TrainingEnv
from macn_nav.training.settings import TrainError, TrainSettings
from macn_nav.training.starts import StartCurriculum
import numpy as np
from sim_bridge.env import VectorScarabEnv
from sim_bridge.scripted import PathTeacher
import torch

STATE_FILE = 'training_state.safetensors'


def source_commit() -> str:
    """Return the git commit of the source tree (provenance), or 'unknown' outside git."""
    try:
        result = subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=SOURCE_PARAMS_DIR.parent,
                                capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return 'unknown'
    return result.stdout.strip() if result.returncode == 0 else 'unknown'


@dataclass
class Progress:
    """What a resumed run continues from (kept in the training state)."""

    episodes: int = 0
    """Finished episodes."""

    env_steps: int = 0
    """Environment steps, all envs together."""

    updates: int = 0
    """Applied or skipped A2C updates."""

    sessions: int = 0
    """Training sessions started (1 + resumes)."""

    best_success: float = -1.0
    """Rolling success rate of ``best.safetensors``."""

    best_reward: float = -1e9
    """Rolling reward of ``best.safetensors`` (breaks ties of the success rate)."""

    wall_time: float = 0.0
    """Seconds spent training over all sessions."""

    def counters(self) -> dict:
        """Return the integer fields (checkpoint counters)."""
        return {'episodes': self.episodes, 'env_steps': self.env_steps,
                'updates': self.updates, 'sessions': self.sessions}

    def measures(self) -> dict:
        """Return the real-valued fields (kept in the provenance)."""
        return {'best_success': self.best_success, 'best_reward': self.best_reward,
                'wall_time': self.wall_time}


class TrainingRun:
    """One seed's training run in ``directory``: trainer, logs and checkpoints."""

    def __init__(self, settings: TrainSettings, directory: Path, resume: bool, command: str):
        self.settings, self.directory, self.command = settings, directory, command
        self.commit = source_commit()
        self.action_set, self.scan_spec = ActionSet(), ScanSpec()
        self.progress = Progress()
        if resume:
            policy, optimizer = self._restore()
        else:
            policy = build_policy(settings.variant, settings.model, len(self.action_set),
                                  seed=settings.seed)
            if settings.initialisation == 'orthogonal':
                with torch.random.fork_rng(devices=[]):
                    torch.manual_seed(settings.seed)
                    orthogonal_initialise(policy)
            optimizer = make_optimizer(policy, settings.a2c)
        if not resume and (directory / STATE_FILE).exists():
            raise TrainError(f'{directory} already holds a run; pass --resume to continue it '
                             'or choose another --out')
        simulator = VectorScarabEnv(settings.world, settings.num_envs, self.action_set,
                                    self.scan_spec, randomization=settings.randomization,
                                    random_start=settings.random_start,
                                    max_steps=settings.episode_steps,
                                    world_options=world_options(settings),
                                    collision_reward=settings.collision_reward,
                                    step_reward=settings.step_reward)
        try:
            starts = StartCurriculum.from_settings(simulator.batch.world, settings)
        except TrainError:
            simulator.close()
            raise
        directory.mkdir(parents=True, exist_ok=True)
        self.env = TrainingEnv(simulator, starts,
                               settings.demonstration_fraction if self.imitating else 0.0)
        # A resumed session reseeds the envs past the episodes already played, so it does not
        # replay the first session's starts.
        session_seed = settings.seed + 10_000 * self.progress.sessions
        self.trainer = Trainer(self.env, policy, settings.a2c, seed=session_seed,
                               optimizer=optimizer, expert=self._expert(),
                               demonstrating=lambda: self.env.demonstrating)
        self.recent = []
        self._read_history()
        self._set_learning_rate()
        self.progress.sessions += 1
        self._writer = None

    def _set_learning_rate(self):
        """
        Give the optimizer the learning rate of the current phase and budget.

        ``a2c.learning_rate`` while imitating, then ``a2c_phase_learning_rate`` when set; with
        the ``linear`` schedule scaled by the share of the budget still left, and with
        ``success_annealing_from`` by the failure rate's share above it, once the rolling
        window is full.
        """
        settings = self.settings
        rate = settings.a2c.learning_rate
        if not self.imitating and settings.a2c_phase_learning_rate is not None:
            rate = settings.a2c_phase_learning_rate
        if settings.learning_rate_schedule == 'linear':
            spent = (self.progress.episodes / settings.episodes if settings.episodes is not None
                     else self.progress.env_steps / settings.steps)
            rate *= max(1.0 - spent, 0.0)
        threshold = settings.success_annealing_from
        if threshold is not None and self.window_full:
            rate = success_annealed(rate, self.rolling()[0], threshold)
        for group in self.trainer.optimizer.param_groups:
            group['lr'] = rate

    def _set_reuse(self):
        """Give the trainer one pass per rollout while ``reuse_until_success`` is reached."""
        settings = self.settings
        threshold = settings.reuse_until_success
        reached = threshold is not None and self.window_full and self.rolling()[0] >= threshold
        self.trainer.config = (replace(settings.a2c, epochs=1, minibatches=1) if reached
                               else settings.a2c)

    @property
    def imitating(self) -> bool:
        """Whether the run is still in its imitation episodes."""
        return self.progress.episodes < self.settings.imitation_episodes

    def _expert(self):
        """Return the world's path teacher as ``(B, D) -> (B,)`` while imitation lasts."""
        if not self.imitating:
            return None
        teacher = PathTeacher(TASKS[self.settings.world].teacher_paths, action_set=self.action_set)
        batch = self.env.env.batch

        def label(observations):
            # The teacher reads the true state of each robot the observations came from.
            return np.array([teacher.act(index, batch.poses[index], batch.blocker[index],
                                         batch.steps[index] == 0)
                             for index in range(len(observations))])
        return label

    def _restore(self):
        try:
            state = load_training_state(self.directory / STATE_FILE)
        except CheckpointError as error:
            raise TrainError(f'cannot resume from {self.directory}: {error}') from None
        saved = state.meta.provenance.get('settings', {})
        if saved.get('world') != self.settings.world or \
                saved.get('variant') != self.settings.variant:
            raise TrainError(f'{self.directory} holds a {saved.get("variant")} run on '
                             f'{saved.get("world")}, not {self.settings.variant} on '
                             f'{self.settings.world}')
        optimizer = make_optimizer(state.policy, self.settings.a2c)
        try:
            optimizer.load_state_dict(state.optimizer_state)
            self.progress = Progress(**state.counters, **state.meta.provenance['progress'])
        except (KeyError, TypeError, ValueError) as error:
            raise TrainError(f'cannot resume from {self.directory}: bad training state '
                             f'({error})') from None
        return state.policy, optimizer

    def _read_history(self):
        path = self.directory / 'episodes.csv'
        if not path.exists():
            return
        rows = [row for row in read_rows(path) if int(row['episode']) <= self.progress.episodes]
        self.recent = [(row['outcome'] == 'goal', float(row['reward'])) for row in rows
                       if self._counted(row['route_start'] == '1',
                                        row.get('demonstrated') == '1')][
            -self.settings.rolling_window:]
        # Rows logged after the last saved state are dropped: they will be played again.
        write_rows(path, rows, mode='w')

    @property
    def writer(self):
        """Return the TensorBoard writer, created on first use (its import takes a second)."""
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter
            self._writer = SummaryWriter(str(self.directory / 'tensorboard'),
                                         purge_step=self.progress.episodes + 1)
        return self._writer

    def _counted(self, curriculum_start: bool, demonstrated: bool) -> bool:
        """Whether an episode counts in the rolling figures (see :meth:`rolling`)."""
        return not demonstrated and (not curriculum_start or self.env.starts.every_episode)

    @property
    def window_full(self) -> bool:
        """Whether the rolling window holds ``rolling_window`` counted episodes."""
        return len(self.recent) >= self.settings.rolling_window

    def rolling(self):
        """
        ``(success rate, mean reward)`` over the last ``rolling_window`` episodes.

        Curriculum episodes (route starts, some next to the goal, reversed and free starts;
        the ``route_start`` column of ``episodes.csv``) are left out unless every episode is one,
        and so are the teacher's demonstrations, so the figures measure the policy on the task
        from the world's own starts.
        """
        if not self.recent:
            return 0.0, 0.0
        return (float(np.mean([goal for goal, _ in self.recent])),
                float(np.mean([reward for _, reward in self.recent])))

    def done(self) -> bool:
        """Tell whether the episode or step budget is spent."""
        settings = self.settings
        if settings.episodes is not None:
            return self.progress.episodes >= settings.episodes
        return self.progress.env_steps >= settings.steps

    def step(self):
        """One rollout + update; logs the episodes it finished; returns how many."""
        started = time.monotonic()
        if self.trainer.expert is not None and not self.imitating:
            self.trainer.expert = None
            self.env.demonstration_fraction = 0.0
        self._set_learning_rate()
        self._set_reuse()
        result = self.trainer.step()
        self.progress.env_steps += self.settings.a2c.rollout_steps * self.settings.num_envs
        self.progress.updates += 1
        rows = []
        for episode in result.episodes:
            ended = self.env.outcomes.pop(0)
            if ended.env != episode.env:
                raise TrainError(f'episode bookkeeping out of step: env {ended.env} vs '
                                 f'{episode.env}')
            self.progress.episodes += 1
            if self._counted(ended.curriculum_start, ended.demonstrated):
                self.recent = (self.recent + [(ended.outcome == 'goal', episode.total_reward)])[
                    -self.settings.rolling_window:]
            success, reward = self.rolling()
            rows.append({'episode': self.progress.episodes, 'env_steps': self.progress.env_steps,
                         'env': ended.env, 'route_start': int(ended.curriculum_start),
                         'demonstrated': int(ended.demonstrated), 'outcome': ended.outcome,
                         'reward': episode.total_reward,
                         'length': episode.length, 'rolling_success': round(success, 4),
                         'rolling_reward': round(reward, 3),
                         'wall_time': round(self.progress.wall_time, 2),
                         'blocker': int(ended.blocker), 'end_x': round(ended.end_x, 3),
                         'end_y': round(ended.end_y, 3)})
            self.writer.add_scalar('episode/reward', episode.total_reward, self.progress.episodes)
            self.writer.add_scalar('episode/length', episode.length, self.progress.episodes)
            self.writer.add_scalar('episode/rolling_success', success, self.progress.episodes)
            self._checkpoints(success, reward)
        write_rows(self.directory / 'episodes.csv', rows)
        stats = result.update
        for name in ('total_loss', 'policy_loss', 'value_loss', 'entropy', 'grad_norm',
                     'state_prediction_loss', 'reward_prediction_loss',
                     'action_prediction_loss', 'imitation_loss', 'expert_agreement',
                     'reuse_steps', 'anchor_kl'):
            value = getattr(stats, name)
            if value is not None:
                self.writer.add_scalar(f'update/{name}', value, self.progress.env_steps)
        self.writer.add_scalar('update/learning_rate',
                               self.trainer.optimizer.param_groups[0]['lr'],
                               self.progress.env_steps)
        self.progress.wall_time += time.monotonic() - started
        return len(rows)

    def _checkpoints(self, success, reward):
        progress, settings = self.progress, self.settings
        if self.window_full and (success, reward) > (progress.best_success, progress.best_reward):
            progress.best_success, progress.best_reward = success, reward
            self.save_weights('best.safetensors')
        if progress.episodes % settings.checkpoint_every == 0:
            self.save_weights('last.safetensors')
            self.save_state()

    def provenance(self) -> dict:
        """Where the weights came from (checkpoint metadata)."""
        success, reward = self.rolling()
        settings = self.settings
        return {'version': f'{settings.world}-{settings.variant}-seed{settings.seed}-'
                           f'ep{self.progress.episodes}',
                'command': self.command, 'seed': self.settings.seed,
                'commit': self.commit, 'episodes': self.progress.episodes,
                'env_steps': self.progress.env_steps, 'rolling_success': success,
                'rolling_reward': reward, 'settings': self.settings.to_dict()}

    def save_weights(self, name: str):
        """Write the policy as a deployable checkpoint ``DIR/name``."""
        save_checkpoint(self.directory / name, self.trainer.policy,
                        CheckpointMeta(self.action_set, self.scan_spec, self.provenance()))

    def save_state(self):
        """Write everything a resume needs."""
        provenance = dict(self.provenance(), progress=self.progress.measures())
        save_training_state(self.directory / STATE_FILE, self.trainer.policy,
                            self.trainer.optimizer, self.progress.counters(),
                            CheckpointMeta(self.action_set, self.scan_spec, provenance))

    def finish(self):
        """Write the final checkpoints, flush the logs and draw the learning curve."""
        self.save_weights('last.safetensors')
        self.save_state()
        if self._writer is not None:
            self._writer.close()
        self.env.close()
        plot_learning_curves([self.directory / 'episodes.csv'],
                             self.directory / 'learning_curve.png',
                             f'{self.settings.variant} on {self.settings.world}')


def open_run(settings: TrainSettings, directory: Path, resume: bool = False,
             command: str = '') -> TrainingRun:
    """Seed torch's global generator from ``settings.seed`` and open the run, as ``train`` does."""
    torch.manual_seed(settings.seed)
    return TrainingRun(settings, directory, resume, command)


def train(settings: TrainSettings, directory: Path, resume: bool = False, command: str = '',
          progress_bar: bool = True) -> TrainingRun:
    """Train one seed into ``directory``; Ctrl-C saves a resumable state and re-raises."""
    from tqdm import tqdm

    run = open_run(settings, directory, resume, command)
    total = settings.episodes if settings.episodes is not None else settings.steps
    bar = tqdm(total=total, initial=min(total, run.progress.episodes if settings.episodes
                                        else run.progress.env_steps),
               unit='ep' if settings.episodes else 'step', disable=not progress_bar,
               desc=f'{settings.variant} {settings.world} seed {settings.seed}')
    try:
        while not run.done():
            finished = run.step()
            success, reward = run.rolling()
            bar.update(finished if settings.episodes else
                       settings.a2c.rollout_steps * settings.num_envs)
            bar.set_postfix(success=f'{success:.2f}', reward=f'{reward:.0f}',
                            refresh=False)
    except KeyboardInterrupt:
        bar.close()
        run.save_weights('last.safetensors')
        run.save_state()
        run.env.close()
        print(f'interrupted: resumable state saved in {directory}; continue with --resume',
              file=sys.stderr)
        raise
    bar.close()
    run.finish()
    return run
