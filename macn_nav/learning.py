"""
Online fine-tuning on the robot (paper §V, real-robot experiment), without rclpy.

``learner_node`` feeds three streams into this core and publishes what it returns:

* :class:`TransitionAssembler` pairs every :class:`~macn_nav.events.Decision` with the model
  input of the exact scan it was computed from (looked up by the scan's header stamp), keeps
  one episode per policy episode, in step order, and closes it with the goal checker's end
  event into an :class:`EpisodeData` with the paper's rewards (:func:`episode_rewards`). An
  episode with a gap (a missing scan or step), mixed weights versions or a version the learner
  did not publish is never trained on; its outcome still counts for the gate when its version
  is known.
* :class:`FineTuner` learns from finished episodes: T-step rollouts (paper: 30-step returns),
  the same guarded :func:`~macn_nav.rl.update.a2c_update` as simulation training (A2C +
  auxiliary rewards, gradient clipping, non-finite loss or gradient -> skipped), and an
  evaluation gate (:class:`Gate`) that rolls back to the last good weights when the new ones
  do worse. Every episode is driven by one weights version (the policy swaps at episode
  starts); an update re-evaluates the episode's scans under the weights being trained
  (``unroll`` recomputes logits, values and the recurrent state), so data of an older version
  of this learner's lineage is re-evaluated, and data of any other version is dropped.
* :func:`learn_from_bag` feeds a recorded run (MCAP bag of ``/scan``, decisions and events)
  through the same assembler into a :class:`FineTuner`: learning offline from robot time
  already spent; from the live learner's starting weights it reproduces the live run's weights
  bit for bit when the live learner received every recorded scan and decision (one thread,
  same episodes in the same order).
* :class:`LearnerStore` persists everything a restarted learner needs, atomically: weights,
  Adam state, counters and the gate (one training-state file), finished episodes not learned
  from yet, each published checkpoint, the best (last good) weights and an audit log.
"""

from collections import OrderedDict
from dataclasses import asdict, dataclass, field
import json
import math
import os
from pathlib import Path
import tempfile
import threading
from typing import Dict, List, NamedTuple, Optional, Tuple

from macn_nav.checkpoint import (CheckpointError, CheckpointMeta, load_checkpoint,
                                 load_training_state, save_checkpoint, save_training_state)
from macn_nav.control import weights_version
from macn_nav.events import (Decision, DECISION_TOPIC, EPISODE_TOPIC, EpisodeEvent,
                             PayloadError, Stamp)
from macn_nav.model.policy import detach_state
from macn_nav.rl.config import A2CConfig
from macn_nav.rl.rollout import Rollout
from macn_nav.rl.update import a2c_update, make_optimizer, UpdateStats
from macn_nav.scan import ACCEPT_EVERY_SCAN, laserscan_fields, scan_to_input, ScanError
import numpy as np
import torch


class LearningError(ValueError):
    """A learner configuration or saved learner state that cannot be used."""


@dataclass(frozen=True)
class LearnerConfig:
    """Rewards, update and gate settings of the on-robot learner."""

    a2c: A2CConfig = A2CConfig(discount=0.99, reward_scale=0.01)
    """
    The update's hyper-parameters (``T`` = 30-step returns, gamma, alpha, beta, lambdas).

    gamma 0.99 and rewards x 0.01, as the shipped weights were trained (``params/train_*``):
    fine-tuning their critic on another reward scale starts with large, harmful steps.
    """

    step_reward: float = 1.0
    """``r_t`` of a step that ends without collision (paper: +1 for staying alive)."""

    goal_reward: float = 500.0
    """Added to ``r_t`` on the step that reaches the goal (paper: 500 circuit, 1000 circuit2)."""

    collision_reward: float = 0.0
    """``r_t`` of the step that collides (it ends the episode, like in simulation)."""

    gate_episodes: int = 5
    """``K``: episodes of new weights compared with ``K`` of the last good weights."""

    gate_return_margin: float = 0.2
    """Rollback when the new mean return is below the good one by this fraction of its size."""

    gate_success_margin: float = 0.2
    """Rollback when the new success rate is below the good one by more than this."""

    def __post_init__(self):
        for name in ('step_reward', 'goal_reward', 'collision_reward'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise LearningError(f'LearnerConfig.{name} must be a number, got {value!r}')
        if (isinstance(self.gate_episodes, bool) or not isinstance(self.gate_episodes, int)
                or self.gate_episodes < 1):
            raise LearningError(f'LearnerConfig.gate_episodes must be an integer >= 1, got '
                                f'{self.gate_episodes!r}')
        for name in ('gate_return_margin', 'gate_success_margin'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise LearningError(f'LearnerConfig.{name} must be a finite number >= 0, '
                                    f'got {value!r}')


def episode_rewards(length: int, outcome: str, config: LearnerConfig) -> np.ndarray:
    """
    Environment rewards ``r_t`` of an episode of ``length`` steps, float32 ``(length,)``.

    As in simulation (``sim_bridge.episodes``): ``step_reward`` for every step that ends alive,
    plus ``goal_reward`` on the last step when the outcome is ``goal``; the colliding step gets
    ``collision_reward``. Non-finite settings give non-finite rewards, which the update skips.
    """
    if outcome not in ('goal', 'collision', 'timeout'):
        raise LearningError(f'unknown episode outcome {outcome!r}')
    rewards = np.full(length, config.step_reward, dtype=np.float32)
    if length:
        if outcome == 'goal':
            rewards[-1] += np.float32(config.goal_reward)
        elif outcome == 'collision':
            rewards[-1] = config.collision_reward
    return rewards


class EpisodeData(NamedTuple):
    """One finished episode as the policy lived it (``L`` decisions, ``D`` beams)."""

    version: str
    """Weights version that chose every action ('' when no decision was seen)."""

    outcome: str
    """End event: goal, collision or timeout."""

    scans: np.ndarray
    """Model inputs ``s_0 .. s_{L-1}`` the actions were computed from, float32 ``(L, D)``."""

    final_scan: Optional[np.ndarray]
    """``s_L``, the first scan after the last decision (float32 ``(D,)``), or None."""

    actions: np.ndarray
    """``a_t``, int64 ``(L,)``."""

    stamps: np.ndarray
    """Header stamps ``(sec, nanosec)`` of the scans of ``scans``, int64 ``(L, 2)``."""

    rewards: np.ndarray
    """``r_t`` from :func:`episode_rewards`, float32 ``(L,)``."""

    problem: Optional[str]
    """None when the episode can be trained on; else why not (it may still count for the gate)."""

    @property
    def total_reward(self) -> float:
        """Sum of ``r_t`` (the paper's episode reward, no pseudo-rewards)."""
        return float(self.rewards.sum(dtype=np.float64))

    @property
    def success(self) -> bool:
        """Whether the goal was reached."""
        return self.outcome == 'goal'


def _nanoseconds(stamp: Stamp) -> int:
    return stamp[0] * 10 ** 9 + stamp[1]


class _OpenEpisode:
    """Decisions of one policy episode, waiting for their scans and for the end event."""

    def __init__(self, decision: Decision):
        self.policy_episode = decision.episode
        self.version = decision.weights_version
        self.greedy = False
        self.decisions: List[Decision] = []
        self.inputs: List[Optional[np.ndarray]] = []
        self.unresolved: Dict[Stamp, List[int]] = {}
        """Steps whose scan has not arrived yet, by the scan's stamp."""
        self.end: Optional[EpisodeEvent] = None
        self.problem: Optional[str] = None


class TransitionAssembler:
    """Builds :class:`EpisodeData` from scans, decisions and episode events (one robot)."""

    def __init__(self, config: LearnerConfig, scan_window: int = 256):
        """``scan_window``: how many recent scans are kept for decisions to find theirs."""
        if scan_window < 1:
            raise LearningError(f'scan_window must be >= 1, got {scan_window!r}')
        self.config = config
        self.scan_window = scan_window
        self._scans: 'OrderedDict[Stamp, np.ndarray]' = OrderedDict()
        self._open: Optional[_OpenEpisode] = None
        self._accepted: frozenset = frozenset()
        self._lock = threading.Lock()
        self.ignored: Dict[str, int] = {}
        """Counts of decisions and events that belonged to no episode, by reason."""

    def set_accepted_versions(self, versions):
        """Set the weights versions whose data may be trained on (the learner's lineage)."""
        with self._lock:
            self._accepted = frozenset(versions)

    def _ignore(self, reason):
        self.ignored[reason] = self.ignored.get(reason, 0) + 1

    def add_scan(self, stamp: Stamp, model_input: np.ndarray):
        """Remember the model input of the scan stamped ``stamp`` (newest ``scan_window``)."""
        self._scans[stamp] = model_input
        self._scans.move_to_end(stamp)
        while len(self._scans) > self.scan_window:
            self._scans.popitem(last=False)
        episode = self._open
        if episode is not None:
            for index in episode.unresolved.pop(stamp, ()):
                episode.inputs[index] = model_input

    def add_decision(self, decision: Decision) -> List[EpisodeData]:
        """Add the policy's decision; returns the episodes this closed (a new one began)."""
        finished = []
        episode = self._open
        if decision.episode_start:
            if episode is not None:
                finished += self._close(episode)
            episode = self._open = _OpenEpisode(decision)
            with self._lock:
                if decision.weights_version not in self._accepted:
                    episode.problem = (f'weights {decision.weights_version!r} are not this '
                                       "learner's")
        if episode is None or decision.episode != episode.policy_episode:
            self._ignore('decision outside a started episode')
            return finished
        if episode.end is not None:
            if _nanoseconds(decision.scan_stamp) > _nanoseconds(episode.end.stamp):
                self._ignore('decision after the episode ended')
                return finished
        if decision.step != len(episode.decisions):
            episode.problem = episode.problem or (
                f'step {decision.step} follows step {len(episode.decisions) - 1}')
        if decision.weights_version != episode.version:
            episode.problem = episode.problem or (
                f'weights changed within the episode ({episode.version!r} -> '
                f'{decision.weights_version!r})')
        if decision.greedy:
            episode.greedy = True
        model_input = self._scans.get(decision.scan_stamp)
        if model_input is None:
            episode.unresolved.setdefault(decision.scan_stamp, []).append(len(episode.inputs))
        episode.decisions.append(decision)
        episode.inputs.append(model_input)
        return finished

    def add_event(self, event: EpisodeEvent) -> List[EpisodeData]:
        """Add an episode event; returns the episodes it closed."""
        episode = self._open
        if not event.ends_episode:
            return self.close()
        if episode is None or episode.end is not None or not episode.decisions:
            self._ignore(f'{event.event} without an open episode')
            return []
        if _nanoseconds(event.stamp) < _nanoseconds(episode.decisions[0].scan_stamp):
            self._ignore(f'{event.event} from before the episode')  # a latched, old event
            return []
        episode.end = event
        return []

    def close(self) -> List[EpisodeData]:
        """Close the open episode if its end event came (call after a short grace period)."""
        episode = self._open
        if episode is None or episode.end is None:
            return []
        return self._close(episode)

    def _close(self, episode: _OpenEpisode) -> List[EpisodeData]:
        self._open = None
        if episode.end is None:
            self._ignore('episode without an end event')
            return []
        problem = episode.problem
        missing = sum(model_input is None for model_input in episode.inputs)
        if problem is None and missing:
            problem = f'{missing} of {len(episode.inputs)} scans were not received'
        if problem is None and episode.greedy:
            problem = 'greedy actions (evaluation only: not samples of pi)'
        beams = next((len(x) for x in episode.inputs if x is not None), 0)
        scans = np.stack([x if x is not None else np.zeros(beams, np.float32)
                          for x in episode.inputs]).astype(np.float32)
        last = _nanoseconds(episode.decisions[-1].scan_stamp)
        after = [x for stamp, x in self._scans.items()
                 if last < _nanoseconds(stamp) <= _nanoseconds(episode.end.stamp)]
        length = len(episode.decisions)
        return [EpisodeData(
            version=episode.version, outcome=episode.end.event, scans=scans,
            final_scan=after[0] if after else None,
            actions=np.array([d.action for d in episode.decisions], dtype=np.int64),
            stamps=np.array([d.scan_stamp for d in episode.decisions], dtype=np.int64),
            rewards=episode_rewards(length, episode.end.event, self.config), problem=problem)]


def episode_rollouts(episode: EpisodeData, steps: int):
    """
    Cut an episode into consecutive rollouts of at most ``steps`` transitions (``B = 1``).

    Yields ``(first, Rollout)`` with ``first`` the index of its first step; the rollouts'
    ``initial_state`` is left None, for the caller to fill with the state its weights reach
    (``Rollout._replace``). The last rollout's last transition ends the episode
    (``episode_starts[T] = True`` cuts the bootstrap of eq. ac, as in simulation); its
    ``s_{t+1}`` for the auxiliary tasks is ``final_scan`` when known.
    """
    length = len(episode.actions)
    for first in range(0, length, steps):
        stop = min(first + steps, length)
        count, last = stop - first, stop == length
        scans = np.empty((count + 1, 1, episode.scans.shape[1]), dtype=np.float32)
        scans[:count, 0] = episode.scans[first:stop]
        if not last:
            scans[count, 0] = episode.scans[stop]
        else:  # only read through a cut bootstrap; any valid scan will do
            scans[count, 0] = (episode.final_scan if episode.final_scan is not None
                               else episode.scans[-1])
        starts = np.zeros((count + 1, 1), dtype=bool)
        starts[0, 0], starts[count, 0] = first == 0, last
        next_valid = np.ones((count, 1), dtype=bool)
        next_valid[-1, 0] = not last or episode.final_scan is not None
        yield first, Rollout(
            torch.from_numpy(scans), torch.from_numpy(starts),
            torch.from_numpy(episode.actions[first:stop].reshape(count, 1).copy()),
            torch.from_numpy(episode.rewards[first:stop].reshape(count, 1).copy()),
            torch.from_numpy(scans[1:].copy()), torch.from_numpy(next_valid), None)


@dataclass
class GateRecord:
    """Scores of the episodes driven by one set of weights (for the evaluation gate)."""

    returns: List[float] = field(default_factory=list)
    """Episode rewards ``sum_t r_t``."""

    successes: List[bool] = field(default_factory=list)
    """Whether each episode reached the goal."""

    def add(self, total_reward: float, success: bool, keep: int):
        """Append one episode; keep the newest ``keep``."""
        self.returns = (self.returns + [float(total_reward)])[-keep:]
        self.successes = (self.successes + [bool(success)])[-keep:]

    @property
    def mean_return(self) -> float:
        """Mean episode reward."""
        return float(np.mean(self.returns))

    @property
    def success_rate(self) -> float:
        """Fraction of episodes that reached the goal."""
        return float(np.mean(self.successes))


@dataclass
class Gate:
    """
    Evaluation gate: new weights must not do worse than the last good ones.

    The last good weights (at first: the initial ones) keep the scores of ``K`` episodes.
    Candidates are the versions published since; once ``K`` episodes were driven by
    candidates, their mean return and success rate are compared with the good ones'. Worse by
    more than the margins -> ``rollback``; otherwise the newest candidate that drove is
    promoted and the window becomes its record.
    """

    good_version: str
    """Version of the last good weights."""

    good_checkpoint: str
    """Their checkpoint file (what a rollback publishes)."""

    good: GateRecord = field(default_factory=GateRecord)
    """Scores of the last good weights."""

    candidates: List[Tuple[str, str]] = field(default_factory=list)
    """``(version, checkpoint)`` published since the last good, oldest first."""

    window: GateRecord = field(default_factory=GateRecord)
    """Scores of the episodes driven by candidates."""

    newest_driven: Optional[str] = None
    """Newest candidate version that drove an episode of ``window``."""

    @property
    def versions(self) -> List[str]:
        """Every version whose data may be trained on (good first)."""
        return [self.good_version] + [version for version, _ in self.candidates]

    def checkpoint_of(self, version: str) -> str:
        """Checkpoint file of a good or candidate version."""
        return dict([(self.good_version, self.good_checkpoint)] + self.candidates)[version]

    def record(self, version: str, total_reward: float, success: bool, keep: int) -> bool:
        """Score one episode of ``version``; False when the version is neither good nor new."""
        if version == self.good_version:
            self.good.add(total_reward, success, keep)
        elif version in dict(self.candidates):
            self.window.add(total_reward, success, keep)
            order = [v for v, _ in self.candidates]
            if self.newest_driven is None or order.index(version) > order.index(
                    self.newest_driven):
                self.newest_driven = version
        else:
            return False
        return True

    def verdict(self, config: LearnerConfig) -> Optional[str]:
        """``'rollback'``, ``'promote'`` or None (not enough episodes of candidates yet)."""
        if len(self.window.returns) < config.gate_episodes or not self.good.returns:
            return None
        margin = config.gate_return_margin * max(abs(self.good.mean_return), 1.0)
        if (self.window.mean_return < self.good.mean_return - margin
                or self.window.success_rate < self.good.success_rate
                - config.gate_success_margin):
            return 'rollback'
        return 'promote'

    def promote(self):
        """Make the newest candidate that drove the last good; the window becomes its record."""
        order = [v for v, _ in self.candidates]
        index = order.index(self.newest_driven)
        self.good_version, self.good_checkpoint = self.candidates[index]
        self.candidates = self.candidates[index + 1:]
        self.good, self.window, self.newest_driven = self.window, GateRecord(), None

    def roll_back(self):
        """Forget every candidate; the last good weights stay good."""
        self.candidates, self.window, self.newest_driven = [], GateRecord(), None

    def to_dict(self) -> dict:
        """Plain JSON, for the persisted learner state."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> 'Gate':
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(data['good_version'], data['good_checkpoint'], GateRecord(**data['good']),
                       [tuple(pair) for pair in data['candidates']],
                       GateRecord(**data['window']), data['newest_driven'])
        except (KeyError, TypeError) as error:
            raise LearningError(f'saved gate state is malformed: {error}') from None


class Publication(NamedTuple):
    """Weights the node must announce on ``macn/weights``."""

    checkpoint: str
    """Absolute path of the checkpoint."""

    version: str
    """Its version."""

    reason: str
    """``update`` or ``rollback``."""


class LearnResult(NamedTuple):
    """What learning from one episode did."""

    updates: List[UpdateStats]
    """Every update tried on the episode's rollouts (applied or skipped)."""

    publication: Optional[Publication]
    """New weights to announce, or None."""

    note: str
    """One log line."""


COUNTERS = ('episodes', 'trained_episodes', 'dropped_episodes', 'transitions', 'updates',
            'skipped_updates', 'published', 'rollbacks', 'promotions')
"""The learner's persisted integer counters."""


class LearnerStore:
    """
    Files of one fine-tuning run under ``directory``.

    ``learner_state.safetensors`` (weights, Adam state, counters, gate), ``pending.npz``
    (finished episodes not learned from yet), ``checkpoints/ftNNNN.safetensors`` (each published
    version), ``best.safetensors`` (the last good weights) and ``episodes.jsonl`` (one line per
    episode: version, outcome, reward, actions and scan stamps, whether it was trained on).
    Every file but the append-only log is replaced atomically.
    """

    def __init__(self, directory):
        self.directory = Path(directory).expanduser().resolve()
        self.checkpoints = self.directory / 'checkpoints'
        self.checkpoints.mkdir(parents=True, exist_ok=True)
        self.state = self.directory / 'learner_state.safetensors'
        self.pending = self.directory / 'pending.npz'
        self.best = self.directory / 'best.safetensors'
        self.log = self.directory / 'episodes.jsonl'

    def checkpoint(self, number: int) -> Path:
        """Path of the ``number``-th published checkpoint."""
        return self.checkpoints / f'ft{number:04d}.safetensors'

    def save_pending(self, episodes: List[EpisodeData], learned: int):
        """Atomically write the episodes waiting, after ``learned`` episodes were learned."""
        arrays = {'learned': np.array(learned, dtype=np.int64)}
        header = []
        for index, episode in enumerate(episodes):
            header.append({'version': episode.version, 'outcome': episode.outcome,
                           'problem': episode.problem,
                           'final_scan': episode.final_scan is not None})
            for name in ('scans', 'actions', 'stamps', 'rewards'):
                arrays[f'{index}/{name}'] = getattr(episode, name)
            if episode.final_scan is not None:
                arrays[f'{index}/final_scan'] = episode.final_scan
        arrays['header'] = np.array(json.dumps(header))
        handle = tempfile.NamedTemporaryFile(dir=self.directory, prefix='.pending.',
                                             suffix='.npz', delete=False)
        try:
            with handle:
                np.savez(handle, **arrays)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(handle.name, self.pending)
        except OSError:
            Path(handle.name).unlink(missing_ok=True)
            raise

    def load_pending(self) -> Tuple[int, List[EpisodeData]]:
        """``(learned, episodes)`` as saved by :meth:`save_pending`; ``(0, [])`` without one."""
        if not self.pending.exists():
            return 0, []
        try:
            with np.load(self.pending, allow_pickle=False) as data:
                header = json.loads(str(data['header']))
                return int(data['learned']), [EpisodeData(
                    entry['version'], entry['outcome'], data[f'{i}/scans'],
                    data[f'{i}/final_scan'] if entry['final_scan'] else None,
                    data[f'{i}/actions'], data[f'{i}/stamps'], data[f'{i}/rewards'],
                    entry['problem']) for i, entry in enumerate(header)]
        except (OSError, ValueError, KeyError) as error:
            raise LearningError(f'{self.pending} is unreadable: {error}') from None

    def append_log(self, episode: EpisodeData, trained: bool, note: str):
        """Add one line to ``episodes.jsonl``."""
        line = json.dumps({'version': episode.version, 'outcome': episode.outcome,
                           'total_reward': episode.total_reward, 'steps': len(episode.actions),
                           'trained': trained, 'note': note,
                           'actions': episode.actions.tolist(),
                           'scan_stamps': episode.stamps.tolist()})
        with open(self.log, 'a') as log:
            log.write(line + '\n')


class FineTuner:
    """The learner's policy, optimizer, gate and counters; learns from finished episodes."""

    def __init__(self, store: LearnerStore, config: LearnerConfig, initial_checkpoint):
        """
        Resume from ``store`` when it holds a learner state, else start from the checkpoint.

        :raises LearningError: the saved state does not fit; ``CheckpointError``: a bad file.
        """
        self.store, self.config = store, config
        self._queue: List[EpisodeData] = []
        self._lock = threading.Lock()
        if store.state.exists():
            self._resume()
        else:
            self._start(initial_checkpoint)

    def _start(self, initial_checkpoint):
        path = Path(initial_checkpoint).expanduser().resolve()
        self.policy, self.meta = load_checkpoint(path)
        self.base_version = weights_version(path, self.meta.provenance)
        self.version = self.base_version
        self.optimizer = make_optimizer(self.policy, self.config.a2c)
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.gate = Gate(self.base_version, str(path))
        self.resumed = False
        save_checkpoint(self.store.best, self.policy, self.meta)
        self.save()

    def _resume(self):
        state = load_training_state(self.store.state)
        learner = state.meta.provenance.get('learner')
        keys = {'base_version', 'version', 'gate', 'base_provenance'}
        if not isinstance(learner, dict) or set(learner) != keys:
            raise LearningError(f'{self.store.state} holds no learner state')
        self.policy = state.policy
        self.meta = CheckpointMeta(state.meta.action_set, state.meta.scan_spec,
                                   learner['base_provenance'])
        self.base_version, self.version = learner['base_version'], learner['version']
        self.gate = Gate.from_dict(learner['gate'])
        self.optimizer = make_optimizer(self.policy, self.config.a2c)
        self.optimizer.load_state_dict(state.optimizer_state)
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.counters.update(state.counters)
        learned, pending = self.store.load_pending()
        # A crash between writing the state and the queue leaves learned episodes queued.
        self._queue = pending[max(0, self.counters['episodes'] - learned):]
        self.resumed = True

    @property
    def accepted_versions(self) -> List[str]:
        """Versions whose episodes are learned from."""
        return self.gate.versions

    def current_publication(self) -> Publication:
        """Name the newest weights this learner stands behind (announced again on a restart)."""
        return Publication(self.gate.checkpoint_of(self.version), self.version, 'update')

    def save(self):
        """Atomically persist weights, optimizer, counters, gate and the pending episodes."""
        provenance = {'learner': {'base_version': self.base_version, 'version': self.version,
                                  'gate': self.gate.to_dict(),
                                  'base_provenance': self.meta.provenance}}
        save_training_state(self.store.state, self.policy, self.optimizer, self.counters,
                            CheckpointMeta(self.meta.action_set, self.meta.scan_spec, provenance))
        with self._lock:  # held while writing, so an older queue never replaces a newer one
            self.store.save_pending(self._queue, self.counters['episodes'])

    def enqueue(self, episode: EpisodeData):
        """Queue a finished episode and persist the queue (so a crash does not lose it)."""
        with self._lock:
            self._queue.append(episode)
            self.store.save_pending(self._queue, self.counters['episodes'])

    def has_pending(self) -> bool:
        """Whether an episode waits to be learned from."""
        with self._lock:
            return bool(self._queue)

    def learn_next(self) -> Optional[LearnResult]:
        """Learn from the oldest queued episode and persist the result; None when none waits."""
        with self._lock:
            if not self._queue:
                return None
            episode = self._queue[0]
        result = self._learn(episode)
        with self._lock:
            self._queue.pop(0)
            self.counters['episodes'] += 1
        self.save()
        self.store.append_log(episode, any(stats.applied for stats in result.updates),
                              result.note)
        return result

    def _learn(self, episode: EpisodeData) -> LearnResult:
        summary = (f'{episode.outcome} after {len(episode.actions)} steps, reward '
                   f'{episode.total_reward:g}, weights {episode.version}')
        if not math.isfinite(episode.total_reward):
            self.counters['skipped_updates'] += 1
            return LearnResult([], None, f'{summary}: non-finite reward; update skipped, '
                               'episode not scored')
        if not self.gate.record(episode.version, episode.total_reward, episode.success,
                                self.config.gate_episodes):
            self.counters['dropped_episodes'] += 1
            return LearnResult([], None, f'{summary}: dropped, weights not in this lineage')
        verdict = self.gate.verdict(self.config)
        if verdict == 'rollback':
            return self._roll_back(summary)
        if verdict == 'promote':
            self.gate.promote()
            self.counters['promotions'] += 1
            policy, meta = load_checkpoint(self.gate.good_checkpoint)
            save_checkpoint(self.store.best, policy, meta)
            summary += f'; gate passed, {self.gate.good_version} is the new best'
        if episode.problem is not None:
            self.counters['dropped_episodes'] += 1
            return LearnResult([], None, f'{summary}: not trained on ({episode.problem})')
        updates = self.train(episode)
        applied = sum(stats.applied for stats in updates)
        skipped = [stats.skip_reason for stats in updates if not stats.applied]
        note = f'{summary}: {applied} of {len(updates)} updates applied'
        if skipped:
            note += f' (skipped: {skipped[0]})'
        if not applied:
            return LearnResult(updates, None, note)
        if len(self.gate.good.returns) < self.config.gate_episodes:
            # The initial weights are scored on K episodes before anything new drives.
            return LearnResult(updates, None, f'{note}; measuring the initial weights '
                               f'({len(self.gate.good.returns)} of '
                               f'{self.config.gate_episodes} episodes)')
        return LearnResult(updates, self._publish(), note)

    def train(self, episode: EpisodeData) -> List[UpdateStats]:
        """One guarded A2C + AR update per ``T``-step rollout of the episode, in order."""
        results = []
        state = self.policy.initial_state(1)
        for _, rollout in episode_rollouts(episode, self.config.a2c.rollout_steps):
            rollout = rollout._replace(initial_state=detach_state(state))
            with torch.no_grad():  # where the weights before this update take the memory
                state = self.policy.unroll(rollout.scans[:-1], state,
                                           rollout.episode_starts[:-1]).state
            stats = a2c_update(self.policy, self.optimizer, rollout, self.config.a2c)
            self.counters['updates' if stats.applied else 'skipped_updates'] += 1
            results.append(stats)
        self.counters['trained_episodes'] += 1
        self.counters['transitions'] += len(episode.actions)
        return results

    def _publish(self) -> Publication:
        self.counters['published'] += 1
        number = self.counters['published']
        version = f'{self.base_version}+ft{number}'
        provenance = dict(self.meta.provenance, version=version, parent=self.version,
                          finetune_updates=self.counters['updates'],
                          finetune_episodes=self.counters['episodes'])
        path = save_checkpoint(self.store.checkpoint(number), self.policy,
                               CheckpointMeta(self.meta.action_set, self.meta.scan_spec,
                                              provenance))
        self.version = version
        self.gate.candidates.append((version, str(path)))
        return Publication(str(path), version, 'update')

    def _roll_back(self, summary: str) -> LearnResult:
        window, good = self.gate.window, self.gate.good
        note = (f'{summary}; gate: new weights scored {window.mean_return:g} '
                f'({window.success_rate:.0%} goals) over {len(window.returns)} episodes, last '
                f'good {self.gate.good_version} {good.mean_return:g} '
                f'({good.success_rate:.0%}): rolling back')
        self.gate.roll_back()
        try:
            policy, _ = load_checkpoint(self.gate.good_checkpoint)
        except CheckpointError as error:
            raise LearningError(f'cannot roll back: {error}') from None
        self.policy.load_state_dict(policy.state_dict())
        # Adam's moments belong to the rejected trajectory of the weights.
        self.optimizer = make_optimizer(self.policy, self.config.a2c)
        self.version = self.gate.good_version
        self.counters['rollbacks'] += 1
        return LearnResult([], Publication(self.gate.good_checkpoint, self.version, 'rollback'),
                           note)


def learn_from_bag(bag, tuner: FineTuner, scan_topic: str = '/scan') -> List[LearnResult]:
    """
    Learn from a recorded run as the live learner would have, in the bag's log-time order.

    Episodes close at the next start (or the bag's end), and each is learned from before the
    next message is read, so the gate and the accepted versions evolve as they did live. For
    bit-identical weights run with as many torch threads as the live learner (its
    ``torch_threads``, default 1): float sums depend on the thread count.

    :raises LearningError: the bag lacks the scan, decision or episode topic.
    """
    from macn_nav.bags import BagReader  # mcap readers are needed only here

    reader = BagReader(bag)
    decoders, undecodable = reader.decoders()
    decisions, events = '/' + DECISION_TOPIC, '/' + EPISODE_TOPIC
    missing = [topic for topic in (scan_topic, decisions, events) if topic not in decoders]
    if missing:
        raise LearningError(f'{bag} has no decodable {missing} '
                            f'({undecodable or "not recorded"})')
    assembler = TransitionAssembler(tuner.config)
    assembler.set_accepted_versions(tuner.accepted_versions)
    results: List[LearnResult] = []

    def learn(finished):
        for episode in finished:
            tuner.enqueue(episode)
            while tuner.has_pending():
                results.append(tuner.learn_next())
                assembler.set_accepted_versions(tuner.accepted_versions)

    for message in reader.messages(topics=[scan_topic, decisions, events]):
        value = decoders[message.topic](message.data)
        try:
            if message.topic == scan_topic:
                # Like the live learner: keep every scan the policy may have decided on.
                assembler.add_scan((int(value.header.stamp.sec),
                                    int(value.header.stamp.nanosec)),
                                   scan_to_input(spec=tuner.meta.scan_spec,
                                                 limits=ACCEPT_EVERY_SCAN,
                                                 **laserscan_fields(value)))
            elif message.topic == decisions:
                learn(assembler.add_decision(Decision.from_json(value.data)))
            else:
                learn(assembler.add_event(EpisodeEvent.from_json(value.data)))
        except (ScanError, PayloadError):
            continue  # the live nodes drop these too
    learn(assembler.close())
    return results
