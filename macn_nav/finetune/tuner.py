"""
The on-robot fine-tuner (paper §IV.C, robot evaluation), without rclpy: :class:`FineTuner`.

It learns from finished episodes (:mod:`~macn_nav.finetune.episodes`): ``T``-step rollouts
(paper: 30-step returns), the same guarded :func:`~macn_nav.rl.update.a2c_update` as simulation
training (A2C + auxiliary rewards, gradient clipping, non-finite loss or gradient -> skipped),
and the evaluation gate (:class:`~macn_nav.finetune.gate.Gate`) that rolls back to the last good
weights when the new ones do worse. Every episode is driven by one weights version (the policy
swaps at episode starts); an update re-evaluates the episode's scans under the weights being
trained (``unroll`` recomputes logits, values and the recurrent state), so data of an older
version of this learner's lineage is re-evaluated, and data of any other version is dropped.
Everything a restarted learner needs is persisted in a
:class:`~macn_nav.finetune.store.LearnerStore`.
"""

import math
from pathlib import Path
import threading
import time
from typing import List, NamedTuple, Optional

from macn_nav.checkpoint import (CheckpointError, CheckpointMeta, load_checkpoint,
                                 load_training_state, save_checkpoint, save_training_state,
                                 weights_version)
from macn_nav.finetune.config import LearnerConfig, LearningError, recipe_differences
from macn_nav.finetune.episodes import episode_rollouts, EpisodeData
from macn_nav.finetune.gate import Gate
from macn_nav.finetune.store import LearnerStore
from macn_nav.model.policy import detach_state
from macn_nav.rl.update import a2c_update, make_optimizer, summarise_updates, UpdateStats
import torch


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
        self.anchor = None
        """The last good weights, which the update's KL term anchors to (when it is on)."""
        if config.a2c.anchor_coefficient > 0.0:
            self._set_anchor(load_checkpoint(self.gate.good_checkpoint)[0])
        self.recipe_differences = recipe_differences(config, self.meta.provenance)
        """Where the settings differ from the starting weights' training recipe (warn)."""

    def _start(self, initial_checkpoint):
        path = Path(initial_checkpoint).expanduser().resolve()
        self.policy, self.meta = load_checkpoint(path)
        self.base_version = weights_version(path, self.meta.provenance)
        self.version = self.base_version
        self.optimizer = make_optimizer(self.policy, self.config.a2c)
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.gate = Gate(self.base_version, str(path))
        self.recent_successes: List[bool] = []
        """Goals of the newest scored episodes, oldest first (for the step size's annealing)."""
        self.resumed = False
        save_checkpoint(self.store.best, self.policy, self.meta)
        self.save()

    def _resume(self):
        state = load_training_state(self.store.state)
        learner = state.meta.provenance.get('learner')
        keys = {'base_version', 'version', 'gate', 'base_provenance'}
        # A state saved before the annealing existed has no recent successes: none yet.
        if not isinstance(learner, dict) or set(learner) - {'recent_successes'} != keys:
            raise LearningError(f'{self.store.state} holds no learner state')
        recent = learner.get('recent_successes', [])
        if not isinstance(recent, list) or not all(isinstance(goal, bool) for goal in recent):
            raise LearningError(f'{self.store.state}: recent_successes must be a list of '
                                f'booleans, got {recent!r}')
        self.recent_successes = recent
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

    def _set_anchor(self, policy):
        if self.config.a2c.anchor_coefficient > 0.0:
            self.anchor = policy.eval()
            self.anchor.requires_grad_(False)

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
                                  'recent_successes': self.recent_successes,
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
        """
        Learn from the oldest queued episode and persist the result; None when none waits.

        Episodes that finish meanwhile wait in the queue (persisted, never dropped); the log
        line gives the learning's wall time and how many waited behind it when it was done.
        """
        with self._lock:
            if not self._queue:
                return None
            episode = self._queue[0]
        started = time.monotonic()
        result = self._learn(episode)
        seconds = time.monotonic() - started
        with self._lock:
            self._queue.pop(0)
            self.counters['episodes'] += 1
            waiting = len(self._queue)
        self.save()
        self.store.append_log(episode, any(stats.applied for stats in result.updates),
                              result.note, seconds, waiting,
                              result.publication.reason if result.publication else None,
                              summarise_updates(result.updates))
        return result

    def _learn(self, episode: EpisodeData) -> LearnResult:
        summary = (f'{episode.outcome} after {len(episode.actions)} steps, reward '
                   f'{episode.total_reward:g}, weights {episode.version}')
        if not math.isfinite(episode.total_reward):
            self.counters['skipped_updates'] += 1
            return LearnResult([], None, f'{summary}: non-finite reward; update skipped, '
                               'episode not scored')
        if not self.gate.record(episode.version, episode.total_reward, episode.success,
                                self.config.gate.episodes):
            self.counters['dropped_episodes'] += 1
            return LearnResult([], None, f'{summary}: dropped, weights not in this lineage')
        self.recent_successes = (self.recent_successes + [episode.success])[
            -self.config.success_annealing_window:]
        verdict = self.gate.verdict(self.config.gate)
        if verdict == 'rollback':
            return self._roll_back(summary)
        if verdict == 'promote':
            self.gate.promote()
            self.counters['promotions'] += 1
            policy, meta = load_checkpoint(self.gate.good_checkpoint)
            save_checkpoint(self.store.best, policy, meta)
            self._set_anchor(policy)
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
        if len(self.gate.good.returns) < self.config.gate.episodes:
            # The initial weights are scored on K episodes before anything new drives.
            return LearnResult(updates, None, f'{note}; measuring the initial weights '
                               f'({len(self.gate.good.returns)} of '
                               f'{self.config.gate.episodes} episodes)')
        return LearnResult(updates, self._publish(), note)

    def train(self, episode: EpisodeData) -> List[UpdateStats]:
        """
        One guarded A2C + AR update per ``T``-step rollout of the episode, in order.

        With ``anchor_coefficient > 0`` each update is given the last good weights' logits on
        its steps (their own recurrent state carried through the episode) for the KL anchor.
        """
        results = []
        for group in self.optimizer.param_groups:
            group['lr'] = self.config.learning_rate(self.recent_successes)
        state = self.policy.initial_state(1)
        anchor_state = None if self.anchor is None else self.anchor.initial_state(1)
        for _, rollout in episode_rollouts(episode, self.config.a2c.rollout_steps):
            rollout = rollout._replace(initial_state=detach_state(state))
            anchor_logits = None
            with torch.no_grad():  # where the weights before this update take the memory
                state = self.policy.unroll(rollout.scans[:-1], state,
                                           rollout.episode_starts[:-1]).state
                if self.anchor is not None:
                    anchored = self.anchor.unroll(rollout.scans[:-1], anchor_state,
                                                  rollout.episode_starts[:-1])
                    anchor_logits, anchor_state = anchored.logits, anchored.state
            stats = a2c_update(self.policy, self.optimizer, rollout, self.config.a2c,
                               anchor_logits=anchor_logits)
            self.counters['updates' if stats.applied else 'skipped_updates'] += 1
            results.append(stats)
        self.counters['trained_episodes'] += 1
        self.counters['transitions'] += len(episode.actions)
        return results

    def save_weights(self, path, version: str) -> Path:
        """Save the weights being trained as a checkpoint named ``version`` (atomically)."""
        provenance = dict(self.meta.provenance, version=version, parent=self.version,
                          finetune_updates=self.counters['updates'],
                          finetune_episodes=self.counters['episodes'])
        return save_checkpoint(path, self.policy, CheckpointMeta(
            self.meta.action_set, self.meta.scan_spec, provenance))

    def save_learned(self) -> Path:
        """
        Save the weights after the newest learned episode as the store's ``learned`` file.

        ``macn_learn_bag``'s result under one name, however many candidates were published
        (the newest published checkpoint when the last episode's updates were published).
        """
        return self.save_weights(self.store.learned,
                                 f'{self.base_version}+learned{self.counters["episodes"]}')

    def _publish(self) -> Publication:
        self.counters['published'] += 1
        number = self.counters['published']
        version = f'{self.base_version}+ft{number}'
        path = self.save_weights(self.store.checkpoint(number), version)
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
        self._set_anchor(policy)
        # Adam's moments belong to the rejected trajectory of the weights.
        self.optimizer = make_optimizer(self.policy, self.config.a2c)
        self.version = self.gate.good_version
        self.counters['rollbacks'] += 1
        return LearnResult([], Publication(self.gate.good_checkpoint, self.version, 'rollback'),
                           note)
