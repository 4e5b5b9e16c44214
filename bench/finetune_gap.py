"""
Sim-to-"real" fine-tuning through the ROS nodes: success with and without ``learner_node``.

Both runs drive sim-trained weights (``--checkpoint``, default the shipped ones for the world:
circuit's for the ``lab``) on ``sim_bridge`` with the stand-in real robot (default: the ``lab``
world with the ``real_scarab`` preset, see :data:`sim_bridge.randomization.PRESETS`), through
``policy_node`` and ``goal_checker`` exactly as ``macn_bringup`` starts them, same seeds; the
second run adds ``learner_node`` (``--frozen-only`` skips it: its entry is then ``null``).
Prints each run's outcomes, writes a plot of the success curves (cumulative and rolling over 10
episodes), and ends with one JSON line.

Example: ``python bench/finetune_gap.py --episodes 30 --seed 0``.
"""

import argparse
import json
import os
from pathlib import Path
import sys
import tempfile
import time

from macn_nav.bringup import node_commands, run_episodes, start, stop
from macn_nav.weights import default_checkpoint
import numpy as np
from sim_bridge.worlds import get_world

ROLLING = 10


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--world', default='lab')
    parser.add_argument('--randomization', default='real_scarab',
                        help='sim_bridge preset of the stand-in robot')
    parser.add_argument('--frozen-only', action='store_true',
                        help='run the frozen weights only, without learner_node')
    parser.add_argument('--checkpoint', default='', help='sim-trained weights (default shipped)')
    parser.add_argument('--episodes', type=int, default=30)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--real-time-factor', type=float, default=5.0)
    parser.add_argument('--gate-episodes', type=int, default=5, help="learner's gate K")
    parser.add_argument('--timeout', type=float, default=3600.0, help='wall seconds per run')
    parser.add_argument('--plot', default='bench/figures/finetune_gap.png')
    return parser.parse_args(argv)


def drive_stack(args, checkpoint, finetune, work_dir):
    """Run one stack for ``args.episodes`` episodes; returns the end events."""
    stack = argparse.Namespace(world=args.world, checkpoint=checkpoint,
                               randomization=args.randomization, seed=args.seed,
                               real_time_factor=args.real_time_factor, greedy=False, record='',
                               episodes=args.episodes, timeout=args.timeout)
    log_dir = work_dir / ('finetune_logs' if finetune else 'frozen_logs')
    log_dir.mkdir(parents=True)
    processes = []
    if finetune:  # ready before the first episode starts, so that it sees all of them
        processes += start([('learner_node', [
            sys.executable, '-m', 'macn_nav.nodes.learner_node', '--ros-args',
            '-p', 'use_sim_time:=true', '-p', f'checkpoint:={checkpoint}',
            '-p', f'output_dir:={work_dir / "learner"}',
            '-p', f'goal_reward:={get_world(args.world).goal_reward}',
            '-p', f'gate.episodes:={args.gate_episodes}'])], str(log_dir))
        wait_for_line(log_dir / 'learner_node.log', 'learner ready', processes[0][1])
    commands = dict(node_commands(stack))
    # The policy first, so that the learner matches its decisions before the first episode.
    processes += start([('policy_node', commands.pop('policy_node'))], str(log_dir))
    wait_for_line(log_dir / 'policy_node.log', 'policy ready', processes[-1][1])
    time.sleep(2.0)
    processes += start(list(commands.items()), str(log_dir))
    try:
        ends = run_episodes(stack, processes)
    finally:
        stop(processes)
    if len(ends) < args.episodes:
        raise SystemExit(f'only {len(ends)} of {args.episodes} episodes ended; logs in '
                         f'{log_dir}')
    return ends


def wait_for_line(path, text, process, timeout=120.0):
    """Wait until ``process`` wrote ``text`` to its log ``path``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and process.poll() is None:
        if text in path.read_text():
            return
        time.sleep(0.2)
    raise SystemExit(f'{path.stem} never printed {text!r}; see {path}')


def summary(ends, goal_reward):
    successes = [event.event == 'goal' for event in ends]
    # The paper's episode reward: +1 per step alive, the goal reward on arrival.
    rewards = [event.steps - (event.event == 'collision') + goal_reward * (event.event == 'goal')
               for event in ends]
    return {'success_rate': float(np.mean(successes)),
            f'success_last_{ROLLING}': float(np.mean(successes[-ROLLING:])),
            'mean_reward': float(np.mean(rewards)),
            f'mean_reward_last_{ROLLING}': float(np.mean(rewards[-ROLLING:])),
            'outcomes': [event.event for event in ends], 'rewards': rewards}


def rolling(values):
    return [float(np.mean(values[max(0, i + 1 - ROLLING):i + 1])) for i in range(len(values))]


def plot(results, randomization, path):
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    figure, (success_axis, reward_axis) = pyplot.subplots(1, 2, figsize=(10, 3.5))
    for name, result in results.items():
        if result is None:
            continue
        goals = [outcome == 'goal' for outcome in result['outcomes']]
        episodes = np.arange(1, len(goals) + 1)
        success_axis.plot(episodes, rolling(goals), label=f'{name} (rolling {ROLLING})')
        success_axis.plot(episodes, np.cumsum(goals) / episodes, linestyle='--',
                          label=f'{name} (cumulative)')
        reward_axis.plot(episodes, rolling(result['rewards']), label=name)
    success_axis.set_ylabel('success rate')
    success_axis.set_ylim(-0.02, 1.02)
    reward_axis.set_ylabel(f'episode reward (rolling {ROLLING})')
    for axis in (success_axis, reward_axis):
        axis.set_xlabel(f'episode on the {randomization} robot')
        axis.legend(fontsize=8)
    figure.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)


def main(argv=None):
    args = parse_args(argv)
    checkpoint = str(Path(args.checkpoint or default_checkpoint(args.world)).resolve())
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    work_dir = Path(tempfile.mkdtemp(prefix='finetune_gap_'))
    results = {}
    for name, finetune in (('frozen', False), ('finetune', True)):
        if finetune and args.frozen_only:
            results[name] = None
            continue
        results[name] = summary(drive_stack(args, checkpoint, finetune, work_dir),
                                get_world(args.world).goal_reward)
        print(f'{name}: {results[name]["success_rate"]:.0%} success over {args.episodes} '
              f'episodes, last {ROLLING}: {results[name][f"success_last_{ROLLING}"]:.0%}',
              flush=True)
    plot(results, args.randomization, args.plot)
    print(f'plot: {args.plot}; learner files in {work_dir / "learner"}')
    print(json.dumps({'world': args.world, 'checkpoint': checkpoint, 'seed': args.seed,
                      'episodes': args.episodes, 'randomization': args.randomization,
                      'gate_episodes': args.gate_episodes, 'plot': args.plot, **results}))


if __name__ == '__main__':
    main()
