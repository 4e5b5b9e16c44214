"""
Simulator throughput per world, and one scripted episode per world as a top-down PNG.

For each world, in one run: the rate of a bare 100-ray ``rayTestBatch`` at the start pose (the
floor a step cannot beat), steps/s of one :class:`ScarabNavEnv`, and env steps/s of a
:class:`VectorScarabEnv` (``--num-envs`` robots, ``--threads`` ray threads). Actions are uniform
random (seeded), so episodes end and reset as in early training. Each rate is the best of
``--repeats`` runs. The last output line is one JSON object.

Usage: ``python bench/sim_throughput.py [--steps 3000] [--num-envs 64] [--threads 2]``.
"""

import argparse
import json
from pathlib import Path
import platform
import time

import numpy as np
from sim_bridge.env import ScarabNavEnv, VectorScarabEnv
from sim_bridge.render import save_png
from sim_bridge.scripted import DEMOS, run_demo
from sim_bridge.worlds import WORLDS

FIGURES = Path(__file__).resolve().parent / 'figures'


def bare_ray_rate(env: ScarabNavEnv, calls: int) -> float:
    """Measure 100-ray ``rayTestBatch`` calls per second at the world's start pose."""
    lidar = env.batch.sim.lidar
    x, y, yaw = env.world.start
    starts = np.tile([x, y, env.batch.robot.lidar_height], (env.batch.spec.beams, 1))
    angles = yaw + env.batch.spec.angles()
    ends = starts + env.batch.spec.range_max * np.stack(
        [np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=1)
    client = lidar._client
    begin = time.perf_counter()
    for _ in range(calls):
        client.rayTestBatch(starts, ends)
    return calls / (time.perf_counter() - begin)


def single_rate(env: ScarabNavEnv, steps: int, rng) -> float:
    """Measure steps per second of one env under random actions, resets included."""
    env.reset(seed=0)
    actions = rng.integers(0, env.action_space.n, size=steps)
    begin = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(int(action))
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - begin)


def vector_rate(env: VectorScarabEnv, steps: int, rng) -> float:
    """Measure env steps per second of the vector env (``steps`` env steps in all)."""
    env.reset(seed=0)
    batches = max(1, steps // env.num_envs)
    actions = rng.integers(0, 5, size=(batches, env.num_envs))
    begin = time.perf_counter()
    for row in actions:
        env.step(row)
    return batches * env.num_envs / (time.perf_counter() - begin)


def save_figures(directory: Path) -> dict:
    """Play the scripted demo of each world and save ``world_<name>.png``; outcomes by world."""
    outcomes = {}
    for name in WORLDS:
        demo = DEMOS['circuit2_blocked' if name == 'circuit2' else name]
        env = ScarabNavEnv(name)
        info, total = run_demo(env, demo)
        save_png(directory / f'world_{name}.png', env.world, env.trajectory,
                 blocker=info['blocker'])
        outcomes[name] = {'outcome': info['outcome'], 'steps': info['steps'], 'return': total,
                          'blocker': info['blocker']}
        env.close()
    return outcomes


def main():
    """Measure every world, print a table and the JSON summary."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--steps', type=int, default=3000, help='env steps per measurement')
    parser.add_argument('--num-envs', type=int, default=64, help='robots in the vector env')
    parser.add_argument('--threads', type=int, default=2, help='ray threads (vector env)')
    parser.add_argument('--repeats', type=int, default=3, help='best of this many runs')
    parser.add_argument('--no-figures', action='store_true', help='skip the PNGs')
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    results = {}
    for name in WORLDS:
        single = ScarabNavEnv(name)
        vector = VectorScarabEnv(name, args.num_envs, ray_threads=args.threads)
        bare = max(bare_ray_rate(single, args.steps) for _ in range(args.repeats))
        one = max(single_rate(single, args.steps, rng) for _ in range(args.repeats))
        many = max(vector_rate(vector, args.steps * 4, rng) for _ in range(args.repeats))
        results[name] = {'bare_raycast_per_s': round(bare), 'single_env_steps_per_s': round(one),
                         'single_over_bare': round(one / bare, 3),
                         'vector_env_steps_per_s': round(many), 'walls': len(single.world.walls)}
        print(f'{name:13s} bare 100-ray {bare:8.0f}/s  one env {one:7.0f} steps/s '
              f'({one / bare:.2f} x bare)  vector x{args.num_envs} {many:8.0f} env steps/s')
        single.close()
        vector.close()
    summary = {'benchmark': 'sim_throughput', 'num_envs': args.num_envs,
               'ray_threads': args.threads, 'steps': args.steps,
               'python': platform.python_version(), 'worlds': results}
    if not args.no_figures:
        summary['demos'] = save_figures(FIGURES)
    print(json.dumps(summary))


if __name__ == '__main__':
    main()
