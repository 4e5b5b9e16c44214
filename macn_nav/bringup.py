"""
The stacks as processes: simulated (``sim_bridge``, ``goal_checker``, ``policy_node``) or robot.

:func:`node_commands` gives each process's command line in simulation, :func:`robot_commands`
on a robot (from a :class:`RobotConfig`, :func:`load_robot_config`; no simulator is imported for
it), :func:`start` launches them on the same topics (in simulation DDS discovery stays on this
machine, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, unless the environment already says
otherwise), :func:`run_episodes` counts the episodes' ends on ``macn/episode``,
:func:`supervise` waits for a stop request or a dead node, :func:`activate_managed` takes a
managed node through configure and activate, and :func:`stop` ends them (SIGINT, then SIGKILL);
a launcher that dies, even by SIGKILL, interrupts them too.
``macn_bringup``, ``macn_robot`` and the benchmarks drive the stacks with these; only
:func:`run_episodes` and :func:`activate_managed` import rclpy, when called.
"""

import ctypes
from dataclasses import dataclass
import functools
import os
import signal
import subprocess
import sys
import time
from typing import Tuple

from macn_nav.bags import DEFAULT_TOPICS, RECORDER_NODE
from macn_nav.events import DECISION_TOPIC, EPISODE_TOPIC, EpisodeEvent, PayloadError
from macn_nav.goal import region_to_dict
from macn_nav.params_files import read_yaml
from macn_nav.placement import pinned, pinning_refusal, real_time, real_time_refusal
from macn_nav.tasks import world_options

ROBOT_SECTION = 'macn_robot'
"""The key of the bring-up's own settings in a robot YAML (beside the nodes' sections)."""

ROBOT_NODES = ('policy_node', 'goal_checker', 'learner_node')


def _parameter(name, value) -> list:
    """``-p name:=value``, a tuple spelt as a YAML list (``[1.0, 2.0, 0.0]``) for rcl."""
    return ['-p', f'{name}:={list(value) if isinstance(value, (tuple, list)) else value}']


def node_commands(args):
    """
    ``(name, argv)`` of every process of the stack.

    Builds the world first: an unknown world or an impossible map task raises ``SimError``.
    """
    from macn_nav.weights import default_checkpoint
    from sim_bridge.worlds import get_world, WORLDS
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


def log_path(log_dir, name) -> str:
    """Where :func:`start` writes the output of process ``name``."""
    return os.path.join(log_dir, f'{name}.log')


PR_SET_PDEATHSIG = 1
"""prctl(2)'s option: the signal a process gets when the thread that started it exits."""


def _interrupted_with_parent(prctl, parent: int):
    prctl(PR_SET_PDEATHSIG, signal.SIGINT)
    if os.getppid() != parent:  # gone already: it would never send the signal
        os._exit(1)


def interrupted_with_this_thread():
    """
    Return a ``preexec_fn`` that has the child interrupted (SIGINT) when this thread ends.

    A launcher that dies, even by SIGKILL, must not leave its nodes running unsupervised, a
    policy still driving: on SIGINT each node stops as on Ctrl-C (the policy with its final
    zero command). The kernel sends it when the thread that started the child exits (prctl(2),
    ``PR_SET_PDEATHSIG``), so start children from a thread that outlives them (the main one).
    Kept across ``exec`` (``taskset`` and ``chrt`` exec the node). libc's ``prctl`` is looked up
    here, so that the child takes no loader lock between fork and exec.
    """
    return functools.partial(_interrupted_with_parent, ctypes.CDLL(None).prctl, os.getpid())


def start(commands, log_dir, local_only=True):
    """
    Start every ``(name, argv)`` in its own session, logging to ``log_dir/<name>.log``.

    Each is interrupted (SIGINT) when this process dies, :func:`interrupted_with_this_thread`.
    ``local_only``: DDS discovery on this machine unless the environment says otherwise (the
    simulated stack); a robot's nodes keep the environment's discovery as it is.
    """
    env = dict(os.environ)
    if local_only:
        env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONUNBUFFERED'] = '1'
    with_parent = interrupted_with_this_thread()
    processes = []
    for name, argv in commands:
        log = open(log_path(log_dir, name), 'w')
        processes.append((name, subprocess.Popen(
            argv, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
            preexec_fn=with_parent), log))
    return processes


def stop(processes, timeout=10.0, one_by_one=False):
    """
    SIGINT every started process group, SIGKILL those still alive after ``timeout`` s.

    ``one_by_one``: in the order given, each stopped before the next is signalled (the policy
    sends its final zero while the recorder still records). Returns ``{name: exit code}``.
    """
    groups = [[entry] for entry in processes] if one_by_one else [processes]
    for group in groups:
        for _, process, _ in group:
            if process.poll() is None:
                try:
                    os.killpg(process.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout
        for _, process, log in group:
            try:
                process.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()
            log.close()
    return {name: process.returncode for name, process, _ in processes}


def first_exit(processes):
    """``(name, exit code)`` of a process that has exited, or None while all run."""
    for name, process, _ in processes:
        if process.poll() is not None:
            return name, process.returncode
    return None


def supervise(processes, stopping, poll=0.1):
    """Wait until ``stopping()`` (returns None) or a process exits (returns its name, code)."""
    while not stopping():
        exited = first_exit(processes)
        if exited is not None:
            return exited
        time.sleep(poll)
    return None


class RobotConfigError(ValueError):
    """A robot YAML that cannot be used; the message names the file and the problem."""


ROBOT_KEYS = {'checkpoint': str, 'managed': bool, 'learner': bool, 'record': str,
              'log_dir': str, 'remap': dict, 'control_cpus': str, 'learner_cpus': str,
              'control_priority': int}


@dataclass(frozen=True)
class RobotConfig:
    """The bring-up's settings of a robot YAML's ``macn_robot`` section."""

    path: str
    """The YAML; every node gets it as ``--params-file`` and reads its own section."""

    checkpoint: str = ''
    """Weights of policy_node and learner_node (``-p checkpoint:=``); '': their sections'."""

    managed: bool = False
    """Run ``managed_policy_node``, taken through configure and activate by the bring-up."""

    learner: bool = False
    """Also run ``learner_node`` (on-robot fine-tuning)."""

    record: str = ''
    """Bag directory of a ``macn_bag record`` of the robot's topics; '': no recording."""

    log_dir: str = 'runs/robot_logs'
    """Where each process's log goes (``<name>.log``)."""

    remap: Tuple[Tuple[str, str], ...] = ()
    """``(from, to)`` topic remaps, given to every node."""

    control_cpus: str = ''
    """CPUs of ``policy_node`` (a ``taskset`` list: ``'0'``, ``'0,2'``, ``'0-1'``); '': any.

    The control path's core: the lidar and base drivers belong there too, the learner elsewhere
    (BENCHMARKS.md, "Control loop over DDS": so pinned, an updating learner on the other core
    moved the scan -> decision p99 by 1.1x instead of 1.7x)."""

    learner_cpus: str = ''
    """CPUs of ``learner_node`` (a ``taskset`` list); '': any."""

    control_priority: int = 0
    """``policy_node``'s ``SCHED_FIFO`` priority, 1-99 (``chrt --fifo``); 0: the normal class.

    Woken by a scan or its timer, the policy then runs at once instead of after the slice of
    whatever shares its core (the drivers); its weights loader stays an ordinary thread
    (:func:`macn_nav.nodes.policy_loop.leave_real_time`). Needs ``CAP_SYS_NICE`` or an
    ``rtprio`` limit."""


def load_robot_config(path) -> RobotConfig:
    """Read a robot YAML; raises :class:`RobotConfigError` with the reason."""
    data = read_yaml(path, RobotConfigError, 'robot YAML')
    section = data.get(ROBOT_SECTION) if isinstance(data, dict) else None
    settings = section.get('ros__parameters') if isinstance(section, dict) else None
    if not isinstance(settings, dict):
        raise RobotConfigError(f'{path}: no {ROBOT_SECTION}: ros__parameters: mapping')
    unknown = sorted(set(settings) - set(ROBOT_KEYS))
    if unknown:
        raise RobotConfigError(f'{path}: unknown {ROBOT_SECTION} keys {unknown} (known: '
                               f'{sorted(ROBOT_KEYS)})')
    for key, value in settings.items():
        if not isinstance(value, ROBOT_KEYS[key]) or isinstance(value, bool) is not (
                ROBOT_KEYS[key] is bool):  # YAML's true is an int to Python
            raise RobotConfigError(f'{path}: {ROBOT_SECTION}.{key} must be a '
                                   f'{ROBOT_KEYS[key].__name__}, got {value!r}')
    remap = settings.get('remap', {})
    if not all(isinstance(target, str) and target for target in remap.values()):
        raise RobotConfigError(f'{path}: every {ROBOT_SECTION}.remap value must be a topic '
                               f'name, got {remap!r}')
    for node in ROBOT_NODES:
        if node in data and not isinstance((data[node] or {}).get('ros__parameters'), dict):
            raise RobotConfigError(f'{path}: {node} has no ros__parameters: mapping')
    refusals = {key: pinning_refusal(settings[key])
                for key in ('control_cpus', 'learner_cpus') if settings.get(key)}
    if settings.get('control_priority'):
        refusals['control_priority'] = real_time_refusal(settings['control_priority'])
    for key, refusal in refusals.items():
        if refusal:
            raise RobotConfigError(f'{path}: {ROBOT_SECTION}.{key}: {refusal}')
    values = {key: value for key, value in settings.items() if key != 'remap'}
    return RobotConfig(path=os.path.abspath(path), remap=tuple(remap.items()), **values)


def recorded_topics(remap) -> list:
    """Name the recorder's default topics under the robot's remaps (``scan: /base/scan``)."""
    targets = {'/' + source.lstrip('/'): target for source, target in remap}
    return [targets.get(topic, topic) for topic in DEFAULT_TOPICS]


def robot_commands(config: RobotConfig):
    """``(name, argv)`` of every process on a robot, the policy first and the recorder last."""
    python = [sys.executable, '-m']
    ros = ['--ros-args', '--params-file', config.path]
    for source, target in config.remap:
        ros += ['-r', f'{source}:={target}']
    weights = ['-p', f'checkpoint:={config.checkpoint}'] if config.checkpoint else []
    policy = 'macn_nav.nodes.managed_policy_node' if config.managed else \
        'macn_nav.nodes.policy_node'
    commands = [('policy_node', pinned(config.control_cpus, real_time(
                    config.control_priority, python + [policy] + ros + weights))),
                ('goal_checker', python + ['macn_nav.nodes.goal_checker'] + ros)]
    if config.learner:
        commands.append(('learner_node', pinned(config.learner_cpus, python + [
            'macn_nav.nodes.learner_node'] + ros + weights)))
    if config.record:
        commands.append(('recorder', python + ['macn_nav.cli.bag', 'record', '-o',
                                               config.record, *recorded_topics(config.remap)]))
    return commands


def activate_managed(processes, stopping, node='policy_node', timeout=120.0):
    """
    Take managed node ``node`` through configure and activate; None, or why it did not.

    Gives up when ``stopping()``, when a process exits, or after ``timeout`` s.
    """
    import rclpy
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    client_node = rclpy.create_node('macn_robot', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client_node)
    client = client_node.create_client(ChangeState, f'/{node}/change_state')
    deadline = time.monotonic() + timeout

    def wait(done, what):
        while not done():
            exited = first_exit(processes)
            if exited is not None:
                return f'{exited[0]} exited with {exited[1]} during {what}'
            if stopping():
                return f'stopped during {what}'
            if time.monotonic() > deadline:
                return f'no {what} within {timeout} s'
            executor.spin_once(timeout_sec=0.1)
        return None
    try:
        problem = wait(client.service_is_ready, f'{node}/change_state service')
        for transition in ('configure', 'activate'):
            if problem is not None:
                break
            transition_id = getattr(Transition, f'TRANSITION_{transition.upper()}')
            future = client.call_async(ChangeState.Request(
                transition=Transition(id=transition_id)))
            problem = wait(future.done, transition)
            if problem is None and not future.result().success:
                problem = f'{node} refused to {transition} (its log says why)'
    finally:
        executor.shutdown()
        client_node.destroy_node()
        context.try_shutdown()
    return problem


REPLAY_INPUTS = ('/scan', '/' + DECISION_TOPIC)
"""What an open-loop replay of a recording needs from the first episode start on."""


def hold_for_recorder(commands, recording) -> Tuple[list, list]:
    """
    Split ``(name, argv)`` commands into those to start now and those to hold back.

    With a ``recording`` the goal checker is held: :func:`run_episodes` starts it once the
    recorder listens, so that its first episode start reaches the bag (the stack's topics are
    volatile: a recorder that joined late would miss it).
    """
    held = [command for command in commands if recording and command[0] == 'goal_checker']
    return [command for command in commands if command not in held], held


def recorder_subscribed(node) -> bool:
    """Whether the recorder has subscribed to every topic in :data:`REPLAY_INPUTS`."""
    return all(any(info.node_name == RECORDER_NODE
                   for info in node.get_subscriptions_info_by_topic(topic))
               for topic in REPLAY_INPUTS)


def run_episodes(args, processes, held=(), log_dir=''):
    """
    Count episode outcomes until ``args.episodes`` ended; returns the list of end events.

    ``held``: ``(name, argv)`` held back by :func:`hold_for_recorder`, started (into
    ``processes``, logging to ``log_dir``) once the recorder has subscribed to the replay's
    inputs.
    """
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
            if held and recorder_subscribed(node):
                processes.extend(start(held, log_dir))
                held = ()
            for name, process, _ in processes:
                if process.poll() is not None:
                    raise RuntimeError(f'{name} exited with {process.returncode}')
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return ends
