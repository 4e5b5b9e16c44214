"""
Benchmark: policy forward latency at batch 1 and update throughput, for every variant.

Prints one line per figure and, last, one JSON object with all of them::

    .venv/bin/python bench/model_latency.py [--calls 2000] [--paced-calls 300] [--period 0.02]
        [--updates 10] [--update-threads 2] [--variants ma_ac_ar ...]
        [--baseline OTHER_CHECKOUT --repeats 2]

* forward: one decision on one scan (sampled), default ``ModelConfig``, 1 intra-op thread, by
  the two batch-1 paths in turn: ``policy.act`` (the traced torch step that training and
  evaluation use) and the robot's :class:`~macn_nav.model.numpy_step.NumpyStep` (what
  ``policy_node`` runs); p50 / p99 in milliseconds over ``--calls`` back-to-back calls after a
  warm-up, and over ``--paced-calls`` calls each after ``--period`` seconds of sleep, the
  node's cadence (a step that runs once per scan starts with cold CPU caches);
* update: :func:`a2c_update` on a B=16 x T=30 rollout of random scans, 2 threads (or
  ``--update-threads``); throughput
  in environment steps per second (B * T / seconds per update; collection not included).
"""

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import time

import macn_nav
from macn_nav.model import build_policy, ModelConfig
from macn_nav.model.numpy_step import NumpyStep
from macn_nav.rl import a2c_update, A2CConfig, make_optimizer, RolloutStorage
import numpy as np
import torch

VARIANTS = ('ac', 'ac_ar', 'ma_ac', 'ma_ac_ar')
ACTIONS = 5
ENVS, STEPS = 16, 30


def forward_latency(variant: str, calls: int, paced_calls: int, period: float) -> dict:
    torch.set_num_threads(1)
    policy = build_policy(variant, ModelConfig(), ACTIONS, seed=0).eval()
    step = NumpyStep.from_policy(policy)
    torch_draws, numpy_draws = torch.Generator().manual_seed(0), np.random.default_rng(0)
    paths = {
        'act': (lambda scan, state: policy.act(scan, state, generator=torch_draws).state,
                policy.initial_state(1)),
        'numpy_step': (lambda scan, state: step.decide(scan, state,
                                                       generator=numpy_draws).state,
                       step.initial_state())}
    scans = np.random.default_rng(0).random((max(calls, paced_calls), ModelConfig().beams),
                                            dtype=np.float32)
    states = {name: initial for name, (_, initial) in paths.items()}
    for scan in scans[:200]:
        for name, (decide, _) in paths.items():
            states[name] = decide(scan, states[name])
    figures = {name: {} for name in paths}
    for prefix, count, pause in (('', calls, 0.0), ('paced_', paced_calls, period)):
        durations = {name: np.empty(count) for name in paths}
        for index, scan in enumerate(scans[:count]):
            for name, (decide, _) in paths.items():  # in turn, under the same load
                if pause:
                    time.sleep(pause)
                started = time.perf_counter()
                states[name] = decide(scan, states[name])
                durations[name][index] = time.perf_counter() - started
        for name, seconds in durations.items():
            figures[name].update({f'{prefix}p50_ms': float(np.percentile(seconds, 50) * 1e3),
                                  f'{prefix}p99_ms': float(np.percentile(seconds, 99) * 1e3)})
    return figures


def random_rollout(policy, rng):
    storage = RolloutStorage(STEPS, ENVS, policy.config.beams)
    storage.begin(policy.initial_state(ENVS), rng.random((ENVS, 100)), np.ones(ENVS, bool))
    for _ in range(STEPS):
        storage.append(rng.integers(0, ACTIONS, ENVS), np.ones(ENVS), rng.random((ENVS, 100)),
                       rng.random(ENVS) < 0.02)
    return storage.rollout()


def update_throughput(variant: str, updates: int, threads: int) -> float:
    torch.set_num_threads(threads)
    policy = build_policy(variant, ModelConfig(), ACTIONS, seed=0)
    config = A2CConfig(rollout_steps=STEPS)
    optimizer = make_optimizer(policy, config)
    rollout = random_rollout(policy, np.random.default_rng(0))
    a2c_update(policy, optimizer, rollout, config)
    started = time.perf_counter()
    for _ in range(updates):
        a2c_update(policy, optimizer, rollout, config)
    seconds = (time.perf_counter() - started) / updates
    return ENVS * STEPS / seconds


def compare(arguments) -> dict:
    """
    ``--baseline TREE``: this checkout and ``TREE`` measured in turn, ``--repeats`` times.

    Each measurement is a fresh process whose ``macn_nav`` comes from its tree (``PYTHONPATH``),
    so that the two alternate under the same machine load; this script's own options are
    passed on, less ``--baseline``.
    """
    here = Path(__file__).resolve().parents[1]
    trees = {'this': here, 'baseline': Path(arguments.baseline).resolve()}
    options = ['--calls', str(arguments.calls), '--paced-calls', str(arguments.paced_calls),
               '--period', str(arguments.period), '--updates', str(arguments.updates),
               '--update-threads', str(arguments.update_threads), '--variants',
               *arguments.variants]
    runs = {name: [] for name in trees}
    for _ in range(arguments.repeats):
        for name, tree in trees.items():
            environment = dict(os.environ, PYTHONPATH=str(tree))
            finished = subprocess.run([sys.executable, __file__, *options], cwd=tree,
                                      env=environment, capture_output=True, text=True,
                                      check=True)
            runs[name].append(json.loads(finished.stdout.strip().splitlines()[-1]))
            print(f'{name:8s} ({tree}): ' + finished.stdout.strip().splitlines()[-2],
                  flush=True)
    return {'baseline': str(trees['baseline']), 'runs': runs}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--calls', type=int, default=2000, help='forward calls per variant')
    parser.add_argument('--paced-calls', type=int, default=300,
                        help='forward calls per variant at the node cadence')
    parser.add_argument('--period', type=float, default=0.02,
                        help='seconds of sleep before each paced call')
    parser.add_argument('--updates', type=int, default=10, help='timed updates per variant')
    parser.add_argument('--update-threads', type=int, default=2,
                        help='intra-op threads for the update figure')
    parser.add_argument('--variants', nargs='+', default=list(VARIANTS), choices=VARIANTS)
    parser.add_argument('--baseline', help='another checkout to measure in turn with this one')
    parser.add_argument('--repeats', type=int, default=2, help='turns each with --baseline')
    arguments = parser.parse_args()
    if arguments.baseline:
        print(json.dumps(compare(arguments)))
        return
    results = {'torch': torch.__version__, 'numpy': np.__version__,
               'update_threads': arguments.update_threads, 'period_s': arguments.period,
               'macn_nav': str(Path(macn_nav.__file__).parent), 'variants': {}}
    for variant in arguments.variants:
        latency = forward_latency(variant, arguments.calls, arguments.paced_calls,
                                  arguments.period)
        throughput = update_throughput(variant, arguments.updates, arguments.update_threads)
        results['variants'][variant] = dict(latency, update_env_steps_per_s=throughput)
        for name, figures in latency.items():
            print(f'{variant:9s} {name:10s} p50 / p99 {figures["p50_ms"]:.3f} / '
                  f'{figures["p99_ms"]:.3f} ms back to back, {figures["paced_p50_ms"]:.3f} / '
                  f'{figures["paced_p99_ms"]:.3f} ms every {arguments.period * 1e3:.0f} ms '
                  f'(batch 1, 1 thread)', flush=True)
        print(f'{variant:9s} update {throughput:.0f} env steps/s (B={ENVS}, T={STEPS}, '
              f'{arguments.update_threads} threads)', flush=True)
    print(json.dumps(results))


if __name__ == '__main__':
    main()
