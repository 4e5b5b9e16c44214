"""
Benchmark: how long ``policy_node`` takes to start, and what it holds once driving.

Starts the node ``--starts`` times on the shipped circuit weights (a fresh interpreter each
time, its own ROS domain) and times the process from its start to its ``policy ready`` log line:
imports, rclpy, the weights read, verified and made into the numpy step, every parameter
declared. Then reads the ready node's resident memory (``VmRSS``) and whether torch is among
its loaded modules (``/proc/PID/maps`` naming libtorch). Prints one line per start and, last,
one JSON object::

    .venv/bin/python bench/node_startup.py [--starts 10] [--checkpoint PATH]
        [--baseline OTHER_CHECKOUT]

``--baseline`` runs the same starts from another checkout (its own ``macn_nav``; the
interpreter and installed packages are this one's), alternating with this one start by start,
so that both see the same machine.
"""

import argparse
import json
import os
from pathlib import Path
import re
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))
from ros_harness import DomainLease, NodeProcess  # noqa: E402, I100


def start_once(checkpoint, checkout):
    """Start one policy node from ``checkout``; seconds to ready, RSS in MiB, torch loaded."""
    lease = DomainLease()
    env = {'PYTHONPATH': str(checkout), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    started = time.perf_counter()
    process = NodeProcess([sys.executable, '-m', 'macn_nav.nodes.policy_node', '--ros-args',
                           '-p', f'checkpoint:={checkpoint}'], lease.domain_id,
                          name='policy_node', env=env, cwd=checkout)
    try:
        process.wait_for_line('policy ready', timeout=60.0)
        ready = time.perf_counter() - started
        pid = process.process.pid
        status = Path(f'/proc/{pid}/status').read_text()
        rss = int(re.search(r'VmRSS:\s+(\d+) kB', status).group(1)) / 1024
        torch_loaded = 'libtorch' in Path(f'/proc/{pid}/maps').read_text()
    finally:
        process.stop()
        lease.close()
    return ready, rss, torch_loaded


def summary(runs):
    ready = np.array([run[0] for run in runs])
    return {'ready_s_p50': round(float(np.median(ready)), 3),
            'ready_s_max': round(float(ready.max()), 3),
            'rss_mib_p50': round(float(np.median([run[1] for run in runs])), 1),
            'torch_loaded': sorted({run[2] for run in runs})}


def main():
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--starts', type=int, default=10)
    here = Path(__file__).resolve().parents[1]
    parser.add_argument('--checkpoint', type=Path,
                        default=here / 'macn_nav' / 'weights' / 'circuit.safetensors')
    parser.add_argument('--baseline', type=Path, help='another checkout to compare with')
    args = parser.parse_args()
    checkouts = {'this': here}
    if args.baseline is not None:
        checkouts['baseline'] = args.baseline.resolve()
    runs = {name: [] for name in checkouts}
    for start in range(args.starts):
        for name, checkout in checkouts.items():
            ready, rss, torch_loaded = start_once(args.checkpoint.resolve(), checkout)
            runs[name].append((ready, rss, torch_loaded))
            print(f'{name} start {start}: ready after {ready:.3f} s, RSS {rss:.0f} MiB, '
                  f'torch {"loaded" if torch_loaded else "not loaded"}', flush=True)
    results = {name: summary(values) for name, values in runs.items()}
    if 'baseline' in results:
        results['ready_ratio_p50'] = round(
            results['this']['ready_s_p50'] / results['baseline']['ready_s_p50'], 3)
    print(json.dumps({'starts': args.starts, 'cpus': os.cpu_count(), **results}))


if __name__ == '__main__':
    main()
