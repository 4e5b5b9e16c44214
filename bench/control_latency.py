"""
Benchmark ``policy_node`` end to end over loopback DDS: scan -> decision latency, period jitter.

1. Latency (``control_mode: scan``): publish ``--scans`` scans at ``--scan-rate`` Hz and time
   each one from ``publish()`` to the arrival of the decision that names its stamp (the decision
   and its ``cmd_vel`` go out together), p50 / p99 / max.
2. Jitter (``control_mode: timer``, 10 Hz): scans at 10 Hz for ``--periods`` control periods;
   the deviation of each ``cmd_vel`` inter-arrival time from 100 ms, p50 / p99 / max.
3. Inference share: the node's own ``inference_ms_p50`` (``/diagnostics``) over the period.

Run: ``AMENT_PREFIX_PATH=$PWD/.venv .venv/bin/python bench/control_latency.py`` (add
``--checkpoint PATH``; default: the shipped circuit weights). The last line is one JSON object.
"""

import argparse
import json
import os
from pathlib import Path
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))
from ros_harness import DomainLease, NodeProcess, RosNode  # noqa: E402, I100


def scan_message(spec, stamp_ns, rng):
    from sensor_msgs.msg import LaserScan
    scan = LaserScan()
    scan.header.stamp.sec, scan.header.stamp.nanosec = divmod(stamp_ns, 10 ** 9)
    scan.angle_min, scan.angle_increment = spec.angle_min, spec.increment
    scan.angle_max = spec.angle_min + (spec.beams - 1) * spec.increment
    scan.range_min, scan.range_max = spec.range_min, spec.range_max
    scan.ranges = rng.uniform(0.3, 5.0, spec.beams).tolist()
    return scan


def start_policy(domain, checkpoint, mode):
    argv = [sys.executable, '-m', 'macn_nav.nodes.policy_node', '--ros-args', '-p',
            f'control_mode:={mode}']
    if checkpoint:
        argv += ['-p', f'checkpoint:={checkpoint}']
    node = NodeProcess(argv, domain, name=f'policy_node ({mode})')
    node.wait_for_line('policy ready', timeout=60.0)
    return node


def measure_latency(probe, spec, count, rate, rng):
    from macn_nav.events import Decision, DECISION_TOPIC
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import LaserScan
    from std_msgs.msg import String
    arrivals = {}

    def on_decision(message):
        decision = Decision.from_json(message.data)
        arrivals[decision.scan_stamp] = time.perf_counter()

    probe.node.create_subscription(String, DECISION_TOPIC, on_decision, 100)
    publisher = probe.node.create_publisher(LaserScan, 'scan', qos_profile_sensor_data)
    probe.spin_until(lambda: publisher.get_subscription_count() > 0, timeout=20.0)
    sent = {}
    for index in range(count + 20):
        stamp_ns = 10 ** 18 + index * 10 ** 6
        scan = scan_message(spec, stamp_ns, rng)
        sent_at = time.perf_counter()
        publisher.publish(scan)
        if index >= 20:  # the first scans warm up discovery and torch
            sent[divmod(stamp_ns, 10 ** 9)] = sent_at
        probe.spin_for(1.0 / rate)
    probe.spin_for(0.5)
    latencies = [arrivals[stamp] - sent_at for stamp, sent_at in sent.items()
                 if stamp in arrivals]
    return np.array(latencies) * 1e3, len(sent) - len(latencies)


def measure_jitter(probe, spec, periods, rng):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Twist
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import LaserScan
    arrivals, inference = [], []
    probe.node.create_subscription(Twist, 'cmd_vel',
                                   lambda message: arrivals.append(time.perf_counter()), 10)

    def on_diagnostics(array):
        for status in array.status:
            values = {pair.key: pair.value for pair in status.values}
            if 'inference_ms_p50' in values and values.get('command_rate_hz') != '0':
                inference.append(float(values['inference_ms_p50']))

    probe.node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    publisher = probe.node.create_publisher(LaserScan, 'scan', qos_profile_sensor_data)
    deadline = time.perf_counter() + 1.0 + periods * 0.1
    next_scan = time.perf_counter()
    while time.perf_counter() < deadline:
        if time.perf_counter() >= next_scan:
            publisher.publish(scan_message(spec, time.time_ns(), rng))
            next_scan += 0.1
        probe.executor.spin_once(timeout_sec=0.002)
    gaps = np.diff(np.array(arrivals[10:])) * 1e3
    return np.abs(gaps - 100.0), np.array(inference[1:] or inference)


def percentiles(values):
    return {'p50': round(float(np.percentile(values, 50)), 3),
            'p99': round(float(np.percentile(values, 99)), 3),
            'max': round(float(values.max()), 3)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--checkpoint', default='')
    parser.add_argument('--scans', type=int, default=1000)
    parser.add_argument('--scan-rate', type=float, default=50.0)
    parser.add_argument('--periods', type=int, default=300)
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args()
    from macn_nav.scan import ScanSpec
    spec, rng = ScanSpec(), np.random.default_rng(args.seed)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    lease = DomainLease()
    os.environ['ROS_DOMAIN_ID'] = str(lease.domain_id)
    results = {'benchmark': 'control_latency', 'seed': args.seed}
    for mode in ('scan', 'timer'):
        policy = start_policy(lease.domain_id, args.checkpoint, mode)
        probe = RosNode(lease.domain_id, name=f'latency_probe_{mode}')
        try:
            if mode == 'scan':
                latency, lost = measure_latency(probe, spec, args.scans, args.scan_rate, rng)
                results['latency_ms'] = percentiles(latency)
                results['scans'], results['lost'] = len(latency), lost
                print(f'scan -> decision latency over {len(latency)} scans at '
                      f'{args.scan_rate:g} Hz: {results["latency_ms"]} ms; lost {lost}')
            else:
                jitter, inference = measure_jitter(probe, spec, args.periods, rng)
                results['period_jitter_ms'] = percentiles(jitter)
                share = float(np.median(inference)) / 100.0 if inference.size else float('nan')
                results['inference_ms_p50'] = round(float(np.median(inference)), 3)
                results['inference_share_of_period'] = round(share, 4)
                print(f'cmd_vel period jitter over {jitter.size} periods: '
                      f'{results["period_jitter_ms"]} ms; inference p50 '
                      f'{results["inference_ms_p50"]} ms = {share:.2%} of the 100 ms period')
        finally:
            probe.close()
            policy.stop()
    print(json.dumps(results))


if __name__ == '__main__':
    main()
