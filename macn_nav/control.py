"""
The policy at batch 1 on a robot: recurrent state, episode starts, weight hot-swaps (ROS-free).

:class:`Controller` is what ``policy_node`` calls every control period with the newest scan's
model input. It owns the recurrent state of the current episode, resets it at an episode start
(paper §III.B: the memory holds one episode), and swaps in new weights either at the next episode
start (the default: an episode is never driven by two policies) or at once (after the decision in
progress, with a fresh memory). Weights whose action count or scan spec differ from the running
ones are refused, since the node's parameters were validated against those.

A new policy module pays its trace (:mod:`macn_nav.model.traced`) on its first decisions: about
75 ms of CPU, much of it holding the GIL the control thread needs. So a swap retires the old
module as a spare, and :func:`load_weights` copies the next weights of the same architecture into
it, whose trace is already made and sees the copy (it holds the parameters by reference): a hot
swap then costs a checkpoint read and a ``load_state_dict``, not a retrace. Updates can come
faster than episodes end, so one module drives, one waits and a third takes the next update:
:data:`SPARES` retired modules are kept.
"""

import hashlib
import math
from pathlib import Path
import threading
from typing import NamedTuple, Optional, Sequence, Tuple

from macn_nav.actions import ActionSet
from macn_nav.checkpoint import load_checkpoint
from macn_nav.scan import ScanSpec
import numpy as np
import torch


WARM_UP_STEPS = 3
"""Decisions :func:`load_weights` takes on an empty scan before the weights drive."""

SPARES = 2
"""Retired modules a :class:`Controller` keeps: the queued update's and the next one's."""


class WeightsError(ValueError):
    """Weights that cannot replace the running ones."""


class Weights(NamedTuple):
    """A loaded, verified checkpoint ready to drive."""

    policy: torch.nn.Module
    """The MACN policy in eval mode."""

    action_set: ActionSet
    """The action set it was trained with."""

    spec: ScanSpec
    """The scan spec it was trained with."""

    version: str
    """Its version string (checkpoint metadata)."""

    path: str
    """Where it was loaded from."""


def weights_version(path, provenance: dict) -> str:
    """
    Name a checkpoint's weights: ``provenance['version']`` when set, else its content hash.

    The hash form (``sha256:`` and 12 hex digits of the file) identifies the exact bytes, so two
    different files never share a version.
    """
    version = provenance.get('version') if isinstance(provenance, dict) else None
    if isinstance(version, str) and version:
        return version
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    return f'sha256:{digest[:12]}'


def warm_up(policy: torch.nn.Module) -> torch.nn.Module:
    """
    Trace ``policy``'s batch-1 step now, not on the first scan it must answer in time.

    The executor specialises a trace over its first calls, hence :data:`WARM_UP_STEPS` of them.
    """
    state = policy.initial_state(1)
    for _ in range(WARM_UP_STEPS):
        state = policy.act(np.zeros(policy.config.beams, np.float32), state, greedy=True).state
    return policy


def load_weights(path, spare: Optional[torch.nn.Module] = None) -> Weights:
    """
    Load and verify a checkpoint; raises ``CheckpointError`` with the reason when refused.

    ``spare`` (:meth:`Controller.spare_policy`) is a warmed module that drives nothing: when it
    has the checkpoint's architecture the weights are copied into it and it is returned, warm;
    otherwise the new module is warmed up here.
    """
    policy, meta = load_checkpoint(path)
    policy.eval()
    if spare is not None and _architecture(spare) == _architecture(policy):
        spare.load_state_dict(policy.state_dict())
        policy = spare
    else:
        warm_up(policy)
    return Weights(policy, meta.action_set, meta.scan_spec,
                   weights_version(path, meta.provenance), str(path))


def _architecture(policy: torch.nn.Module) -> tuple:
    """Return what decides a policy's modules and parameter shapes (``build_policy``'s args)."""
    return type(policy), policy.variant, policy.config, policy.action_count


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


class Controller:
    """
    Drives one robot with a recurrent policy; thread-safe offers of new weights.

    One lock covers a whole decision and every swap, so a decision is computed, and named, by
    one set of weights with its own memory: a swap from another thread (policy_node's loader)
    waits for the decision in progress and resets the memory for the next one.
    """

    def __init__(self, weights: Weights, greedy: bool = False, seed: int = 0,
                 spares: Sequence[torch.nn.Module] = ()):
        """Drive with ``weights``; ``spares``, warmed modules, make even the first swaps cheap."""
        self.weights = weights
        self.greedy = greedy
        self.generator = torch.Generator().manual_seed(seed)
        self.state = weights.policy.initial_state(1)
        self.pending: Optional[Weights] = None
        self.reset_next = True
        self._retired = list(spares)[:SPARES]  # modules that stopped driving, newest first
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
        """Queue ``weights`` for the next episode start, or swap at once with ``now``."""
        self.check_compatible(weights)
        with self._lock:
            replaced, self.pending = self.pending, weights
            self._retire(replaced.policy if replaced is not None else None)
            if now:
                self._swap_pending()

    def spare_policy(self) -> Optional[torch.nn.Module]:
        """
        Return a retired policy module, neither driving nor queued, for :func:`load_weights`.

        Only the thread that offers weights may load into it: the module cannot start driving
        before it is offered again.
        """
        with self._lock:
            self._retire(None)
            return self._retired[0] if self._retired else None

    def _in_use(self, policy: torch.nn.Module) -> bool:
        # Callers hold self._lock.
        return policy is self.weights.policy or (
            self.pending is not None and policy is self.pending.policy)

    def _retire(self, policy: Optional[torch.nn.Module]):
        # Callers hold self._lock. Also drops the spares offered again since they were retired.
        kept = [spare for spare in self._retired
                if spare is not policy and not self._in_use(spare)]
        if policy is not None and not self._in_use(policy):
            kept.insert(0, policy)
        self._retired = kept[:SPARES]

    def _swap_pending(self):
        # Callers hold self._lock.
        if self.pending is not None:
            retired = self.weights.policy
            self.weights, self.pending = self.pending, None
            self._retire(retired)
            self.state = self.weights.policy.initial_state(1)
            self.reset_next = True

    def begin_episode(self):
        """Reset the memory at the next decision; swap in queued weights first."""
        with self._lock:
            self._swap_pending()
            self.reset_next = True

    def decide(self, model_input: np.ndarray) -> Optional[Step]:
        """
        Choose an action for one normalised scan; None when the model output is not finite.

        A non-finite output also resets the recurrent state, so one bad step cannot poison the
        rest of the episode.
        """
        with self._lock:
            weights, episode_start = self.weights, self.reset_next
            result = weights.policy.act(model_input, self.state, episode_start=episode_start,
                                        greedy=self.greedy, generator=self.generator)
            self.reset_next = False
            probabilities = result.probabilities[0]
            value = float(result.values[0])
            if not (np.all(np.isfinite(probabilities)) and math.isfinite(value)):
                self.state = weights.policy.initial_state(1)
                self.reset_next = True
                return None
            self.state = result.state
        return Step(int(result.actions[0]), tuple(float(p) for p in probabilities), value,
                    episode_start, weights.version)
