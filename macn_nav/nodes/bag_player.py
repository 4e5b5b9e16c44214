"""
Play a bag back onto ROS topics (``macn_bag replay``): ours and rosbag2's, MCAP or sqlite3.

Messages are published serialized, exactly as recorded, with the recorded QoS (like
``ros2 bag play``), at their original spacing scaled by ``--rate``; optionally looping, from an
offset, with topics remapped and the bag time on ``/clock``. Timing comes from
:func:`macn_nav.bags.replay_schedule`; this node only publishes.

Starting without losing the first messages (``--wait-for-subscribers S``, default 5 s). A
publisher that counts a subscription has matched it, but DDS matching is two-sided: the
subscriber's participant matches the publisher only once it has processed the publisher's
discovery announcement, and drops what arrives before; a best-effort sample is then lost for
good. (Measured: with the subscriber's process starved, message 1 arrived before that half of
the match, and was lost, in 11 of 16 runs; in 0 of 16 with this wait.) So the first message goes
out only after

1. every played topic has a matched subscription, and
2. every node that owns a subscription to a played topic (or ``/clock``) has answered a request
   to its ``get_parameters`` service (every rclpy and rclcpp node serves one by default), sent
   by a client created after all the player's publishers,

or S seconds have passed.

One participant's endpoint announcements reach another reliably and in order (SEDP, one reliable
writer per participant), so an answer shows that the subscriber's participant has processed the
announcement of every player publisher, and so has matched it, and that the node spins. Every
subscription matched at the start then receives message 1: a reliable one by the reliable protocol
(resent until acknowledged while the publisher's keep_last 10 history holds it), a best-effort one
unless the sample is lost in transport or overwritten in the subscriber's own history before it
is taken. Waiting for the acknowledgement of message 1 would prove receipt by reliable
subscribers, but it comes with Fast DDS's periodic heartbeat (2.6 s after a publish, measured):
playback would stall that long at its start.

Limits: there is no such evidence for a node without parameter services
(``start_parameter_services`` off), for a plain DDS reader, or for a node that does not spin
within S; the player names them and plays anyway. A subscriber that appears later gets what is
published after it matched. ``--wait-for-subscribers 0`` waits for nothing.
"""

import dataclasses
import sys
import time
from typing import Dict, List, Optional, Tuple

from builtin_interfaces.msg import Time
from macn_nav.bags import (
    BagError, BagIndex, BagReader, CLOCK_TOPIC, playback_qos, qos_offers_from_yaml,
    replay_schedule, ReplayEvent, ReplayOptions, ReplayStats, run_replay)
from macn_nav.nodes.bag_recorder import message_class, qos_from_offer
from macn_nav.nodes.runner import stopping_on_signals, StopRequested
from rcl_interfaces.srv import GetParameters
import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

ACK_TIMEOUT_S = 5.0
"""How long a finished playback waits for reliable subscribers to acknowledge everything."""

BEST_EFFORT_LINGER_S = 0.3
"""Seconds the player stays up after the last message (best-effort topics get no acks)."""

_POLL_S = 0.02
"""How often a wait re-checks its condition."""

_UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'
"""rmw's node name for an endpoint whose node is not (yet) known."""

Publication = Tuple[str, type, QoSProfile]
"""Where a recorded topic is played: output topic, message class, QoS."""


def playable_topics(index: BagIndex, options: ReplayOptions
                    ) -> Tuple[Dict[str, Publication], Dict[str, str]]:
    """Split the topics to play into those that can be (with how) and those that cannot (why)."""
    wanted = set(options.topics) if options.topics else None
    playable, skipped = {}, {}
    for name, topic in index.topics.items():
        if wanted is not None and name not in wanted:
            continue
        output = options.remap.get(name, name)
        if options.clock_hz and output == CLOCK_TOPIC:
            skipped[name] = f'--clock replaces the recorded {CLOCK_TOPIC}'
            continue
        try:
            qos = qos_from_offer(playback_qos(qos_offers_from_yaml(topic.offered_qos_profiles)))
            playable[name] = (output, message_class(topic.type_name), qos)
        except BagError as error:
            skipped[name] = str(error)
    return playable, skipped


class BagPlayer(Node):
    """Owns one publisher per played topic (and /clock); publishes scheduled events."""

    def __init__(self, playable: Dict[str, Publication], clock: bool):
        super().__init__('macn_bag_player')
        self.publishers_by_topic = {
            output: self.create_publisher(msg_type, output, qos)
            for output, msg_type, qos in playable.values()}
        self.clock_publisher = self.create_publisher(Clock, CLOCK_TOPIC, 10) if clock else None

    def wait_for_subscribers(self, timeout_s: float) -> List[str]:
        """
        Wait until the subscribers are ready for message 1 (the module docstring says how).

        Returns what is not ready when ``timeout_s`` ran out: topics, nodes.
        """
        deadline = time.monotonic() + timeout_s
        publishers = self.publishers_by_topic
        clients, answers, nodes = {}, {}, []
        while rclpy.ok(context=self.context):
            nodes = self._subscriber_nodes()
            for name in nodes:
                if name not in clients and not name.endswith(_UNKNOWN_NODE):
                    clients[name] = self.create_client(GetParameters, f'{name}/get_parameters')
            # A request sent before the client matched the service could be lost: wait for it.
            for name, client in clients.items():
                if name not in answers and client.service_is_ready():
                    answers[name] = client.call_async(GetParameters.Request())
            answered = [name for name in nodes if name in answers and answers[name].done()]
            matched = all(publisher.get_subscription_count() for publisher in publishers.values())
            if (matched and len(answered) == len(nodes)) or time.monotonic() >= deadline:
                break
            rclpy.spin_once(self, timeout_sec=_POLL_S)
        for client in clients.values():
            self.destroy_client(client)
        unready = [f'{topic} has no subscriber' for topic, publisher in publishers.items()
                   if not publisher.get_subscription_count()]
        return unready + [
            'a subscriber without a known ROS node' if name.endswith(_UNKNOWN_NODE)
            else f'node {name} did not answer'
            for name in nodes if not (name in answers and answers[name].done())]

    def _subscriber_nodes(self) -> List[str]:
        """Fully qualified names of the nodes subscribed to what this player publishes."""
        topics = list(self.publishers_by_topic) + ([CLOCK_TOPIC] if self.clock_publisher else [])
        names = set()
        for topic in topics:
            for info in self.get_subscriptions_info_by_topic(topic):
                namespace = info.node_namespace.rstrip('/')
                names.add(f'{namespace}/{info.node_name}')
        return sorted(names)

    def wait_for_all_acked(self, timeout_s: float) -> bool:
        """Wait until reliable subscribers acknowledged everything, so exiting loses nothing."""
        deadline = time.monotonic() + timeout_s
        acked = True
        for publisher in self.publishers_by_topic.values():
            remaining = max(0.0, deadline - time.monotonic())
            acked = publisher.wait_for_all_acked(Duration(seconds=remaining)) and acked
        return acked

    def publish(self, event: ReplayEvent):
        """Publish one scheduled message or clock tick."""
        if event.message is None:
            seconds, nanoseconds = divmod(event.bag_time, 1_000_000_000)
            self.clock_publisher.publish(Clock(clock=Time(sec=seconds, nanosec=nanoseconds)))
            return
        self.publishers_by_topic[event.topic].publish(event.message.data)


def summary(stats: ReplayStats, skipped: Dict[str, str], counts: Dict[str, int]) -> str:
    """One line: what was published, per topic, and which recorded topics were not, and why."""
    late = sorted(stats.lateness) or [0.0]
    p99 = late[min(len(late) - 1, int(0.99 * len(late)))]
    per_topic = ', '.join(f'{topic} {count}' for topic, count in sorted(stats.counts.items()))
    line = (f'played {stats.published} messages; lateness p99 {p99 * 1e3:.2f} ms, max '
            f'{late[-1] * 1e3:.2f} ms; per topic: {per_topic or "none"}')
    if skipped:
        line += '; not played: ' + ', '.join(
            f'{topic} ({counts.get(topic, 0)} messages: {reason})'
            for topic, reason in skipped.items())
    return line


def play(bag: str, options: ReplayOptions, args: Optional[List[str]] = None) -> int:
    """Play ``bag`` until its end (or SIGINT/SIGTERM); returns the exit code."""
    try:
        reader = BagReader(bag)
        index = reader.index()
        unknown = sorted(set(options.topics) - set(index.topics))
        if unknown:
            raise BagError(f'{bag} has no topic {", ".join(unknown)}')
        playable, skipped = playable_topics(index, options)
        if not playable:
            raise BagError(f'{bag}: no topic can be played (' + '; '.join(
                f'{topic}: {reason}' for topic, reason in skipped.items()) + ')')
    except BagError as error:
        print(f'macn_bag replay: {error}', file=sys.stderr, flush=True)
        return 2
    for problem in index.all_problems:
        print(f'warning: {problem}', flush=True)
    for topic, reason in skipped.items():
        print(f'not playing {topic}: {reason}', flush=True)
    # The schedule holds only what is published, so the counts say what subscribers got.
    options = dataclasses.replace(options, topics=tuple(playable))
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    player = BagPlayer(playable, clock=bool(options.clock_hz))
    try:
        with stopping_on_signals():
            stats = _play_scheduled(player, bag, reader, options)
    except (StopRequested, KeyboardInterrupt):
        stats = None
    finally:
        player.destroy_node()
        rclpy.try_shutdown()
    if stats is not None:
        print(summary(stats, skipped, index.counts), flush=True)
    return 0


def _play_scheduled(player: BagPlayer, bag: str, reader: BagReader, options: ReplayOptions):
    """Wait for the subscribers, publish the schedule, let the last messages leave; the stats."""
    if options.wait_for_subscribers_s:
        unready = player.wait_for_subscribers(options.wait_for_subscribers_s)
        if unready:
            print(f'playing anyway after {options.wait_for_subscribers_s} s: '
                  f'{"; ".join(unready)}', flush=True)
    print(f'playing {bag}', flush=True)
    stats = run_replay(replay_schedule(reader, options), player.publish,
                       should_stop=lambda: not rclpy.ok(context=player.context))
    if rclpy.ok(context=player.context) and not player.wait_for_all_acked(ACK_TIMEOUT_S):
        print(f'not every message was acknowledged within {ACK_TIMEOUT_S} s', flush=True)
    # Best-effort samples have no acknowledgement: give the last ones time to leave before
    # the participant is destroyed, or a subscriber can miss the end of the bag.
    time.sleep(BEST_EFFORT_LINGER_S)
    return stats
