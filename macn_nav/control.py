"""
The policy at batch 1 on a robot: recurrent state, episode starts, weight hot-swaps (ROS-free).

:class:`Controller` is what ``policy_node`` calls every control period with the newest scan's
model input. It owns the recurrent state of the current episode, resets it at an episode start
(paper §III.B: the memory holds one episode), and swaps in new weights either for the next
episode (the default: an episode is never driven by two policies; weights offered after an
episode start but before its first decision drive that episode) or at once (after the decision
in progress, with a fresh memory). Weights whose action count or scan spec differ from the running
ones are refused, since the node's parameters were validated against those.

Decisions run through :class:`macn_nav.model.numpy_step.NumpyStep` over the policy's parameters,
not :meth:`MACNPolicy.act`: at batch 1, once per scan, torch's per-op dispatch is most of the
cost of a step (BENCHMARKS.md, "Control loop over DDS"). The step is built straight from the
checkpoint's verified arrays (:func:`load_weights`): no torch model is built, and nothing here
imports torch, so the policy node starts without it and an update costs its loader thread a
file read and verification plus ~0.6 ms to make the step (one step taken included).
"""

import math
import threading
from typing import NamedTuple, Optional, Tuple

from macn_nav.actions import ActionSet
from macn_nav.checkpoint_file import (CheckpointError, describe_policy, let_other_threads_run,
                                      read_verified, weights_version)
from macn_nav.model.config import ModelError
from macn_nav.model.numpy_step import NumpyStep
from macn_nav.scan import ScanSpec
import numpy as np


class WeightsError(ValueError):
    """Weights that cannot replace the running ones."""


class Weights(NamedTuple):
    """A loaded, verified checkpoint ready to drive."""

    action_set: ActionSet
    """The action set it was trained with."""

    spec: ScanSpec
    """The scan spec it was trained with."""

    version: str
    """Its version string (checkpoint metadata)."""

    path: str
    """Where it was loaded from."""

    step: NumpyStep
    """The batch-1 decision step over the checkpoint's parameters."""


def load_weights(path) -> Weights:
    """Load and verify a checkpoint; raises ``CheckpointError`` with the reason when refused."""
    metadata, arrays = read_verified(path, 'policy')
    description = describe_policy(path, metadata)
    let_other_threads_run()
    try:
        step = NumpyStep(arrays, description.config, description.variant,
                         description.action_count)
    except ModelError as error:
        raise CheckpointError(f'{path}: {error}') from None
    meta = description.meta
    return Weights(meta.action_set, meta.scan_spec, weights_version(path, meta.provenance),
                   str(path), step)


class Step(NamedTuple):
    """One decision."""

    action: int
    """Chosen action index."""

    probabilities: Tuple[float, ...]
    """``pi(a | s_t)`` for every action."""

    value: float
    """Critic estimate ``V(s_t)``."""

    episode_start: bool
    """Whether the recurrent state was reset before this step."""

    version: str
    """Version of the weights that chose."""


class _Prepared(NamedTuple):
    """A step :meth:`Controller.prepare` took and :meth:`Controller.decide` may commit."""

    model_input: np.ndarray
    greedy: bool
    weights: Weights
    episode_start: bool
    result: object  # the step's Decision: action, probabilities, value, next state


class Controller:
    """
    Drives one robot with a recurrent policy; thread-safe offers of new weights.

    One lock covers a whole decision and every swap, so a decision is computed, and named, by
    one set of weights with its own memory: a swap from another thread (policy_node's loader)
    waits for the decision in progress and resets the memory for the next one.
    """

    def __init__(self, weights: Weights, greedy: bool = False, seed: int = 0):
        """Drive with ``weights``; ``seed`` seeds the sampling of actions."""
        self.weights = weights
        self.greedy = greedy
        self.generator = np.random.default_rng(seed)
        self.state = weights.step.initial_state()
        self.pending: Optional[Weights] = None
        self.reset_next = True
        self.undecided_episode = True  # no decision yet since the episode began
        self._prepared: Optional[_Prepared] = None
        self._lock = threading.Lock()

    def check_compatible(self, weights: Weights):
        """Raise :class:`WeightsError` unless ``weights`` can replace the running ones."""
        running = self.weights
        if len(weights.action_set) != len(running.action_set):
            raise WeightsError(f'{weights.path} has {len(weights.action_set)} actions, the '
                               f'running weights {len(running.action_set)}')
        if weights.spec != running.spec:
            raise WeightsError(f'{weights.path} expects scan spec {weights.spec}, the running '
                               f'weights {running.spec}')

    def offer(self, weights: Weights, now: bool = False):
        """
        Queue ``weights`` for the next episode start, or swap at once with ``now``.

        Before the first decision of an episode the swap is at once either way: no decision of
        the episode has been made by the old weights.
        """
        self.check_compatible(weights)
        with self._lock:
            self.pending = weights
            if now or self.undecided_episode:
                self._swap_pending()

    def _swap_pending(self):
        # Callers hold self._lock.
        if self.pending is not None:
            self.weights, self.pending = self.pending, None
            self.state = self.weights.step.initial_state()
            self.reset_next = True
            self._prepared = None

    def begin_episode(self):
        """Reset the memory at the next decision; swap in queued weights first."""
        with self._lock:
            self._swap_pending()
            self.reset_next = self.undecided_episode = True
            self._prepared = None

    def _step(self, model_input) -> _Prepared:
        # Callers hold self._lock: one step from the current memory, nothing committed.
        weights, episode_start = self.weights, self.reset_next
        result = weights.step.decide(model_input, self.state, episode_start=episode_start,
                                     greedy=self.greedy, generator=self.generator)
        return _Prepared(model_input, self.greedy, weights, episode_start, result)

    def prepare(self, model_input: np.ndarray):
        """
        Take the step on ``model_input`` now, for :meth:`decide` on the same array to commit.

        A control timer prepares as each scan arrives and decides at its tick on the newest one,
        so the tick commits a step already taken: its work, and when its command goes out, no
        longer depend on whether a scan came since the last tick. The memory steps at the tick
        only, as before. A preparation is void once another is made, the memory or the weights
        change (a swap, an episode start) or ``greedy`` does.
        """
        with self._lock:
            self._prepared = self._step(model_input)

    def decide(self, model_input: np.ndarray) -> Optional[Step]:
        """
        Choose an action for one normalised scan; None when the model output is not finite.

        The step :meth:`prepare` took on this very array is committed if it still holds.
        A non-finite output also resets the recurrent state, so one bad step cannot poison the
        rest of the episode.
        """
        with self._lock:
            prepared, self._prepared = self._prepared, None
            if (prepared is None or prepared.model_input is not model_input
                    or prepared.greedy != self.greedy):
                prepared = self._step(model_input)
            _, _, weights, episode_start, result = prepared
            self.reset_next = self.undecided_episode = False
            if not (np.all(np.isfinite(result.probabilities)) and math.isfinite(result.value)):
                self.state = weights.step.initial_state()
                self.reset_next = True
                return None
            self.state = result.state
        return Step(result.action, tuple(float(p) for p in result.probabilities), result.value,
                    episode_start, weights.version)
