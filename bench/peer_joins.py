"""
Benchmark what new subscribers cost a real-time ``policy_node``: its ``cmd_vel`` periods.

A node that starts, idles ``--join-delay`` s and only then subscribes to one of the policy's
topics (``--topic``; as ``ros2 topic echo``, a recorder or a learner does) makes the policy open
a port to it. Over Fast DDS 2.14's shared memory that runs a port health check which can wait a
third of a second or more while it blocks the process's sends (eProsima/Fast-DDS#6535). Each
of ``--joins`` such nodes is started on ``--joiner-core`` while the probe (this process) feeds
the policy scans at 10 Hz and times its ``cmd_vel``; per join the longest period, and how many
joins stretched one past :data:`STALLED` ms. Two policies, one after the other in the same run:

- ``shared_memory``: the real-time policy with Fast DDS's transports (shared memory and UDP,
  as before ``placement.real_time`` chose UDP only), its sender thread kept out of real time;
- ``loopback_udp``: as ``placement.real_time`` starts it under LOCALHOST
  (``params/fastdds_loopback_udp.xml``, ``SYSTEM_DEFAULT`` discovery).

Run: ``AMENT_PREFIX_PATH=$PWD/.venv .venv/bin/python bench/peer_joins.py``. The last line is one
JSON object.
"""

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import control_latency  # noqa: E402, I100
from ros_harness import DomainLease, RosNode, shared_memory_files  # noqa: E402, I100

STALLED = 150.0
"""A ``cmd_vel`` period longer than this (ms) counts as a stall (10 Hz: 100 ms nominal)."""

SENDER_ONLY_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="sender_only" is_default_profile="true">
    <rtps>
      <builtin_controllers_sender_thread>
        <scheduling_policy>0</scheduling_policy>
        <priority>0</priority>
      </builtin_controllers_sender_thread>
    </rtps>
  </participant>
</profiles>
"""
"""The ``shared_memory`` arm's profile: Fast DDS's transports, the sender thread placed."""

JOINER = """
import sys, time
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('peer_joins_joiner')
time.sleep(float(sys.argv[1]))
node.create_subscription(String, sys.argv[2], lambda message: None, 10)
executor = rclpy.executors.SingleThreadedExecutor()
executor.add_node(node)
end = time.monotonic() + float(sys.argv[3])
while time.monotonic() < end:
    executor.spin_once(timeout_sec=0.05)
"""
"""A node that idles, then subscribes to ``argv[2]`` and spins ``argv[3]`` s."""


def measure(domain, args, arm, rng, spec):
    """Start the policy of ``arm``, then ``--joins`` joiners one after another; the figures."""
    from geometry_msgs.msg import Twist
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import LaserScan
    policy = control_latency.start_policy(domain, args.checkpoint, 'timer', args.policy_core,
                                          args.policy_fifo)
    shared = shared_memory_files(policy.process.pid)
    probe = RosNode(domain, name=f'peer_joins_probe_{arm}')
    arrivals = []
    probe.node.create_subscription(
        Twist, 'cmd_vel', lambda message: arrivals.append(time.perf_counter()), 10)
    scans = probe.node.create_publisher(LaserScan, 'scan', qos_profile_sensor_data)
    worst = []
    try:
        control_latency.drive_scans(probe, scans, spec, rng, 3.0)
        for _ in range(args.joins):
            first = len(arrivals)
            joiner = subprocess.Popen(control_latency.on_core(args.joiner_core, [
                sys.executable, '-c', JOINER, str(args.join_delay), args.topic, '2.0']))
            control_latency.drive_scans(probe, scans, spec, rng, args.join_delay + 3.0)
            joiner.wait()
            worst.append(float(np.diff(arrivals[first:]).max() * 1e3))
    finally:
        probe.close()
        policy.stop()
    periods = np.diff(arrivals[10:]) * 1e3
    stalled = [round(period, 1) for period in worst if period > STALLED]
    print(f'{arm}: {len(stalled)} of {args.joins} joins stalled cmd_vel past {STALLED:g} ms '
          f'({stalled}); longest period {max(worst):.1f} ms; shared-memory files {len(shared)}',
          flush=True)
    return {'joins': args.joins, 'stalled_joins': len(stalled), 'stalled_periods_ms': stalled,
            'longest_period_ms': round(max(worst), 1),
            'worst_period_per_join_ms': [round(period, 1) for period in worst],
            'jitter_ms_p99': round(float(np.percentile(np.abs(periods - 100.0), 99)), 3),
            'shared_memory_files': len(shared)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--checkpoint', default='')
    parser.add_argument('--joins', type=int, default=30)
    parser.add_argument('--join-delay', type=float, default=3.0,
                        help='seconds a joiner idles before it subscribes')
    parser.add_argument('--topic', default='macn/decision', help='what the joiners subscribe to')
    parser.add_argument('--seed', type=int, default=0)
    cores = sorted(os.sched_getaffinity(0))
    parser.add_argument('--policy-core', type=int, choices=cores, default=cores[0])
    parser.add_argument('--joiner-core', type=int, choices=cores, default=cores[-1])
    parser.add_argument('--policy-fifo', type=int, choices=range(1, 100), metavar='PRIO',
                        default=50, help='SCHED_FIFO priority of the policy node')
    args = parser.parse_args()
    os.sched_setaffinity(0, {args.policy_core})  # the probe beside the policy, as a driver
    from macn_nav.scan import ScanSpec
    spec, rng = ScanSpec(), np.random.default_rng(args.seed)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    lease = DomainLease()
    os.environ['ROS_DOMAIN_ID'] = str(lease.domain_id)
    results = {'benchmark': 'peer_joins', 'seed': args.seed, 'topic': args.topic,
               'join_delay_s': args.join_delay}
    with tempfile.TemporaryDirectory() as folder:
        profile = Path(folder) / 'sender_only.xml'
        profile.write_text(SENDER_ONLY_PROFILE)
        # A profiles file the environment names is kept by placement.real_time, as is.
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
        results['shared_memory'] = measure(lease.domain_id, args, 'shared_memory', rng, spec)
        del os.environ['FASTRTPS_DEFAULT_PROFILES_FILE']
        results['loopback_udp'] = measure(lease.domain_id, args, 'loopback_udp', rng, spec)
    print(json.dumps(results))


if __name__ == '__main__':
    main()
