"""
Episode assembly of the on-robot learner: decisions paired with their scans (ROS-free).

:class:`TransitionAssembler` pairs every :class:`~macn_nav.events.Decision` with the model input
of the exact scan it was computed from (looked up by the scan's header stamp), keeps one episode
per policy episode, in step order, and closes it with the goal checker's end event into an
:class:`EpisodeData` with the paper's rewards
(:func:`~macn_nav.finetune.config.episode_rewards`). An episode with a gap (a missing scan or
step), mixed weights versions or a version the learner did not publish is never trained on; its
outcome still counts for the gate when its version is known. :func:`episode_rollouts` cuts an
episode into the update's ``T``-step rollouts.

An episode's steps are the decisions on scans stamped strictly before its end event: the goal
checker ends an episode at its control step at time ``t`` on the scan of ``t`` (the simulator
sends a step's sensors before its clock reaches it), so a decision on that scan never drove the
robot in the episode, and the end's reward belongs to the decision before it, whose action led
there, as in simulation.
"""

from collections import OrderedDict
import threading
from typing import Dict, List, NamedTuple, Optional

from macn_nav.events import Decision, EpisodeEvent, Stamp
from macn_nav.finetune.config import episode_rewards, LearnerConfig, LearningError
from macn_nav.rl.rollout import Rollout
import numpy as np
import torch


BEHAVIOUR_FLOOR = 1e-8
"""Smallest recorded ``pi_b(a_t | s_t)`` taken as it is (a sampled action had a chance > 0)."""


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

    behaviour: Optional[np.ndarray] = None
    """
    ``pi_b(a_t | s_t)``: the probability the weights that chose gave each action taken, from
    the decisions, float32 ``(L,)``; None when not known (an episode saved without it).
    """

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

    def _ignore(self, reason, count=1):
        self.ignored[reason] = self.ignored.get(reason, 0) + count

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
            if _nanoseconds(decision.scan_stamp) >= _nanoseconds(episode.end.stamp):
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
        end = _nanoseconds(episode.end.stamp)
        # Decisions that arrived before the end event but were made on the end's scan or later.
        kept = sum(_nanoseconds(d.scan_stamp) < end for d in episode.decisions)
        if kept < len(episode.decisions):
            self._ignore('decision after the episode ended', len(episode.decisions) - kept)
        del episode.decisions[kept:], episode.inputs[kept:]
        if not episode.decisions:
            self._ignore(f'{episode.end.event} before the first decision took effect')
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
        after = [x for stamp, x in self._scans.items() if last < _nanoseconds(stamp) <= end]
        length = len(episode.decisions)
        return [EpisodeData(
            version=episode.version, outcome=episode.end.event, scans=scans,
            final_scan=after[0] if after else None,
            actions=np.array([d.action for d in episode.decisions], dtype=np.int64),
            stamps=np.array([d.scan_stamp for d in episode.decisions], dtype=np.int64),
            rewards=episode_rewards(length, episode.end.event, self.config), problem=problem,
            behaviour=np.array([d.probabilities[d.action] for d in episode.decisions],
                               dtype=np.float32))]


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
        behaviour = None
        if episode.behaviour is not None:
            chosen = episode.behaviour[first:stop].reshape(count, 1).astype(np.float32)
            behaviour = torch.from_numpy(np.log(np.clip(chosen, BEHAVIOUR_FLOOR, 1.0)))
        yield first, Rollout(
            torch.from_numpy(scans), torch.from_numpy(starts),
            torch.from_numpy(episode.actions[first:stop].reshape(count, 1).copy()),
            torch.from_numpy(episode.rewards[first:stop].reshape(count, 1).copy()),
            torch.from_numpy(scans[1:].copy()), torch.from_numpy(next_valid), None,
            behaviour_log_probabilities=behaviour)
