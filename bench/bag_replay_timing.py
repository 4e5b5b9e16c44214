"""
Replay timing: how well ``macn_bag replay`` keeps a bag's inter-message intervals.

Writes a bag of ``--duration`` s with two topics at ``--hz`` each: ``/scan`` (100-beam
LaserScan, best-effort as a lidar driver offers it) and ``/cmd_vel`` (Twist, reliable),
``/cmd_vel`` offset by ``--offset-ms`` and every log time moved by a seeded uniform jitter of
up to ``--jitter-ms``, so the gaps are irregular. ``macn_bag replay --rate R`` plays it in a
subprocess; an in-process subscriber stamps each arrival (monotonic clock). Each message carries
its index, so arrivals are matched to log times even if the topics interleave differently.

The error of one interval is ``|(arrival[k+1] - arrival[k]) - (log[k+1] - log[k]) / R|`` over
consecutive messages in log order (both received); p50, p99 and max are reported, with the
player's own lateness line. The issue's goal: p99 <= 5 ms at rate 1.0 over a 10 s bag. DDS stays
on loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) in a leased, unique
``ROS_DOMAIN_ID``. The last output line is one JSON object.

Run from the repository root::

    AMENT_PREFIX_PATH=$PWD/.venv .venv/bin/python bench/bag_replay_timing.py [--seed 0]
"""

import argparse
import importlib.util
import json
import os
from pathlib import Path
import sys
import tempfile
import time

from geometry_msgs.msg import Twist
from macn_nav.bags import BagWriter, QosOffer, topic_info_for
import numpy as np
from rclpy.qos import qos_profile_sensor_data, QoSProfile
from rclpy.serialization import serialize_message
from sensor_msgs.msg import LaserScan

SECOND_NS = 1_000_000_000
BAG_START_NS = 10 * SECOND_NS
BEST_EFFORT = 2


def load_ros_harness():
    """Import ``test/ros_harness.py`` (domain leases, node processes) from this checkout."""
    path = Path(__file__).resolve().parents[1] / 'test' / 'ros_harness.py'
    spec = importlib.util.spec_from_file_location('ros_harness', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def write_bag(directory: Path, args) -> list:
    """Write the timing bag; return the log times (ns) by message index."""
    rng = np.random.default_rng(args.seed)
    period_ns = round(SECOND_NS / args.hz)
    count = round(args.duration * args.hz)
    jitter_ns = round(args.jitter_ms * 1e6)
    offset_ns = round(args.offset_ms * 1e6)
    scheduled = []
    for tick in range(count):
        base = BAG_START_NS + tick * period_ns
        scheduled += [('/scan', base), ('/cmd_vel', base + offset_ns)]
    jitter = rng.integers(-jitter_ns, jitter_ns + 1, size=len(scheduled))
    messages = sorted(((log_time + int(shift), topic)
                       for (topic, log_time), shift in zip(scheduled, jitter)))
    scan = LaserScan(ranges=rng.uniform(0.02, 5.6, size=100).astype(np.float32).tolist())
    with BagWriter(directory) as writer:
        writer.add_topic(topic_info_for('/scan', 'sensor_msgs/msg/LaserScan',
                                        [QosOffer(reliability=BEST_EFFORT)]))
        writer.add_topic(topic_info_for('/cmd_vel', 'geometry_msgs/msg/Twist', [QosOffer()]))
        for index, (log_time, topic) in enumerate(messages):
            if topic == '/scan':
                scan.header.stamp.sec = index  # the index travels in the message
                writer.write(topic, serialize_message(scan), log_time)
            else:
                writer.write(topic, serialize_message(twist_with_index(index)), log_time)
    return [log_time for log_time, _ in messages]


def twist_with_index(index: int) -> Twist:
    """Return a Twist that carries ``index`` in ``linear.z`` (unused by a ground robot)."""
    twist = Twist()
    twist.linear.z = float(index)
    return twist


def percentile(sorted_values, fraction: float) -> float:
    """Return the nearest-rank percentile of an ascending list."""
    return sorted_values[min(len(sorted_values) - 1, int(fraction * len(sorted_values)))]


def main():
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--duration', type=float, default=10.0, help='bag length, seconds')
    parser.add_argument('--hz', type=float, default=10.0, help='rate of each topic')
    parser.add_argument('--offset-ms', type=float, default=37.0, help='/cmd_vel after /scan')
    parser.add_argument('--jitter-ms', type=float, default=10.0, help='max log-time jitter')
    parser.add_argument('--seed', type=int, default=0, help='seed of the jitter and ranges')
    parser.add_argument('--rate', type=float, default=1.0, help='replay --rate')
    args = parser.parse_args()
    if args.duration <= 0 or args.hz <= 0 or args.rate <= 0 or args.jitter_ms < 0:
        parser.error('--duration, --hz and --rate must be > 0, --jitter-ms >= 0')

    harness = load_ros_harness()
    lease = harness.DomainLease()
    os.environ.update(ROS_DOMAIN_ID=str(lease.domain_id),
                      ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    os.environ.pop('ROS_STATIC_PEERS', None)
    with tempfile.TemporaryDirectory(prefix='bag_replay_') as scratch:
        bag = Path(scratch) / 'timing'
        log_times = write_bag(bag, args)
        arrivals = {}
        node = harness.RosNode(lease.domain_id, name='replay_timing_probe')
        node.node.create_subscription(
            LaserScan, '/scan',
            lambda m: arrivals.setdefault(m.header.stamp.sec, time.monotonic()),
            qos_profile_sensor_data)
        node.node.create_subscription(
            Twist, '/cmd_vel',
            lambda m: arrivals.setdefault(round(m.linear.z), time.monotonic()),
            QoSProfile(depth=100))
        player = harness.NodeProcess(
            [sys.executable, '-m', 'macn_nav.cli.bag', 'replay', str(bag), '--rate',
             str(args.rate), '--wait-for-subscribers', '20'], lease.domain_id, name='player')
        bag_seconds = (log_times[-1] - log_times[0]) / 1e9 / args.rate
        node.spin_until(lambda: len(arrivals) == len(log_times) or not player.running(),
                        timeout=bag_seconds + 60.0)
        # The player prints its lateness line on exiting by itself; SIGINT would skip it.
        node.spin_until(lambda: not player.running(), timeout=30.0)
        player.stop()
        node.close()
    lease.close()

    played = player.search(r'played (\d+) messages; lateness p99 ([\d.]+) ms, max ([\d.]+) ms')
    if played is None:
        raise SystemExit(f'the player did not finish:\n{player.log()}')
    error_by_interval = {
        k: abs((arrivals[k + 1] - arrivals[k])
               - (log_times[k + 1] - log_times[k]) / 1e9 / args.rate)
        for k in range(len(log_times) - 1) if k in arrivals and k + 1 in arrivals}
    if not error_by_interval:
        raise SystemExit(f'too few messages arrived ({len(arrivals)}):\n{player.log()}')
    errors = sorted(error_by_interval.values())
    worst = sorted(error_by_interval, key=error_by_interval.get, reverse=True)[:3]
    figures = {
        'inter_message_error_p50_ms': round(percentile(errors, 0.50) * 1e3, 3),
        'inter_message_error_p99_ms': round(percentile(errors, 0.99) * 1e3, 3),
        'inter_message_error_max_ms': round(errors[-1] * 1e3, 3),
        'player_lateness_p99_ms': float(played.group(2)),
        'player_lateness_max_ms': float(played.group(3)),
        'messages_in_bag': len(log_times),
        'messages_played': int(played.group(1)),
        'messages_received': len(arrivals),
        'intervals_measured': len(errors),
        'worst_intervals': ' '.join(f'{k}->{k + 1}' for k in worst),
    }
    print(player.log().strip())
    for name, value in figures.items():
        print(f'{name:28s} {value:>10}')
    figures.update(bag_duration_s=round((log_times[-1] - log_times[0]) / 1e9, 3), hz=args.hz,
                   offset_ms=args.offset_ms, jitter_ms=args.jitter_ms, seed=args.seed,
                   rate=args.rate, goal_p99_ms=5.0)
    print(json.dumps(figures))


if __name__ == '__main__':
    main()
