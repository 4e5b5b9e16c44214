"""
``macn_bringup``: the whole stack in simulation, without ``ros2 launch``.

Starts ``sim_bridge``, ``goal_checker`` and ``policy_node`` (and optionally ``macn_bag record``)
as processes on the same topics, faster than real time with ``/clock``, runs a number of
episodes, prints each outcome and the success rate, and stops everything (SIGINT, then SIGKILL).
This is what ``make demo`` runs. DDS discovery stays on this machine
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) unless the environment already says otherwise.

A map world (``--world map:<yaml>`` with ``--start`` and ``--goal``, or the map YAML's keys) is
checked here first: an impossible task is refused in one line before any node starts. The goal
checker gets the world's goal region as ``goal.*`` parameters, sim_bridge the world and the task.

Example: ``macn_bringup --world circuit --episodes 5 --record runs/demo``.
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import time

from macn_nav.cli import add_world_arguments, world_options
from macn_nav.events import EPISODE_TOPIC, EpisodeEvent, PayloadError
from sim_bridge.geometry import SimError
from sim_bridge.goal import region_to_dict
from sim_bridge.worlds import get_world, WORLDS


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog='macn_bringup', description=__doc__.splitlines()[1])
    add_world_arguments(parser)
    parser.add_argument('--checkpoint', default='',
                        help='weights to drive with (default: the shipped ones for the world, '
                        'the circuit ones on a map)')
    parser.add_argument('--episodes', type=int, default=5, help='episodes to run (>= 1)')
    parser.add_argument('--real-time-factor', type=float, default=5.0,
                        help='simulated seconds per wall second, 0.1 to 20')
    parser.add_argument('--randomization', default='nominal',
                        help='sim_bridge preset: nominal, reality_gap, domain_randomization')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--greedy', action='store_true',
                        help='take the most likely action instead of sampling')
    parser.add_argument('--record', default='',
                        help='also record every macn_nav topic to this MCAP bag directory')
    parser.add_argument('--timeout', type=float, default=600.0,
                        help='give up after this many wall seconds')
    parser.add_argument('--json', action='store_true', help='last line: one JSON summary')
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error('--episodes must be at least 1')
    if not 0.1 <= args.real_time_factor <= 20.0:
        parser.error('--real-time-factor must be in [0.1, 20]')
    return args


def _parameter(name, value) -> list:
    """``-p name:=value``, a tuple spelt as a YAML list (``[1.0, 2.0, 0.0]``) for rcl."""
    return ['-p', f'{name}:={list(value) if isinstance(value, (tuple, list)) else value}']


def node_commands(args):
    """
    ``(name, argv)`` of every process of the stack.

    Builds the world first: an unknown world or an impossible map task raises ``SimError``.
    """
    from macn_nav.weights import default_checkpoint
    goal = get_world(args.world, **world_options(args)).goal
    checkpoint = args.checkpoint or str(default_checkpoint(
        args.world if args.world in WORLDS else 'circuit'))
    python = [sys.executable, '-m']
    sim_time = ['-p', 'use_sim_time:=true']
    task = [item for key, value in world_options(args).items()
            for item in _parameter(key, value)]
    region = [item for key, value in region_to_dict(goal).items()
              for item in _parameter(f'goal.{key}', value)]
    commands = [
        ('sim_bridge', python + ['sim_bridge.node', '--ros-args', '-p', f'world:={args.world}',
                                 *task, '-p', f'randomization:={args.randomization}', '-p',
                                 f'seed:={args.seed}', '-p', 'publish_clock:=true', '-p',
                                 f'real_time_factor:={args.real_time_factor}']),
        ('goal_checker', python + ['macn_nav.nodes.goal_checker', '--ros-args', *sim_time,
                                   *region, '-p', 'auto_start:=true',
                                   '-p', 'reset_service:=/sim_bridge/reset']),
        ('policy_node', python + ['macn_nav.nodes.policy_node', '--ros-args', *sim_time,
                                  '-p', f'checkpoint:={checkpoint}', '-p', f'seed:={args.seed}',
                                  '-p', f'greedy:={str(args.greedy).lower()}']),
    ]
    if args.record:
        commands.append(('recorder', python + ['macn_nav.cli.bag', 'record', '-o', args.record]))
    return commands


def start(commands, log_dir):
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONUNBUFFERED'] = '1'
    processes = []
    for name, argv in commands:
        log = open(os.path.join(log_dir, f'{name}.log'), 'w')
        processes.append((name, subprocess.Popen(argv, env=env, stdout=log,
                                                 stderr=subprocess.STDOUT,
                                                 start_new_session=True), log))
    return processes


def stop(processes, timeout=10.0):
    for _, process, _ in processes:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGINT)
    deadline = time.monotonic() + timeout
    for _, process, log in processes:
        try:
            process.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
        log.close()


def run_episodes(args, processes):
    """Count episode outcomes until ``args.episodes`` ended; returns the list of end events."""
    import rclpy
    from macn_nav.nodes.topics import latched_qos
    from std_msgs.msg import String

    rclpy.init()
    node = rclpy.create_node('macn_bringup')
    ends, seen = [], set()

    def on_event(message):
        try:
            event = EpisodeEvent.from_json(message.data)
        except PayloadError:
            return
        if event.ends_episode and event.episode not in seen:
            seen.add(event.episode)
            ends.append(event)
            print(f'episode {len(ends)}/{args.episodes}: {event.event} after {event.steps} steps',
                  flush=True)

    node.create_subscription(String, EPISODE_TOPIC, on_event, latched_qos())
    deadline = time.monotonic() + args.timeout
    try:
        while len(ends) < args.episodes and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
            for name, process, _ in processes:
                if process.poll() is not None:
                    raise RuntimeError(f'{name} exited with {process.returncode}')
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return ends


def main(argv=None):
    """Run the simulated stack for a number of episodes and print the success rate."""
    args = parse_args(argv)
    try:
        commands = node_commands(args)
    except SimError as error:
        print(f'macn_bringup: {error}', file=sys.stderr)
        return 2
    log_dir = os.path.abspath(args.record + '_logs' if args.record else 'runs/bringup_logs')
    os.makedirs(log_dir, exist_ok=True)
    processes = start(commands, log_dir)
    code = 0
    try:
        ends = run_episodes(args, processes)
    except (RuntimeError, KeyboardInterrupt) as error:
        print(f'error: {error}; logs in {log_dir}', file=sys.stderr)
        ends, code = [], 1
    finally:
        stop(processes)
    if code == 0 and len(ends) < args.episodes:
        print(f'error: only {len(ends)} of {args.episodes} episodes ended within '
              f'{args.timeout} s; logs in {log_dir}', file=sys.stderr)
        code = 1
    goals = sum(event.event == 'goal' for event in ends)
    summary = {'world': args.world, 'episodes': len(ends), 'success_rate':
               goals / len(ends) if ends else 0.0,
               'outcomes': {kind: sum(e.event == kind for e in ends)
                            for kind in ('goal', 'collision', 'timeout')},
               'bag': os.path.abspath(args.record) if args.record else None, 'logs': log_dir}
    print(f'success rate: {goals}/{len(ends)} = {summary["success_rate"]:.0%} on {args.world}')
    if args.record:
        print(f'bag: {summary["bag"]}  (replay: macn_bag replay {args.record})')
    if args.json:
        print(json.dumps(summary))
    return code


if __name__ == '__main__':
    sys.exit(main())
