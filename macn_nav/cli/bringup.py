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

The processes are :mod:`macn_nav.bringup`'s. Example: ``macn_bringup --world circuit --episodes 5
--record runs/demo``.
"""

import argparse
import json
import os
import sys

from macn_nav.bringup import hold_for_recorder, node_commands, run_episodes, start, stop
from macn_nav.cli import add_world_arguments
from sim_bridge.geometry import SimError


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
                        help='sim_bridge preset: nominal, reality_gap, domain_randomization, '
                        'real_scarab')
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
    now, held = hold_for_recorder(commands, args.record)
    processes = start(now, log_dir)
    code = 0
    try:
        ends = run_episodes(args, processes, held, log_dir)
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
