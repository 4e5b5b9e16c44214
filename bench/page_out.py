"""
Benchmark a real-time ``policy_node`` whose memory the kernel pages out: faults, late commands.

Linux reclaims pages a process has not touched for a while (swap, or proactive reclaim such as
DAMON's ``pageout`` scheme, which this machine runs on every page idle for 60 s); a thread that
touches one again waits for the disk. This starts the policy as ``bench/control_latency.py``
does (``--policy-core`` with this probe, ``SCHED_FIFO`` ``--policy-fifo``, timer mode), feeds
it 10 Hz scans, and ``--pageouts`` times, ``--interval`` s apart, asks the kernel to page out
every file-backed mapping of the policy at once (``process_madvise(2)`` ``MADV_PAGEOUT``, what
reclaim does to cold pages, here to all of them). Per page-out: the policy's major faults over
the interval and the worst ``cmd_vel`` period (deviation from 100 ms) in it; and the jitter of
the periods before the first page-out. ``--no-lock`` starts the policy without ``CAP_IPC_LOCK``
under a 64 kB memlock limit (``setpriv``, ``prlimit``), so that its memory lock
(``macn_nav.placement.lock_memory``) is refused: the same process as before that lock existed.

Needs root (or ``CAP_SYS_NICE`` with ptrace rights over the policy) and Linux 5.10. Run:
``AMENT_PREFIX_PATH=$PWD/.venv .venv/bin/python bench/page_out.py [--no-lock]``; the last line
is one JSON object.
"""

import argparse
import ctypes
import json
import os
from pathlib import Path
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from control_latency import (DomainLease, drive_scans, major_faults,  # noqa: E402, I100
                             memory_outcome, percentiles, RosNode, start_policy)

PIDFD_OPEN, PROCESS_MADVISE, MADV_PAGEOUT = 434, 440, 21
"""x86-64 and arm64 syscall numbers (asm-generic) and the advice, from the kernel's headers."""


class IoVec(ctypes.Structure):
    """``struct iovec``: one region of memory for ``process_madvise``."""

    _fields_ = [('base', ctypes.c_void_p), ('len', ctypes.c_size_t)]


def page_out(pid) -> int:
    """Ask the kernel to reclaim every file-backed mapping of ``pid``; bytes it took."""
    libc = ctypes.CDLL(None, use_errno=True)
    pidfd = libc.syscall(PIDFD_OPEN, pid, 0)
    if pidfd < 0:
        raise OSError(ctypes.get_errno(), f'pidfd_open({pid})')
    taken = 0
    try:
        with open(f'/proc/{pid}/maps') as maps:
            for line in maps:
                fields = line.split()
                if len(fields) < 6 or not fields[5].startswith('/'):
                    continue  # anonymous: nothing to reclaim it to without swap
                low, high = (int(end, 16) for end in fields[0].split('-'))
                region = IoVec(low, high - low)
                done = libc.syscall(PROCESS_MADVISE, pidfd, ctypes.byref(region), 1,
                                    MADV_PAGEOUT, 0)
                taken += max(done, 0)
    finally:
        os.close(pidfd)
    return taken


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--checkpoint', default='macn_nav/weights/circuit.safetensors')
    parser.add_argument('--policy-core', type=int, default=0)
    parser.add_argument('--policy-fifo', type=int, default=50)
    parser.add_argument('--pageouts', type=int, default=10)
    parser.add_argument('--interval', type=float, default=4.0, help='seconds between page-outs')
    parser.add_argument('--warm-up', type=float, default=10.0,
                        help='seconds of scans before the first page-out (the baseline, its '
                             'first half or 2 s left out as the policy settles); >= 1')
    parser.add_argument('--no-lock', action='store_true')
    args = parser.parse_args()
    if args.warm_up < 1.0:
        parser.error('--warm-up must be at least 1 s (5 commands at 10 Hz in its second half)')
    from geometry_msgs.msg import Twist
    from macn_nav.scan import ScanSpec
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import LaserScan
    os.sched_setaffinity(0, {args.policy_core})
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    lease = DomainLease()
    os.environ['ROS_DOMAIN_ID'] = str(lease.domain_id)
    spec, rng = ScanSpec(), np.random.default_rng(0)
    refused = ['setpriv', '--bounding-set', '-ipc_lock', 'prlimit', '--memlock=65536']
    policy = start_policy(lease.domain_id, args.checkpoint, 'timer', args.policy_core,
                          args.policy_fifo, refused if args.no_lock else ())
    probe = RosNode(lease.domain_id, name='page_out_probe')
    arrivals = []
    probe.node.create_subscription(Twist, 'cmd_vel',
                                   lambda message: arrivals.append(time.perf_counter()), 10)
    scans = probe.node.create_publisher(LaserScan, 'scan', qos_profile_sensor_data)

    def drive(seconds):
        drive_scans(probe, scans, spec, rng, seconds)

    def jitter(start, end):
        times = np.array([at for at in arrivals if start <= at < end])
        return np.abs(np.diff(times) * 1e3 - 100.0)

    results = {'benchmark': 'page_out', 'lock_refused': args.no_lock,
               'policy_memory': memory_outcome(policy)}
    try:
        started = time.perf_counter()
        drive(args.warm_up)
        settled = started + min(2.0, args.warm_up / 2)
        results['period_jitter_ms_before'] = percentiles(jitter(settled, time.perf_counter()))
        rounds = []
        for _ in range(args.pageouts):
            faults, at = major_faults(policy.process.pid), time.perf_counter()
            taken = page_out(policy.process.pid)
            drive(args.interval)
            rounds.append({'paged_out_mb': round(taken / 2 ** 20, 1),
                           'major_faults': major_faults(policy.process.pid) - faults,
                           'worst_period_ms': round(float(jitter(at, time.perf_counter()).max()),
                                                    3)})
        results['pageouts'] = rounds
        worst = np.array([entry['worst_period_ms'] for entry in rounds])
        results['worst_period_ms_after_pageout'] = percentiles(worst)
        results['major_faults_per_pageout'] = percentiles(
            np.array([entry['major_faults'] for entry in rounds], float))
    finally:
        probe.close()
        policy.stop()
        lease.close()
    print(json.dumps(results))


if __name__ == '__main__':
    main()
