"""
macn_train: train a MACN policy in the pybullet simulator (paper §V).

One run per seed: ``--num-envs`` simulated Scarabs collect 30-step rollouts for the A2C (+AR)
update of :mod:`macn_nav.rl` until ``--episodes`` episodes (or ``--steps`` environment steps)
are done. A run directory holds ``episodes.csv`` (one row per finished episode),
TensorBoard scalars (``tensorboard/``), ``last.safetensors`` (written every
``checkpoint_every`` episodes and at the end), ``best.safetensors`` (best rolling success rate),
``training_state.safetensors`` (weights + optimizer + counters, for ``--resume``; also written on
Ctrl-C or SIGTERM)
and ``learning_curve.png``. With several seeds each run goes to ``DIR/seed_<s>`` and DIR gets
the mean +- std learning curve across them, like the paper's figure.

Settings come from a YAML preset (``--config``, default ``params/train_<world>.yaml``) whose
keys are the fields of :class:`TrainSettings`; command-line flags override it. A map world
(``--world map:<yaml>``) takes its task from ``--start`` and ``--goal`` (or the preset's
``start`` / ``goal`` keys, or the map YAML's), starts every episode there, and an impossible
task is refused before anything is written.
"""

import argparse
import csv
from dataclasses import asdict, dataclass, field, fields, replace
import json
import math
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import List, Optional, Tuple

from macn_nav.actions import ActionSet
from macn_nav.checkpoint import CheckpointError, CheckpointMeta, load_training_state, \
    save_checkpoint, save_training_state
from macn_nav.cli import add_world_arguments, params_dirs, SOURCE_PARAMS_DIR, world_options
from macn_nav.model.config import ModelConfig, ModelError, Variant
from macn_nav.model.policy import build_policy
from macn_nav.rl.config import A2CConfig, RLError
from macn_nav.rl.trainer import Trainer
from macn_nav.rl.update import make_optimizer
from macn_nav.scan import ScanSpec
import numpy as np
from sim_bridge.env import VectorScarabEnv
from sim_bridge.geometry import SimError
from sim_bridge.scripted import PathTeacher, TEACHER_PATHS
from sim_bridge.worlds import get_world
import torch
import yaml

CSV_FIELDS = ('episode', 'env_steps', 'env', 'route_start', 'demonstrated', 'outcome', 'reward',
              'length', 'rolling_success', 'rolling_reward', 'wall_time')
STATE_FILE = 'training_state.safetensors'


class TrainError(ValueError):
    """A training request that cannot be run (bad preset, flag, run directory or resume)."""


@dataclass(frozen=True)
class TrainSettings:
    """One training run; the YAML presets in ``params/train_<world>.yaml`` hold these keys."""

    world: str = 'circuit'
    """World name (:func:`sim_bridge.worlds.get_world`)."""

    start: Optional[Tuple[float, float, float]] = None
    """Map worlds: the start pose ``[x, y, yaw]``; None: the map YAML's ``start``."""

    goal: Optional[Tuple[float, float, float]] = None
    """Map worlds: the goal disc ``[x, y, radius]``; None: the map YAML's ``goal``."""

    variant: str = Variant.MA_AC_AR.value
    """``ac``, ``ac_ar``, ``ma_ac`` or ``ma_ac_ar`` (paper: AC, AC+AR, MA+AC, MA+AC+AR)."""

    episodes: Optional[int] = 4000
    """Stop after this many finished episodes (paper Table I: 4,000); None: use ``steps``."""

    steps: Optional[int] = None
    """Stop after this many environment steps (all envs together); None: use ``episodes``."""

    num_envs: int = 16
    """``B``, simulated robots stepped together (parallel actor-critic)."""

    seed: int = 0
    """Seeds the weights, the action sampling and env ``i`` with ``seed + i``."""

    random_start: bool = True
    """Draw each start pose from the world's start region instead of its fixed start."""

    randomization: str = 'nominal'
    """Simulator randomisation preset (``nominal``, ``reality_gap``, ...)."""

    episode_steps: int = 500
    """Step cap of an episode (paper §V: 500); smaller only for smoke tests."""

    route_start_fraction: float = 0.0
    """Share of episodes that start at a uniformly drawn point of the world's ``route`` (its
    centre line from start to goal), heading along it: episodes near the goal let the goal
    reward be found and its value spread back (a start curriculum; 0 disables it)."""

    imitation_episodes: int = 0
    """Episodes at the start of the run in which a privileged teacher
    (:class:`sim_bridge.scripted.PathTeacher`: pure pursuit on the world's teacher path, from
    the true pose) labels every state the policy visits with its action, for the imitation
    term of weight ``a2c.imitation_weight`` (DAgger); afterwards training is A2C (+AR) alone.
    0: no teacher (the paper's setting)."""

    demonstration_fraction: float = 0.0
    """Share of the imitation episodes that the teacher drives itself (DAgger's mixture
    ``beta``; the policy is labelled and trained on them all the same): they show the policy
    the far side of a detour that its own early mistakes never reach. Not counted in the
    rolling success rate."""

    fine_tune_learning_rate: Optional[float] = None
    """Adam step size once the imitation episodes are over (the paper's 1e-4 is gentler on a
    warm-started policy than a fast imitation rate); None keeps ``a2c.learning_rate``."""

    checkpoint_every: int = 500
    """Write ``last.safetensors`` and the training state every this many episodes."""

    rolling_window: int = 100
    """Episodes in the rolling success rate / reward (progress bar, CSV, best checkpoint)."""

    a2c: A2CConfig = field(default_factory=A2CConfig)
    """Update hyper-parameters (paper §V.A: lr 1e-4, 30-step returns, gamma 0.95, ...)."""

    model: ModelConfig = field(default_factory=ModelConfig)
    """Model sizes (paper §V.A: 100 beams as 10 x 10, DNC 64 x 8)."""

    def __post_init__(self):
        Variant.parse(self.variant)
        if (self.episodes is None) == (self.steps is None):
            raise TrainError('give exactly one of episodes and steps')
        for name in ('episodes', 'steps', 'num_envs', 'episode_steps', 'checkpoint_every',
                     'rolling_window'):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                      or value < 1):
                raise TrainError(f'{name} must be a positive integer, got {value!r}')
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise TrainError(f'seed must be an integer >= 0, got {self.seed!r}')
        if isinstance(self.imitation_episodes, bool) or \
                not isinstance(self.imitation_episodes, int) or self.imitation_episodes < 0:
            raise TrainError('imitation_episodes must be an integer >= 0, got '
                             f'{self.imitation_episodes!r}')
        if self.imitation_episodes and self.world not in TEACHER_PATHS:
            raise TrainError(f'world {self.world} has no teacher path for imitation_episodes')
        rate = self.fine_tune_learning_rate
        if rate is not None and (isinstance(rate, bool) or not isinstance(rate, (int, float))
                                 or not 0.0 < rate < math.inf):
            raise TrainError(f'fine_tune_learning_rate must be a number > 0, got {rate!r}')
        for name in ('route_start_fraction', 'demonstration_fraction'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                    not 0.0 <= value <= 1.0:
                raise TrainError(f'{name} must be in [0, 1], got {value!r}')

    def to_dict(self) -> dict:
        """Plain-JSON form (training provenance in the checkpoints)."""
        data = asdict(self)
        data['a2c'], data['model'] = self.a2c.to_dict(), self.model.to_dict()
        return data

    @classmethod
    def from_dict(cls, data: dict) -> 'TrainSettings':
        """Build settings from a preset's mapping; unknown keys raise :class:`TrainError`."""
        names = {item.name for item in fields(cls)}
        if not isinstance(data, dict) or not set(data) <= names:
            raise TrainError(f'preset keys must be among {sorted(names)}, got {data!r}')
        data = dict(data)
        data['a2c'] = A2CConfig.from_dict(data.get('a2c', {}))
        data['model'] = ModelConfig.from_dict({**ModelConfig().to_dict(),
                                               **data.get('model', {})})
        return cls(**data)


def load_preset(path) -> TrainSettings:
    """Read a YAML preset; any problem is a :class:`TrainError` naming the file."""
    try:
        data = yaml.safe_load(Path(path).read_text())
        return TrainSettings.from_dict(data if data is not None else {})
    except OSError as error:
        raise TrainError(f'cannot read config {path}: {error.strerror}') from None
    except yaml.YAMLError as error:
        raise TrainError(f'config {path} is not valid YAML: {error}') from None
    except (TypeError, ModelError, RLError, TrainError) as error:
        raise TrainError(f'config {path}: {error}') from None


def default_preset(world: str) -> Optional[Path]:
    """``params/train_<world>.yaml`` from the source tree or the installed share directory."""
    candidates = (folder / f'train_{world}.yaml' for folder in params_dirs())
    return next((path for path in candidates if path.is_file()), None)


def source_commit() -> str:
    """Return the git commit of the source tree (provenance), or 'unknown' outside git."""
    try:
        result = subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=SOURCE_PARAMS_DIR.parent,
                                capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return 'unknown'
    return result.stdout.strip() if result.returncode == 0 else 'unknown'


class RouteStarts:
    """Start poses drawn uniformly along a polyline route, heading along it (with jitter)."""

    def __init__(self, route, goal_margin: float, heading_jitter: float = 0.2):
        points = np.asarray(route, dtype=np.float64)
        if points.ndim != 2 or points.shape[0] < 2 or points.shape[1] != 2:
            raise TrainError(f'a route needs at least two (x, y) points, got {route!r}')
        self.points, self.segments = points, np.diff(points, axis=0)
        self.ends = np.cumsum(np.hypot(self.segments[:, 0], self.segments[:, 1]))
        self.usable = self.ends[-1] - goal_margin
        if self.usable <= 0.0:
            raise TrainError('the route is shorter than its goal margin')
        self.heading_jitter = heading_jitter

    def sample(self, rng) -> tuple:
        """``(x, y, yaw)`` with ``rng`` a numpy generator."""
        along = rng.uniform(0.0, self.usable)
        segment = min(int(np.searchsorted(self.ends, along)), len(self.segments) - 1)
        begin = self.ends[segment] - np.hypot(*self.segments[segment])
        fraction = (along - begin) / np.hypot(*self.segments[segment])
        x, y = self.points[segment] + fraction * self.segments[segment]
        heading = math.atan2(self.segments[segment][1], self.segments[segment][0])
        return float(x), float(y), heading + rng.uniform(-1.0, 1.0) * self.heading_jitter


class TrainingEnv:
    """
    :class:`VectorScarabEnv` in the form :class:`~macn_nav.rl.trainer.Trainer` expects.

    The trainer wants ``info['final_obs']`` (rows per env, masked by ``info['_final_obs']``);
    the simulator gives a list of per-env dicts with ``final_observation``. The outcome of each
    ended episode ('goal', 'collision', 'timeout') is queued in env order, the order in which
    the trainer reports the episodes, with whether it began at a route start and whether the
    teacher drove it. With ``route_starts``, a ``route_fraction`` share of the episodes start at
    a route point; a ``demonstration_fraction`` share is marked ``demonstrating`` (both drawn
    from ``seed``).
    """

    metadata = {'autoreset_mode': 'same-step'}

    def __init__(self, env: VectorScarabEnv, route_starts: Optional[RouteStarts] = None,
                 route_fraction: float = 0.0, demonstration_fraction: float = 0.0):
        self.env = env
        self.num_envs = env.num_envs
        self.outcomes: List[tuple] = []
        self.route_starts, self.route_fraction = route_starts, route_fraction
        self.demonstration_fraction = demonstration_fraction
        self.rng = np.random.default_rng(0)
        self.route_started = np.zeros(self.num_envs, dtype=bool)
        self.demonstrating = np.zeros(self.num_envs, dtype=bool)

    def _begin_episode(self, observations, index):
        self.route_started[index] = (self.route_starts is not None
                                     and self.rng.random() < self.route_fraction)
        if self.route_started[index]:
            pose = self.route_starts.sample(self.rng)
            observations[index] = self.env.batch.reset_one(index, {'start': pose})[0]
        self.demonstrating[index] = (self.demonstration_fraction > 0.0
                                     and self.rng.random() < self.demonstration_fraction)

    def reset(self, seed=None):
        """Reset every env (env ``i`` seeded with ``seed + i``); returns observations."""
        self.rng = np.random.default_rng(seed)
        observations = self.env.reset(seed=seed)[0]
        for index in range(self.num_envs):
            self._begin_episode(observations, index)
        return observations

    def step(self, actions):
        """Step all envs; ``info`` is the trainer's dict form."""
        observations, rewards, terminated, truncated, infos = self.env.step(np.asarray(actions))
        finals = [info.get('final_observation') for info in infos]
        for index, info in enumerate(infos):
            if info['outcome'] is not None:
                self.outcomes.append((index, info['outcome'], bool(self.route_started[index]),
                                      bool(self.demonstrating[index])))
                self._begin_episode(observations, index)
        return observations, rewards, terminated, truncated, {
            'final_obs': finals, '_final_obs': np.array([row is not None for row in finals])}

    def close(self):
        """Release the simulator."""
        self.env.close()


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


class Run:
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
            optimizer = make_optimizer(policy, settings.a2c)
        if not resume and (directory / STATE_FILE).exists():
            raise TrainError(f'{directory} already holds a run; pass --resume to continue it '
                             'or choose another --out')
        directory.mkdir(parents=True, exist_ok=True)
        simulator = VectorScarabEnv(settings.world, settings.num_envs, self.action_set,
                                    self.scan_spec, randomization=settings.randomization,
                                    random_start=settings.random_start,
                                    max_steps=settings.episode_steps,
                                    world_options=world_options(settings))
        route = None
        if settings.route_start_fraction > 0.0:
            world = simulator.batch.world
            if not world.route:
                raise TrainError(f'world {world.name} has no route for route starts')
            route = RouteStarts(world.route, goal_margin=getattr(world.goal, 'radius', 0.5) + 0.3)
        self.env = TrainingEnv(simulator, route, settings.route_start_fraction,
                               settings.demonstration_fraction if self.imitating else 0.0)
        # A resumed session reseeds the envs past the episodes already played, so it does not
        # replay the first session's starts.
        session_seed = settings.seed + 10_000 * self.progress.sessions
        self.trainer = Trainer(self.env, policy, settings.a2c, seed=session_seed,
                               optimizer=optimizer, expert=self._expert(),
                               demonstrating=lambda: self.env.demonstrating)
        if not self.imitating:
            self._fine_tune()
        self.progress.sessions += 1
        self.recent = []
        self._read_history()
        self._writer = None

    def _fine_tune(self):
        """Switch the optimizer to ``fine_tune_learning_rate`` (after the imitation episodes)."""
        if self.settings.fine_tune_learning_rate is not None:
            for group in self.trainer.optimizer.param_groups:
                group['lr'] = self.settings.fine_tune_learning_rate

    @property
    def imitating(self) -> bool:
        """Whether the run is still in its imitation episodes."""
        return self.progress.episodes < self.settings.imitation_episodes

    def _expert(self):
        """Return the world's path teacher as ``(B, D) -> (B,)`` while imitation lasts."""
        if not self.imitating:
            return None
        teacher = PathTeacher(TEACHER_PATHS[self.settings.world], action_set=self.action_set)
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
        with path.open(newline='') as handle:
            rows = [row for row in csv.DictReader(handle)
                    if int(row['episode']) <= self.progress.episodes]
        self.recent = [(row['outcome'] == 'goal', float(row['reward'])) for row in rows
                       if self._counted(row['route_start'] == '1',
                                        row.get('demonstrated') == '1')][
            -self.settings.rolling_window:]
        # Rows logged after the last saved state are dropped: they will be played again.
        self._write_rows(rows, mode='w')

    def _write_rows(self, rows, mode='a'):
        path = self.directory / 'episodes.csv'
        header = mode == 'w' or not path.exists()
        with path.open(mode, newline='') as handle:
            writer = csv.DictWriter(handle, CSV_FIELDS)
            if header:
                writer.writeheader()
            writer.writerows(rows)

    @property
    def writer(self):
        """Return the TensorBoard writer, created on first use (its import takes a second)."""
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter
            self._writer = SummaryWriter(str(self.directory / 'tensorboard'),
                                         purge_step=self.progress.episodes + 1)
        return self._writer

    def _counted(self, route_start: bool, demonstrated: bool) -> bool:
        """Whether an episode counts in the rolling figures (see :meth:`rolling`)."""
        return not demonstrated and (not route_start or self.settings.route_start_fraction >= 1.0)

    def rolling(self):
        """
        ``(success rate, mean reward)`` over the last ``rolling_window`` episodes.

        Route-start episodes (easier: some begin next to the goal) are left out unless every
        episode is one, and so are the teacher's demonstrations, so the figures measure the
        policy on the task from the world's own starts.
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
            self._fine_tune()
        result = self.trainer.step()
        self.progress.env_steps += self.settings.a2c.rollout_steps * self.settings.num_envs
        self.progress.updates += 1
        rows = []
        for episode in result.episodes:
            env, outcome, route_start, demonstrated = self.env.outcomes.pop(0)
            if env != episode.env:
                raise TrainError(f'episode bookkeeping out of step: env {env} vs {episode.env}')
            self.progress.episodes += 1
            if self._counted(route_start, demonstrated):
                self.recent = (self.recent + [(outcome == 'goal', episode.total_reward)])[
                    -self.settings.rolling_window:]
            success, reward = self.rolling()
            rows.append({'episode': self.progress.episodes, 'env_steps': self.progress.env_steps,
                         'env': env, 'route_start': int(route_start),
                         'demonstrated': int(demonstrated), 'outcome': outcome,
                         'reward': episode.total_reward,
                         'length': episode.length, 'rolling_success': round(success, 4),
                         'rolling_reward': round(reward, 3),
                         'wall_time': round(self.progress.wall_time, 2)})
            self.writer.add_scalar('episode/reward', episode.total_reward, self.progress.episodes)
            self.writer.add_scalar('episode/length', episode.length, self.progress.episodes)
            self.writer.add_scalar('episode/rolling_success', success, self.progress.episodes)
            self._checkpoints(success, reward)
        self._write_rows(rows)
        stats = result.update
        for name in ('total_loss', 'policy_loss', 'value_loss', 'entropy', 'grad_norm',
                     'state_prediction_loss', 'reward_prediction_loss',
                     'action_prediction_loss', 'imitation_loss', 'expert_agreement'):
            value = getattr(stats, name)
            if value is not None:
                self.writer.add_scalar(f'update/{name}', value, self.progress.env_steps)
        self.progress.wall_time += time.monotonic() - started
        return len(rows)

    def _checkpoints(self, success, reward):
        progress, settings = self.progress, self.settings
        warm = len(self.recent) >= settings.rolling_window
        if warm and (success, reward) > (progress.best_success, progress.best_reward):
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
        """Write everything ``--resume`` needs."""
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


def read_curve(path, column: str = 'rolling_success'):
    """``(episode numbers, values of column)`` from an ``episodes.csv``."""
    with Path(path).open(newline='') as handle:
        rows = list(csv.DictReader(handle))
    return (np.array([int(row['episode']) for row in rows]),
            np.array([float(row[column]) for row in rows]))


def plot_learning_curves(csv_paths, png_path, title: str, labels=None):
    """
    Plot rolling success rate and reward against episodes, mean +- std across the runs.

    ``csv_paths`` may be one list per curve (``labels`` names them) or the runs of one curve.
    """
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    groups = csv_paths if labels is not None else [csv_paths]
    figure, axes = pyplot.subplots(1, 2, figsize=(10, 3.6))
    for index, group in enumerate(groups):
        for axis, column, name in ((axes[0], 'rolling_success', 'success rate'),
                                   (axes[1], 'rolling_reward', 'reward')):
            curves = [read_curve(path, column) for path in group]
            length = min(len(episodes) for episodes, _ in curves)
            if length == 0:
                continue
            values = np.stack([curve[:length] for _, curve in curves])
            mean, std = values.mean(axis=0), values.std(axis=0)
            episodes = curves[0][0][:length]
            label = labels[index] if labels is not None else f'{len(group)} run(s)'
            axis.plot(episodes, mean, label=label)
            axis.fill_between(episodes, mean - std, mean + std, alpha=0.25)
            axis.set_xlabel('episode')
            axis.set_ylabel(f'rolling {name}')
    axes[0].set_ylim(-0.02, 1.02)
    axes[0].legend(loc='upper left', fontsize='small')
    figure.suptitle(title)
    figure.tight_layout()
    Path(png_path).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(png_path, dpi=80)
    pyplot.close(figure)


def train(settings: TrainSettings, directory: Path, resume: bool = False, command: str = '',
          progress_bar: bool = True) -> Run:
    """Train one seed into ``directory``; Ctrl-C saves a resumable state and re-raises."""
    from tqdm import tqdm

    torch.manual_seed(settings.seed)
    run = Run(settings, directory, resume, command)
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


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of ``macn_train``."""
    parser = argparse.ArgumentParser(prog='macn_train', description=__doc__.split('\n')[1])
    add_world_arguments(parser)
    parser.add_argument('--variant', help='ac, ac_ar, ma_ac, ma_ac_ar (default: the preset)')
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument('--episodes', type=int, help='episode budget (default: the preset)')
    budget.add_argument('--steps', type=int, help='environment-step budget instead')
    parser.add_argument('--num-envs', type=int, help='parallel simulated robots')
    parser.add_argument('--seed', type=int, nargs='+', help='one run per seed')
    parser.add_argument('--out', type=Path, required=True, help='run directory')
    parser.add_argument('--resume', action='store_true', help='continue the run(s) in --out')
    parser.add_argument('--config', type=Path,
                        help='YAML preset (default: params/train_<world>.yaml)')
    parser.add_argument('--threads', type=int, default=1,
                        help='torch CPU threads (1: small batches run fastest single-threaded)')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    parser.add_argument('--json', action='store_true',
                        help="print the runs' final figures as one JSON object, the only line on "
                        'stdout')
    return parser


def settings_from_args(args) -> TrainSettings:
    """
    Preset (``--config`` or the world's) overridden by the flags that were given.

    The world is built once here, so that an unknown world or an impossible map task fails
    before anything is written; a world without a start region (a map) disables random starts.
    """
    preset = args.config if args.config is not None else default_preset(args.world)
    settings = load_preset(preset) if preset is not None else TrainSettings()
    overrides = {'world': args.world, **world_options(args)}
    if args.variant is not None:
        overrides['variant'] = Variant.parse(args.variant).value
    if args.episodes is not None:
        overrides.update(episodes=args.episodes, steps=None)
    if args.steps is not None:
        overrides.update(steps=args.steps, episodes=None)
    if args.num_envs is not None:
        overrides['num_envs'] = args.num_envs
    settings = replace(settings, **overrides)
    if get_world(settings.world, **world_options(settings)).start_region is None:
        settings = replace(settings, random_start=False)
    return settings


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of the ``macn_train`` console script."""
    args = build_parser().parse_args(argv)
    command = 'macn_train ' + ' '.join(sys.argv[1:] if argv is None else argv)
    # SIGTERM (a job scheduler, `kill`) stops like Ctrl-C: with a resumable state saved.
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        if args.threads < 1:
            raise TrainError(f'--threads must be >= 1, got {args.threads}')
        torch.set_num_threads(args.threads)
        settings = settings_from_args(args)
        seeds = args.seed if args.seed is not None else [settings.seed]
        runs = []
        for seed in seeds:
            directory = args.out if len(seeds) == 1 else args.out / f'seed_{seed}'
            runs.append(train(replace(settings, seed=seed), directory, args.resume, command,
                              progress_bar=not args.no_progress))
        if len(runs) > 1:
            plot_learning_curves([run.directory / 'episodes.csv' for run in runs],
                                 args.out / 'learning_curve.png',
                                 f'{settings.variant} on {settings.world}, seeds {seeds}')
    except KeyboardInterrupt:
        return 130
    except (TrainError, CheckpointError, ModelError, RLError, SimError) as error:
        print(f'macn_train: {error}', file=sys.stderr)
        return 2
    finally:
        signal.signal(signal.SIGTERM, previous)
    results = [{'seed': run.settings.seed, 'directory': str(run.directory),
                'episodes': run.progress.episodes, 'env_steps': run.progress.env_steps,
                'rolling_success': success, 'rolling_reward': reward}
               for run in runs for success, reward in [run.rolling()]]
    if args.json:
        print(json.dumps({'world': settings.world, 'variant': settings.variant,
                          'runs': results}))
        return 0
    for result in results:
        print(f'{result["directory"]}: {result["episodes"]} episodes, {result["env_steps"]} '
              f'steps, rolling success {result["rolling_success"]:.2f}, reward '
              f'{result["rolling_reward"]:.1f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
