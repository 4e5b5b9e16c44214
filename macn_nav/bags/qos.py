"""Publishers' QoS as rosbag2 stores it (``offered_qos_profiles``) and as a player replays it."""

from dataclasses import dataclass
from typing import Iterable, List, Tuple

from macn_nav.bags.format import BagError, yaml_problem
import yaml

_INFINITE_DURATION = (9223372036, 854775807)
# What Foxy-era rmw implementations reported as 'infinite'; rosbag2 reads them as infinite too.
_FOXY_INFINITE_DURATIONS = ((2147483647, 4294967295), (2147483647, 2147483647))
_QOS_POLICY_NAMES = {
    'history': ('system_default', 'keep_last', 'keep_all', 'unknown'),
    'reliability': ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available'),
    'durability': ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available'),
    'liveliness': ('system_default', 'automatic', 'manual_by_node', 'manual_by_topic', 'unknown',
                   'best_available'),
}


@dataclass(frozen=True)
class QosOffer:
    """One publisher's offered QoS, with rmw's enum values (the same numbers rclpy uses)."""

    history: int = 1
    """1 keep_last, 2 keep_all (0 system default)."""

    depth: int = 10
    """Queue depth for keep_last."""

    reliability: int = 1
    """1 reliable, 2 best_effort."""

    durability: int = 2
    """1 transient_local, 2 volatile."""

    deadline: Tuple[int, int] = _INFINITE_DURATION
    """(sec, nsec); rmw reports 'none' as 9223372036 s 854775807 ns."""

    lifespan: Tuple[int, int] = _INFINITE_DURATION
    """(sec, nsec)."""

    liveliness: int = 1
    """1 automatic, 3 manual_by_topic."""

    liveliness_lease_duration: Tuple[int, int] = _INFINITE_DURATION
    """(sec, nsec)."""

    avoid_ros_namespace_conventions: bool = False
    """Whether the topic name skips ROS name mangling."""

    def to_dict(self) -> dict:
        """Return the mapping rosbag2 writes for metadata versions up to 8 (enums as integers)."""
        def duration(value):
            return {'sec': int(value[0]), 'nsec': int(value[1])}
        return {
            'history': self.history, 'depth': self.depth, 'reliability': self.reliability,
            'durability': self.durability, 'deadline': duration(self.deadline),
            'lifespan': duration(self.lifespan), 'liveliness': self.liveliness,
            'liveliness_lease_duration': duration(self.liveliness_lease_duration),
            'avoid_ros_namespace_conventions': self.avoid_ros_namespace_conventions,
        }

    @classmethod
    def from_dict(cls, entry: dict) -> 'QosOffer':
        """Parse one entry of ``offered_qos_profiles``; policies may be numbers or names."""
        def policy(name):
            value = entry.get(name, getattr(cls, name))
            if isinstance(value, str):
                names = _QOS_POLICY_NAMES[name]
                if value not in names:
                    raise BagError(f'unknown QoS {name} {value!r}')
                return names.index(value)
            return int(value)

        def duration(name):
            value = entry.get(name)
            if value is None:
                return _INFINITE_DURATION
            pair = int(value['sec']), int(value['nsec'])
            return _INFINITE_DURATION if pair in _FOXY_INFINITE_DURATIONS else pair
        return cls(
            history=policy('history'), depth=int(entry.get('depth', 0)),
            reliability=policy('reliability'), durability=policy('durability'),
            deadline=duration('deadline'), lifespan=duration('lifespan'),
            liveliness=policy('liveliness'),
            liveliness_lease_duration=duration('liveliness_lease_duration'),
            avoid_ros_namespace_conventions=bool(entry.get('avoid_ros_namespace_conventions')))

    def describe(self) -> str:
        """Short human form, e.g. ``reliable, volatile, keep_last 10``."""
        def name(policy, value):
            names = _QOS_POLICY_NAMES[policy]
            return names[value] if 0 <= value < len(names) else str(value)
        history = name('history', self.history)
        if self.history == 1:
            history += f' {self.depth}'
        return (f"{name('reliability', self.reliability)}, "
                f"{name('durability', self.durability)}, {history}")


def qos_offers_to_yaml(offers: Iterable[QosOffer]) -> str:
    """``offered_qos_profiles`` text as rosbag2 writes it ('' for no publishers)."""
    entries = [offer.to_dict() for offer in offers]
    if not entries:
        return ''
    return yaml.safe_dump(entries, sort_keys=False, default_flow_style=False).rstrip('\n')


def qos_offers_from_yaml(text: str) -> List[QosOffer]:
    """Parse ``offered_qos_profiles`` (either numeric or named enums); '' gives []."""
    if not text or not text.strip():
        return []
    try:
        entries = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise BagError(f'offered_qos_profiles is not YAML: {yaml_problem(error)}') from None
    try:
        return [QosOffer.from_dict(entry) for entry in entries or []]
    except (TypeError, KeyError, ValueError, AttributeError) as error:
        raise BagError(f'offered_qos_profiles is not rosbag2 QoS YAML: {error}') from error


def playback_qos(offers: List[QosOffer]) -> QosOffer:
    """
    Choose the QoS to replay a topic with: the recorded offer if all publishers agreed.

    Mixed offers give the default QoS.

    Like ``ros2 bag play``, history is reset to keep_last 10 (history does not affect matching).
    """
    compatible = {(o.reliability, o.durability, o.deadline, o.liveliness,
                   o.liveliness_lease_duration) for o in offers}
    if len(compatible) != 1:
        return QosOffer()
    first = offers[0]
    return QosOffer(reliability=first.reliability, durability=first.durability,
                    deadline=first.deadline, lifespan=first.lifespan,
                    liveliness=first.liveliness,
                    liveliness_lease_duration=first.liveliness_lease_duration)
