"""
Play a bag back onto ROS topics (``macn_bag replay``): ours and rosbag2's, MCAP or sqlite3.

Messages are published serialized, exactly as recorded, with the recorded QoS (like
``ros2 bag play``), at their original spacing scaled by ``--rate``; optionally looping, from an
offset, with topics remapped and the bag time on ``/clock``. Timing comes from
:func:`macn_nav.bags.replay_schedule`; this node only publishes.
"""

import sys
import time
from typing import List, Optional

from builtin_interfaces.msg import Time
from macn_nav.bags import (
    BagError, BagReader, CLOCK_TOPIC, playback_qos, qos_offers_from_yaml, replay_schedule,
    ReplayEvent, ReplayOptions, run_replay)
from macn_nav.nodes.bag_recorder import message_class, qos_from_offer
import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

ACK_TIMEOUT_S = 5.0
"""How long a finished playback waits for reliable subscribers to acknowledge everything."""


BEST_EFFORT_LINGER_S = 0.3
"""Seconds the player stays up after the last message (best-effort topics get no acks)."""


class BagPlayer(Node):
    """Owns one publisher per played topic (and /clock); publishes scheduled events."""

    def __init__(self, reader: BagReader, options: ReplayOptions):
        super().__init__('macn_bag_player')
        self.publishers_by_topic = {}
        wanted = set(options.topics) if options.topics else None
        for name, topic in reader.index().topics.items():
            if wanted is not None and name not in wanted:
                continue
            try:
                msg_type = message_class(topic.type_name)
                qos = qos_from_offer(playback_qos(qos_offers_from_yaml(
                    topic.offered_qos_profiles)))
            except BagError as error:
                print(f'skipping {name}: {error}', flush=True)
                continue
            output = options.remap.get(name, name)
            if options.clock_hz and output == CLOCK_TOPIC:
                print(f'not replaying the recorded {CLOCK_TOPIC}: --clock replaces it', flush=True)
                continue
            self.publishers_by_topic[output] = self.create_publisher(msg_type, output, qos)
        self.clock_publisher = (self.create_publisher(Clock, CLOCK_TOPIC, 10)
                                if options.clock_hz else None)

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Wait until every publisher is matched, so nothing is published into the void."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and rclpy.ok(context=self.context):
            if all(p.get_subscription_count() > 0 for p in self.publishers_by_topic.values()):
                return True
            time.sleep(0.05)
        return False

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
        publisher = self.publishers_by_topic.get(event.topic)
        if publisher is not None:
            publisher.publish(event.message.data)


def run(bag: str, options: ReplayOptions, wait_for_subscribers_s: float = 0.0,
        args: Optional[List[str]] = None) -> int:
    """Play ``bag`` until its end (or SIGINT/SIGTERM); returns the exit code."""
    try:
        reader = BagReader(bag)
        index = reader.index()
        for problem in index.all_problems:
            print(f'warning: {problem}', flush=True)
        unknown = sorted(set(options.topics) - set(index.topics))
        if unknown:
            raise BagError(f'{bag} has no topic {", ".join(unknown)}')
    except BagError as error:
        print(f'macn_bag replay: {error}', file=sys.stderr, flush=True)
        return 2
    rclpy.init(args=args)
    player = BagPlayer(reader, options)
    try:
        if wait_for_subscribers_s and not player.wait_for_subscribers(wait_for_subscribers_s):
            print('not every topic has a subscriber; playing anyway', flush=True)
        print(f'playing {bag}', flush=True)
        stats = run_replay(replay_schedule(reader, options), player.publish,
                           should_stop=lambda: not rclpy.ok(context=player.context))
        if rclpy.ok(context=player.context) and not player.wait_for_all_acked(ACK_TIMEOUT_S):
            print(f'not every message was acknowledged within {ACK_TIMEOUT_S} s', flush=True)
        # Best-effort samples have no acknowledgement: give the last ones time to leave before
        # the participant is destroyed, or a subscriber can miss the end of the bag.
        time.sleep(BEST_EFFORT_LINGER_S)
    except KeyboardInterrupt:
        stats = None
    finally:
        player.destroy_node()
        rclpy.try_shutdown()
    if stats is not None:
        late = sorted(stats.lateness) or [0.0]
        p99 = late[min(len(late) - 1, int(0.99 * len(late)))]
        print(f'played {stats.published} messages; lateness p99 {p99 * 1e3:.2f} ms, '
              f'max {late[-1] * 1e3:.2f} ms', flush=True)
    return 0
