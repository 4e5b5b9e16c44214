"""
Sim-to-"real" fine-tuning through the ROS nodes: success with and without ``learner_node``.

Both runs drive sim-trained weights (``--checkpoint``, default the shipped ones for the world:
circuit's for the ``lab``) on ``sim_bridge`` with the stand-in real robot (default: the ``lab``
world with the ``real_scarab`` preset, see :data:`sim_bridge.randomization.PRESETS`), through
``policy_node`` and ``goal_checker`` exactly as ``macn_bringup`` starts them, same seeds; the
second run adds ``learner_node`` (``--frozen-only`` skips it: its entry is then ``null``) with
its defaults (``params/learner.yaml``) but for ``--learner-param NAME:=VALUE`` overrides (the
"without" rows of a guard rail). Prints each run's outcomes, ends with one JSON line: per run
the success rate overall and over the last 10 episodes, per 10-episode window the goals of both
runs and whether fine-tuning kept within one episode of frozen after the first window
(``never_worse``), and the learner's counters (``rollbacks`` included) and learning wall times
from its files. ``--plot PNG`` also draws the success curves (cumulative and rolling over 10).
Without ``ROS_DOMAIN_ID`` in the environment it leases a free one (as the tests do), so that
two runs never share a domain; DDS discovery stays on the loopback.

``--in-process`` plays the same episodes without ROS (one simulated robot, the same learner
core, a new version driving from the next episode, as ``policy_node`` swaps): fast, for trying
settings; the nodes' numbers are the acceptance ones. Through the nodes the next episode starts
``--reset-pause`` seconds of sim time after an end, as a robot is carried back: without the
pause the simulator's instant reset starts it before the learner has published what it learned
from the episode, which then drives one episode later than in process.

Example: ``python bench/finetune_gap.py --episodes 30 --seed 0 --real-time-factor 2``.
"""

import argparse
import json
import os
from pathlib import Path
import sys
import tempfile
import time
from typing import NamedTuple

from macn_nav.bringup import hold_for_recorder, node_commands, run_episodes, start, stop
from macn_nav.checkpoint import load_training_state
from macn_nav.finetune.store import LearnerStore
from macn_nav.weights import default_checkpoint
import numpy as np
from sim_bridge.worlds import get_world

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))
from ros_harness import DomainLease  # noqa: E402, I100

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
    parser.add_argument('--reset-pause', type=float, default=10.0,
                        help="sim seconds from an episode's end to the next start (a person "
                        'carrying the robot back; the learner publishes meanwhile)')
    parser.add_argument('--timeout', type=float, default=3600.0, help='wall seconds per run')
    parser.add_argument('--in-process', action='store_true',
                        help='without ROS: the simulator and the learner core in this process')
    parser.add_argument('--record-frozen', default='', metavar='BAG',
                        help='record the frozen run to this bag (for macn_learn_bag)')
    parser.add_argument('--learner-param', action='append', default=[], metavar='NAME:=VALUE',
                        help='a learner_node parameter other than its default (repeatable)')
    parser.add_argument('--plot', default='', help='write the success curves to this PNG')
    return parser.parse_args(argv)


def drive_stack(args, checkpoint, finetune, work_dir):
    """Run one stack for ``args.episodes`` episodes; returns the end events."""
    stack = argparse.Namespace(world=args.world, checkpoint=checkpoint,
                               randomization=args.randomization, seed=args.seed,
                               real_time_factor=args.real_time_factor, greedy=False,
                               record='' if finetune else args.record_frozen,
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
            '-p', f'gate.episodes:={args.gate_episodes}',
            *(word for param in args.learner_param for word in ('-p', param))])], str(log_dir))
        wait_for_line(log_dir / 'learner_node.log', 'learner ready', processes[0][1])
    commands = dict(node_commands(stack))
    commands['goal_checker'] += ['-p', f'reset_pause:={args.reset_pause}']
    # The policy first, so that the learner matches its decisions before the first episode.
    processes += start([('policy_node', commands.pop('policy_node'))], str(log_dir))
    wait_for_line(log_dir / 'policy_node.log', 'policy ready', processes[-1][1])
    if finetune:
        wait_for_line(log_dir / 'learner_node.log', 'decisions from 1 publisher',
                      processes[0][1])
    now, held = hold_for_recorder(list(commands.items()), stack.record)
    processes += start(now, str(log_dir))
    try:
        ends = run_episodes(stack, processes, held, str(log_dir))
    finally:
        stop(processes)
    if len(ends) < args.episodes:
        raise SystemExit(f'only {len(ends)} of {args.episodes} episodes ended; logs in '
                         f'{log_dir}')
    return ends


class End(NamedTuple):
    """An episode's end as :func:`summary` reads it (the fields of an end event it uses)."""

    event: str
    """goal, collision or timeout."""

    steps: int
    """Decisions taken."""


def play_in_process(args, checkpoint, finetune, work_dir):
    """Play ``args.episodes`` episodes without ROS, learning from each when ``finetune``."""
    from macn_nav.checkpoint import load_checkpoint
    from macn_nav.finetune.config import episode_rewards
    from macn_nav.finetune.episodes import EpisodeData
    from macn_nav.finetune.parameters import build_settings, parse_assignment
    from macn_nav.finetune.tuner import FineTuner
    from macn_nav.nodes.learner_node import SETTINGS
    from sim_bridge.env import VectorScarabEnv
    import torch

    values = {'goal_reward': get_world(args.world).goal_reward,
              'gate.episodes': args.gate_episodes}
    values.update(parse_assignment(param) for param in args.learner_param)
    settings, config = build_settings(values, '--learner-param', SETTINGS)
    torch.set_num_threads(settings.torch_threads)
    tuner = FineTuner(LearnerStore(work_dir / 'learner'), config, checkpoint) if finetune \
        else None
    driver, _ = load_checkpoint(checkpoint)
    version = tuner.version if finetune else ''
    env = VectorScarabEnv(args.world, 1, randomization=args.randomization)
    observations, _ = env.reset(seed=args.seed)
    generator = torch.Generator().manual_seed(args.seed)
    ends = []
    try:
        for _ in range(args.episodes):
            state, starts, info = driver.initial_state(1), np.ones(1, bool), {}
            scans, actions, behaviour = [], [], []
            while not info.get('outcome'):
                decision = driver.act(observations, state, starts, generator=generator)
                scans.append(observations[0].copy())
                actions.append(int(decision.actions[0]))
                behaviour.append(decision.probabilities[0, actions[-1]])
                observations, _, terminated, truncated, infos = env.step(decision.actions)
                state, starts, info = decision.state, terminated | truncated, infos[0]
            ends.append(End(info['outcome'], len(actions)))
            print(f'episode {len(ends)}/{args.episodes}: {info["outcome"]} after '
                  f'{len(actions)} steps', flush=True)
            if not finetune:
                continue
            length = len(actions)
            tuner.enqueue(EpisodeData(
                version, info['outcome'], np.stack(scans), info['final_observation'],
                np.array(actions, np.int64), np.zeros((length, 2), np.int64),
                episode_rewards(length, info['outcome'], config), None,
                np.array(behaviour, np.float32)))
            publication = tuner.learn_next().publication
            if publication is not None:  # drives from the next episode, as policy_node swaps
                driver, _ = load_checkpoint(publication.checkpoint)
                version = publication.version
    finally:
        env.close()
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


def windows(results):
    """Count both runs' goals per 10-episode window; never worse: within one after the first."""
    frozen, finetune = ([outcome == 'goal' for outcome in results[name]['outcomes']]
                        for name in ('frozen', 'finetune'))
    rows = [{'episodes': f'{start + 1}-{start + ROLLING}',
             'frozen_goals': int(sum(frozen[start:start + ROLLING])),
             'finetune_goals': int(sum(finetune[start:start + ROLLING]))}
            for start in range(0, len(frozen) - ROLLING + 1, ROLLING)]
    return rows, all(row['finetune_goals'] >= row['frozen_goals'] - 1 for row in rows[1:])


def learner_figures(directory):
    """Read the learner's persisted counters and its learning wall time per episode (s)."""
    counters = load_training_state(directory / 'learner_state.safetensors').counters
    lines = LearnerStore(directory).read_log()
    seconds = [line['learn_seconds'] for line in lines]
    rollbacks = [index + 1 for index, line in enumerate(lines) if line['weights'] == 'rollback']
    learned = bool(lines)  # none when the stack stopped before the first update ended
    return {'counters': counters, 'rollback_episodes': rollbacks,
            'learn_seconds_p50': float(np.median(seconds)) if learned else None,
            'learn_seconds_max': float(np.max(seconds)) if learned else None,
            'most_queued': max(line['queued_after'] for line in lines) if learned else None}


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
    os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    if 'ROS_DOMAIN_ID' not in os.environ and not args.in_process:
        lease = DomainLease()  # held until this process exits
        os.environ['ROS_DOMAIN_ID'] = str(lease.domain_id)
    work_dir = Path(tempfile.mkdtemp(prefix='finetune_gap_'))
    results = {}
    for name, finetune in (('frozen', False), ('finetune', True)):
        if finetune and args.frozen_only:
            results[name] = None
            continue
        play = play_in_process if args.in_process else drive_stack
        results[name] = summary(play(args, checkpoint, finetune, work_dir),
                                get_world(args.world).goal_reward)
        print(f'{name}: {results[name]["success_rate"]:.0%} success over {args.episodes} '
              f'episodes, last {ROLLING}: {results[name][f"success_last_{ROLLING}"]:.0%}',
              flush=True)
    extra = {}
    if results['finetune'] is not None:
        results['finetune']['learner'] = learner_figures(work_dir / 'learner')
        extra['windows'], extra['never_worse'] = windows(results)
    if args.plot:
        plot(results, args.randomization, args.plot)
    print(f'learner files in {work_dir / "learner"}')
    print(json.dumps({'world': args.world, 'checkpoint': checkpoint, 'seed': args.seed,
                      'episodes': args.episodes, 'randomization': args.randomization,
                      'in_process': args.in_process,
                      'real_time_factor': None if args.in_process else args.real_time_factor,
                      'gate_episodes': args.gate_episodes,
                      'reset_pause': None if args.in_process else args.reset_pause,
                      'learner_params': args.learner_param,
                      'domain_id': os.environ.get('ROS_DOMAIN_ID'), 'plot': args.plot or None,
                      **results, **extra}))


if __name__ == '__main__':
    main()
