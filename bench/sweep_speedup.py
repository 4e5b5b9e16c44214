"""
macn_sweep on local Ray against the same trials one after another, in one run.

Runs one grid twice into fresh directories: ``macn_sweep --sequential`` (one process, one
trial at a time) and ``macn_sweep`` (a local Ray on loopback, one trial per core), and prints
both wall times, their ratio, the mean wall time of one trial in each, and the trials per
hour that a cluster of N such machines would give: arithmetic from the measured per-trial
time on Ray (N x cores / that time), stated as such, not measured. The last stdout line is one
JSON object. The trials' results must agree: both runs' ``episodes.csv`` files are compared
(every column but ``wall_time``).

Example: ``python bench/sweep_speedup.py --steps 20000 --out runs/sweep_speedup``.
"""

import argparse
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import time

import yaml

SWEEP = [sys.executable, '-m', 'macn_nav.cli.sweep']


def timed_sweep(grid: Path, out: Path, *flags) -> tuple:
    """Run ``macn_sweep`` into a fresh ``out``; return (wall seconds, its JSON summary)."""
    shutil.rmtree(out, ignore_errors=True)
    started = time.monotonic()
    done = subprocess.run([*SWEEP, str(grid), '--out', str(out), *flags],
                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    wall = time.monotonic() - started
    if done.returncode != 0:
        raise SystemExit(f'macn_sweep {" ".join(flags)} exited {done.returncode}')
    return wall, json.loads(done.stdout.strip().splitlines()[-1])


def rows_without_wall_time(path: Path) -> list:
    """Return the rows of an ``episodes.csv`` without its ``wall_time`` column."""
    lines = path.read_text().splitlines()
    column = lines[0].split(',').index('wall_time')
    return [line.split(',')[:column] + line.split(',')[column + 1:] for line in lines]


def main(argv=None) -> int:
    """Time both ways, compare their results, print the figures and the JSON line."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--world', default='circuit')
    parser.add_argument('--variants', nargs='+', default=['ma_ac_ar', 'ac'])
    parser.add_argument('--seeds', nargs='+', type=int, default=[0, 1])
    parser.add_argument('--steps', type=int, default=20_000, help='env steps per trial')
    parser.add_argument('--eval-episodes', type=int, default=10)
    parser.add_argument('--machines', nargs='+', type=int, default=[1, 4, 16],
                        help='cluster sizes for the trials-per-hour arithmetic')
    parser.add_argument('--out', type=Path, default=Path('runs/sweep_speedup'))
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    grid = args.out / 'grid.yaml'
    grid.write_text(yaml.safe_dump({
        'worlds': [args.world], 'variants': args.variants, 'seeds': args.seeds,
        'steps': args.steps, 'eval_episodes': args.eval_episodes}))
    sequential_wall, sequential = timed_sweep(grid, args.out / 'sequential', '--sequential')
    ray_wall, on_ray = timed_sweep(grid, args.out / 'ray')
    for mine, theirs in zip(sequential['results'], on_ray['results']):
        if rows_without_wall_time(Path(mine['directory']) / 'episodes.csv') != \
                rows_without_wall_time(Path(theirs['directory']) / 'episodes.csv'):
            raise SystemExit(f'{mine["directory"]} and {theirs["directory"]} differ')
    trials, cores = len(on_ray['results']), os.cpu_count()
    per_trial = {name: sum(result['wall_s'] for result in summary['results']) / trials
                 for name, summary in (('sequential', sequential), ('ray', on_ray))}
    per_hour = {machines: 3600.0 * machines * cores / per_trial['ray']
                for machines in args.machines}
    print(f'{trials} trials of {args.steps} env steps on {cores} cores: sequential '
          f'{sequential_wall:.0f} s, local Ray {ray_wall:.0f} s, ratio '
          f'{sequential_wall / ray_wall:.2f}x; one trial {per_trial["sequential"]:.0f} s '
          f'alone, {per_trial["ray"]:.0f} s beside {cores - 1} other(s) on Ray; results equal')
    for machines, rate in per_hour.items():
        print(f'arithmetic, not measured: {machines} such machine(s) x {cores} cores -> '
              f'{rate:.0f} trials/hour')
    print(json.dumps({'trials': trials, 'steps': args.steps, 'cores': cores,
                      'sequential_wall_s': sequential_wall, 'ray_wall_s': ray_wall,
                      'ratio': sequential_wall / ray_wall, 'trial_wall_s': per_trial,
                      'trials_per_hour_arithmetic': per_hour}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
