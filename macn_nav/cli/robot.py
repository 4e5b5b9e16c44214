"""
``macn_robot``: the policy stack on a real robot from one YAML, without ``ros2 launch``.

Starts ``policy_node`` (or ``managed_policy_node``, then configured and activated here, like
nav2's lifecycle manager with autostart), ``goal_checker`` and, when the YAML says so,
``learner_node`` and ``macn_bag record``, each as a process with its log in ``log_dir``. The
YAML's ``macn_robot`` section holds the bring-up's settings (checkpoint, remaps, learner, record,
log_dir, managed); it is also every node's ``--params-file``, so each node reads its own section
(goal region and pose source in ``goal_checker``, ``cmd_vel_stamped`` in ``policy_node``, ...).
The nodes talk to whatever drives the robot on the remapped topics; DDS discovery is the
environment's.

It runs until Ctrl-C (SIGINT) or SIGTERM, which it forwards to each node in turn, the policy
first (its final zero command goes out while the recorder still records); it exits 0 when every
node stopped cleanly. When a node dies it says which, with its log, stops the others and exits
1; killed itself, even by SIGKILL, its nodes are interrupted as on Ctrl-C (the kernel sends
them SIGINT). A YAML it cannot use is one line and exit 2. Example:
``macn_robot params/robot.yaml``.
"""

import argparse
import os
import signal
import sys

from macn_nav.bringup import activate_managed, load_robot_config, log_path, robot_commands
from macn_nav.bringup import RobotConfigError, start, stop, supervise
from macn_nav.placement import profile_warning


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog='macn_robot', description=__doc__.splitlines()[1],
                                     epilog='The shipped example: params/robot.yaml, installed '
                                     'as $(ros2 pkg prefix macn_nav)/share/macn_nav/params/'
                                     'robot.yaml; copy and edit it.')
    parser.add_argument('config', help='the robot YAML (macn_robot section plus node sections)')
    parser.add_argument('--dry-run', action='store_true',
                        help='print each command line and exit, starting nothing')
    return parser.parse_args(argv)


def main(argv=None):
    """Bring the policy stack up on a robot and supervise it until Ctrl-C or a node dies."""
    args = parse_args(argv)
    try:
        config = load_robot_config(args.config)
    except RobotConfigError as error:
        print(f'macn_robot: {error}', file=sys.stderr)
        return 2
    commands = robot_commands(config)
    warning = profile_warning() if config.control_priority else ''
    if warning:
        print(f'macn_robot: warning: control_priority: {warning}', file=sys.stderr, flush=True)
    if args.dry_run:
        for name, argv_ in commands:
            print(f'{name}: {" ".join(argv_)}')
        return 0
    requests = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: requests.append(signum))
    log_dir = os.path.abspath(config.log_dir)
    os.makedirs(log_dir, exist_ok=True)
    processes = start(commands, log_dir, local_only=False)
    for name, process, _ in processes:
        print(f'{name}: pid {process.pid}, log {log_path(log_dir, name)}', flush=True)
    code = 0
    try:
        problem = activate_managed(processes, lambda: requests) if config.managed else None
        if problem is not None:
            print(f'error: {problem}; logs in {log_dir}', file=sys.stderr, flush=True)
            code = 1
        else:
            print('running; Ctrl-C stops every node (the policy sends a final zero command)',
                  flush=True)
            died = supervise(processes, lambda: requests)
            if died is not None:
                print(f'error: {died[0]} exited with {died[1]}; its log: '
                      f'{log_path(log_dir, died[0])}; stopping the others', file=sys.stderr,
                      flush=True)
                code = 1
    finally:
        codes = stop(processes, one_by_one=True)
    unclean = {name: value for name, value in codes.items() if value != 0}
    if code == 0 and unclean:
        print(f'error: not stopped cleanly: {unclean}; logs in {log_dir}', file=sys.stderr)
        code = 1
    print(f'stopped: {", ".join(f"{name} {value}" for name, value in codes.items())}'
          + (f'; bag: {os.path.abspath(config.record)}' if config.record else ''), flush=True)
    return code


if __name__ == '__main__':
    sys.exit(main())
