"""
Record ROS topics into a rosbag2-compatible MCAP bag (``macn_bag record``).

Subscriptions are generic: messages arrive serialized (``raw=True``) and go to
:class:`macn_nav.bags.BagWriter` untouched, so any installed message type can be recorded.
Topics are discovered while recording; each is subscribed once a publisher exists, with a QoS that
matches every publisher seen (as rosbag2 does), and the publishers' offered QoS is stored.
SIGINT or SIGTERM closes the bag cleanly (``metadata.yaml`` written); after SIGKILL every finished
chunk stays readable (``macn_bag check`` writes a repaired copy).
"""

from dataclasses import dataclass
import importlib
import sys
from typing import List, Optional, Sequence

from macn_nav.bags import (
    BagError, BagWriter, DEFAULT_TOPICS, normalize_type, QosOffer, RECORDER_NODE, topic_info_for,
    WriterOptions)
from macn_nav.nodes.qos import DECISION_DEPTH
from macn_nav.nodes.runner import flagging_signals, spin_until_stopped
import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy)
from rclpy.signals import SignalHandlerOptions

_INFINITE_NS = 9223372036854775807


def message_class(type_name: str):
    """Import an installed interface class by name: ``sensor_msgs/msg/LaserScan`` -> class."""
    package, kind, name = normalize_type(type_name).split('/')
    try:
        return getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ImportError, AttributeError) as error:
        raise BagError(f'{type_name} is not installed ({error})') from error


def _duration_pair(duration: Duration):
    nanoseconds = duration.nanoseconds
    return divmod(nanoseconds, 1_000_000_000) if nanoseconds else (0, 0)


def offer_from_qos(profile: QoSProfile) -> QosOffer:
    """Turn an rclpy QoS profile (e.g. a publisher's, from graph info) into a bag offer."""
    return QosOffer(
        history=int(profile.history), depth=int(profile.depth),
        reliability=int(profile.reliability), durability=int(profile.durability),
        deadline=_duration_pair(profile.deadline), lifespan=_duration_pair(profile.lifespan),
        liveliness=int(profile.liveliness),
        liveliness_lease_duration=_duration_pair(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def qos_from_offer(offer: QosOffer) -> QoSProfile:
    """Turn a recorded offer into an rclpy profile; 'infinite' durations stay unspecified."""
    def duration(pair):
        nanoseconds = pair[0] * 1_000_000_000 + pair[1]
        return Duration() if nanoseconds >= _INFINITE_NS else Duration(nanoseconds=nanoseconds)
    history = HistoryPolicy(offer.history)
    return QoSProfile(
        history=history, depth=max(offer.depth, 1),
        reliability=ReliabilityPolicy(offer.reliability),
        durability=DurabilityPolicy(offer.durability),
        deadline=duration(offer.deadline), lifespan=duration(offer.lifespan),
        liveliness=LivelinessPolicy(offer.liveliness),
        liveliness_lease_duration=duration(offer.liveliness_lease_duration),
        avoid_ros_namespace_conventions=offer.avoid_ros_namespace_conventions)


def subscription_qos(offers: Sequence[QosOffer], depth: int) -> QoSProfile:
    """Request that matches every offer: reliable/transient_local only if all offer it."""
    reliable = all(o.reliability == int(ReliabilityPolicy.RELIABLE) for o in offers)
    latched = all(o.durability == int(DurabilityPolicy.TRANSIENT_LOCAL) for o in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


@dataclass(frozen=True)
class RecordConfig:
    """What to record and where."""

    output: str
    """Bag directory to create (must not exist or be empty)."""

    topics: Sequence[str] = DEFAULT_TOPICS
    """Topics to record; ignored when ``all_topics``."""

    all_topics: bool = False
    """Record every topic that appears (except ROS's own /rosout and /parameter_events)."""

    writer: WriterOptions = WriterOptions()
    """File layout: compression, chunking, splitting."""

    discovery_period_s: float = 0.2
    """How often the ROS graph is checked for new topics and publishers."""

    queue_depth: int = DECISION_DEPTH
    """Subscription history depth (keep_last), so bursts are not dropped: as deep as the
    policy's decision history (:data:`~macn_nav.nodes.qos.DECISION_DEPTH`), so a recorder
    that falls behind for seconds still gets every decision."""


class BagRecorder(Node):
    """Subscribes to the chosen topics as they appear and writes what arrives."""

    def __init__(self, config: RecordConfig, writer: Optional[BagWriter] = None):
        super().__init__(RECORDER_NODE)
        self.config = config
        self.writer = writer or BagWriter(config.output, config.writer)
        self.wanted = {name if name.startswith('/') else f'/{name}' for name in config.topics}
        self.unrecordable: set = set()
        self.create_timer(config.discovery_period_s, self.discover)

    def _wanted(self, name: str) -> bool:
        if self.config.all_topics:
            return name not in ('/rosout', '/parameter_events')
        return name in self.wanted

    def discover(self):
        """Subscribe to every wanted topic that now has a publisher."""
        for name, types in self.get_topic_names_and_types():
            if not self._wanted(name) or name in self.writer.topics or name in self.unrecordable:
                continue
            publishers = self.get_publishers_info_by_topic(name)
            if not publishers:
                continue
            type_name = types[0]
            offers = [offer_from_qos(info.qos_profile) for info in publishers]
            try:
                msg_type = message_class(type_name)
                self.writer.add_topic(topic_info_for(name, type_name, offers))
            except BagError as error:
                self.unrecordable.add(name)
                print(f'cannot record {name}: {error}', flush=True)
                continue
            self.create_subscription(
                msg_type, name, self._writer_callback(name),
                subscription_qos(offers, self.config.queue_depth), raw=True)
            print(f'subscribed to {name} [{type_name}]', flush=True)

    def _writer_callback(self, name: str):
        def write(data: bytes, info):
            self.writer.write(name, data, self.get_clock().now().nanoseconds,
                              info.get('source_timestamp') or None)
        return write


def record(config: RecordConfig, args: Optional[List[str]] = None) -> int:
    """Record until SIGINT/SIGTERM; returns the exit code."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        recorder = BagRecorder(config)
    except BagError as error:
        print(f'macn_bag record: {error}', file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    print(f'recording to {recorder.writer.directory}', flush=True)
    try:
        # The flag, not a raising handler: an exception raised inside a raw subscription's
        # callback would kill the recorder with a traceback (see flagging_signals).
        with flagging_signals() as stop:
            spin_until_stopped(recorder, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        metadata = recorder.writer.close()
        recorder.destroy_node()
        rclpy.try_shutdown()
    print(f'closed {config.output}: {metadata.message_count} messages in '
          f'{len(metadata.files)} file(s)', flush=True)
    return 0
