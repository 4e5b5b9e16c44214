"""
Payloads of the macn_nav topics that have no standard message of their own.

They travel as JSON text in ``std_msgs/String`` (no custom interfaces: an ament_python package
cannot generate them, and the robot must not need an extra interface package). Each payload is a
frozen dataclass with ``to_json`` / ``from_json``; ``from_json`` refuses anything malformed,
hostile or out of range with :class:`PayloadError`, so a bad message is logged and dropped and
never reaches the core.

* :class:`Decision` (``macn/decision``, policy -> learner, recorder): one action, tied to the exact
  scan it was computed from (its header stamp) and the weights version that chose it.
* :class:`EpisodeEvent` (``macn/episode``, goal checker -> all): start, goal, collision, timeout.
* :class:`WeightsUpdate` (``macn/weights``, learner -> policy): a checkpoint to hot-swap in.
"""

from dataclasses import asdict, dataclass, fields
import json
import math
from typing import Optional, Tuple

DECISION_TOPIC = 'macn/decision'
"""``std_msgs/String`` carrying :class:`Decision` JSON, policy -> learner, recorder."""

EPISODE_TOPIC = 'macn/episode'
"""``std_msgs/String`` carrying :class:`EpisodeEvent` JSON, goal checker -> all."""

WEIGHTS_TOPIC = 'macn/weights'
"""``std_msgs/String`` carrying :class:`WeightsUpdate` JSON, learner -> policy."""

MAX_PAYLOAD_BYTES = 65536
"""Longest JSON text accepted; anything longer is refused before parsing."""

EPISODE_EVENTS = ('start', 'goal', 'collision', 'timeout')
"""Episode event kinds; every kind but ``start`` ends an episode."""

WEIGHTS_REASONS = ('update', 'rollback', 'operator')
"""Why the learner (or an operator) published new weights."""

SWAP_WHEN = ('episode_start', 'now')
"""When the policy swaps in new weights."""


class PayloadError(ValueError):
    """A topic payload that is not valid JSON of the expected shape and ranges."""


Stamp = Tuple[int, int]
"""A ROS time as ``(sec, nanosec)``, exact (no float rounding)."""


def _check_stamp(name, value) -> Stamp:
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or not all(isinstance(part, int) and not isinstance(part, bool) for part in value)):
        raise PayloadError(f'{name} must be [sec, nanosec] integers, got {value!r}')
    sec, nanosec = value
    if not (0 <= sec < 2 ** 31 and 0 <= nanosec < 10 ** 9):
        raise PayloadError(f'{name} out of range: {value!r}')
    return int(sec), int(nanosec)


def _check_int(name, value, low, high) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise PayloadError(f'{name} must be an integer in [{low}, {high}], got {value!r}')
    return value


def _check_float(name, value, low=-math.inf, high=math.inf) -> float:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise PayloadError(f'{name} must be a number, got {value!r}')
    if not (math.isfinite(value) and low <= value <= high):
        raise PayloadError(f'{name} must be finite and in [{low}, {high}], got {value!r}')
    return float(value)


def _check_text(name, value, choices=None, max_length=4096) -> str:
    if not isinstance(value, str) or len(value) > max_length:
        raise PayloadError(f'{name} must be a string of at most {max_length} characters')
    if choices is not None and value not in choices:
        raise PayloadError(f'{name} must be one of {list(choices)}, got {value!r}')
    return value


def _parse(cls, text) -> dict:
    if not isinstance(text, str) or len(text.encode('utf-8', 'replace')) > MAX_PAYLOAD_BYTES:
        raise PayloadError(f'{cls.__name__} payload must be JSON text under '
                           f'{MAX_PAYLOAD_BYTES} bytes')
    try:
        data = json.loads(text, parse_constant=lambda name: math.nan)
    except ValueError as error:
        raise PayloadError(f'{cls.__name__} payload is not JSON: {error}') from None
    expected = {field.name for field in fields(cls)}
    if not isinstance(data, dict) or set(data) != expected:
        got = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise PayloadError(f'{cls.__name__} needs exactly the keys {sorted(expected)}, got {got}')
    return data


def _dump(payload) -> str:
    return json.dumps(asdict(payload), separators=(',', ':'), allow_nan=False)


@dataclass(frozen=True)
class Decision:
    """What the policy did at one control step."""

    scan_stamp: Stamp
    """Header stamp of the scan the action was computed from (the learner pairs them by it)."""

    action: int
    """Index into the action set."""

    probabilities: Tuple[float, ...]
    """``pi(a | s_t)`` over all actions under the weights that chose (sums to 1)."""

    value: float
    """The critic's ``V(s_t)``."""

    weights_version: str
    """Version of the weights that chose (checkpoint metadata ``version``)."""

    episode: int
    """Episode counter of the policy node (increments at each episode start)."""

    step: int
    """Control step within the episode, from 0."""

    episode_start: bool
    """True when the recurrent state was reset before this step."""

    greedy: bool
    """True when the most likely action was taken instead of a sample."""

    def to_json(self) -> str:
        """Serialise for a ``std_msgs/String``."""
        return _dump(self)

    @classmethod
    def from_json(cls, text) -> 'Decision':
        """Parse and validate; raises :class:`PayloadError`."""
        data = _parse(cls, text)
        probabilities = data['probabilities']
        if not isinstance(probabilities, list) or not 2 <= len(probabilities) <= 64:
            raise PayloadError('probabilities must be a list of 2 to 64 numbers')
        probabilities = tuple(_check_float('probability', p, 0.0, 1.0) for p in probabilities)
        if abs(sum(probabilities) - 1.0) > 1e-3:
            raise PayloadError(f'probabilities sum to {sum(probabilities)}, not 1')
        for name in ('episode_start', 'greedy'):
            if not isinstance(data[name], bool):
                raise PayloadError(f'{name} must be true or false')
        return cls(scan_stamp=_check_stamp('scan_stamp', data['scan_stamp']),
                   action=_check_int('action', data['action'], 0, len(probabilities) - 1),
                   probabilities=probabilities, value=_check_float('value', data['value']),
                   weights_version=_check_text('weights_version', data['weights_version'],
                                               max_length=256),
                   episode=_check_int('episode', data['episode'], 0, 2 ** 31),
                   step=_check_int('step', data['step'], 0, 2 ** 31),
                   episode_start=data['episode_start'], greedy=data['greedy'])


@dataclass(frozen=True)
class EpisodeEvent:
    """Start or end of an episode."""

    event: str
    """One of :data:`EPISODE_EVENTS`."""

    episode: int
    """Episode counter of the goal checker."""

    steps: int
    """Control steps since the episode started (0 for ``start``)."""

    stamp: Stamp
    """ROS time (sim time under ``use_sim_time``) of the event."""

    pose: Optional[Tuple[float, float, float]]
    """Robot ``(x, y, yaw)`` in the pose source's frame, or None when unknown."""

    @property
    def ends_episode(self) -> bool:
        """Whether this event ends an episode (everything but ``start``)."""
        return self.event != 'start'

    def to_json(self) -> str:
        """Serialise for a ``std_msgs/String``."""
        return _dump(self)

    @classmethod
    def from_json(cls, text) -> 'EpisodeEvent':
        """Parse and validate; raises :class:`PayloadError`."""
        data = _parse(cls, text)
        pose = data['pose']
        if pose is not None:
            if not isinstance(pose, list) or len(pose) != 3:
                raise PayloadError(f'pose must be null or [x, y, yaw], got {pose!r}')
            pose = tuple(_check_float('pose', value) for value in pose)
        return cls(event=_check_text('event', data['event'], EPISODE_EVENTS),
                   episode=_check_int('episode', data['episode'], 0, 2 ** 31),
                   steps=_check_int('steps', data['steps'], 0, 2 ** 31),
                   stamp=_check_stamp('stamp', data['stamp']), pose=pose)


@dataclass(frozen=True)
class WeightsUpdate:
    """A checkpoint the policy should load."""

    checkpoint: str
    """Absolute path of the checkpoint file on the policy's machine."""

    version: str
    """The checkpoint's version (must equal the version in its metadata)."""

    reason: str
    """One of :data:`WEIGHTS_REASONS`."""

    when: str
    """One of :data:`SWAP_WHEN`: at the next episode start (default) or at once."""

    def to_json(self) -> str:
        """Serialise for a ``std_msgs/String``."""
        return _dump(self)

    @classmethod
    def from_json(cls, text) -> 'WeightsUpdate':
        """Parse and validate; raises :class:`PayloadError`."""
        data = _parse(cls, text)
        return cls(checkpoint=_check_text('checkpoint', data['checkpoint']),
                   version=_check_text('version', data['version'], max_length=256),
                   reason=_check_text('reason', data['reason'], WEIGHTS_REASONS),
                   when=_check_text('when', data['when'], SWAP_WHEN))
