"""
The simulated stack as processes: ``sim_bridge``, ``goal_checker``, ``policy_node`` (a recorder).

:func:`node_commands` gives each process's command line, :func:`start` launches them on the same
topics (DDS discovery on this machine, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, unless the
environment already says otherwise), :func:`run_episodes` counts the episodes' ends on
``macn/episode`` and :func:`stop` ends them (SIGINT, then SIGKILL). ``macn_bringup`` and the
benchmarks drive the stack with these; only :func:`run_episodes` imports rclpy, when called.
"""

import os
import signal
import subprocess
import sys
import time

from macn_nav.events import EPISODE_TOPIC, EpisodeEvent, PayloadError
from macn_nav.goal import region_to_dict
from macn_nav.tasks import world_options
from sim_bridge.worlds import get_world, WORLDS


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
    """Start every ``(name, argv)`` in its own session, logging to ``log_dir/<name>.log``."""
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
    """SIGINT every started process group, SIGKILL those still alive after ``timeout`` s."""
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
    from macn_nav.nodes.qos import latched_qos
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
