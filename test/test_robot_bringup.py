"""
``macn_robot``: the robot stack from one YAML; sim_bridge, started apart, stands in for the robot.

The bring-up is given only topic names (remapped to a ``/base`` namespace, as a robot's driver
would publish them) and never learns that a simulator is behind them.
"""

from dataclasses import replace
import glob
import json
import math
import os
from pathlib import Path
import resource
import signal
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from macn_nav import placement
from macn_nav.bags import BagReader
from macn_nav.bringup import load_robot_config, robot_commands, RobotConfigError
from macn_nav.cli import robot
from macn_nav.events import EPISODE_TOPIC, EpisodeEvent
from macn_nav.nodes.qos import latched_qos
from macn_nav.placement import profile_warning, real_time, real_time_refusal
from nav_msgs.msg import Odometry
import pytest
from rcl_interfaces.srv import GetParameters
from rclpy.serialization import deserialize_message
from std_msgs.msg import String
from std_srvs.srv import Trigger
import yaml

from ros_harness import policy_values, REPO_ROOT, start_episode  # noqa: I100 - test helper module

ROBOT = [sys.executable, '-m', 'macn_nav.cli.robot']
UDP_ONLY = REPO_ROOT / 'params' / 'fastdds_udp_only.xml'
LOOPBACK = REPO_ROOT / 'params' / 'fastdds_loopback_udp.xml'
# Above macn_robot's own stop (10 s per node, then SIGKILL): at teardown it ends its nodes itself.
ROBOT_STOP_S = 45.0
BASE = {'scan': '/base/scan', 'cmd_vel': '/base/cmd_vel', 'odom': '/base/odom'}


def write_config(path, **settings):
    """Write a robot YAML: ``settings`` for macn_robot, a TwistStamped policy, odometry goals."""
    sections = {
        'macn_robot': {'ros__parameters': {'log_dir': str(path.parent / 'logs'),
                                           'remap': dict(BASE), **settings}},
        'policy_node': {'ros__parameters': {'cmd_vel_stamped': True,
                                            'cmd_vel_frame_id': 'scarab'}},
        # A goal far away: the episode runs until the test ends it.
        'goal_checker': {'ros__parameters': {'pose_source': 'odometry', 'goal.x': 50.0,
                                             'goal.y': 50.0, 'goal.radius': 0.5}},
    }
    path.write_text(yaml.safe_dump(sections))
    return path


def test_the_shipped_yaml_starts_the_policy_and_the_goal_checker():
    config = load_robot_config(REPO_ROOT / 'params' / 'robot.yaml')
    commands = dict(robot_commands(config))
    assert list(commands) == ['policy_node', 'goal_checker']
    for argv in commands.values():
        assert argv[argv.index('--params-file') + 1] == config.path
        assert '-r' in argv and 'scan:=/scan' in argv and 'pose:=/vicon/scarab/pose' in argv
    assert 'macn_nav.nodes.policy_node' in commands['policy_node']
    assert not any('checkpoint:=' in arg for arg in commands['policy_node'])


def test_every_option_of_the_yaml_reaches_the_commands(tmp_path, monkeypatch):
    last = str(max(os.sched_getaffinity(0)))
    path = write_config(tmp_path / 'robot.yaml', checkpoint='/w/ft.safetensors', managed=True,
                        learner=True, record=str(tmp_path / 'bag'), control_cpus='0',
                        learner_cpus=last)
    commands = dict(robot_commands(load_robot_config(path)))
    assert list(commands) == ['policy_node', 'goal_checker', 'learner_node', 'recorder']
    assert commands['policy_node'][:4] == ['taskset', '-c', '0', sys.executable]
    assert commands['learner_node'][:4] == ['taskset', '-c', last, sys.executable]
    assert all(commands[name][0] == sys.executable for name in ('goal_checker', 'recorder'))
    assert 'macn_nav.nodes.managed_policy_node' in commands['policy_node']
    # Refused at load where this process may not take it: its command line alone here.
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    real_time = dict(robot_commands(replace(load_robot_config(path), control_priority=10)))
    assert real_time['policy_node'][:12] == [
        'taskset', '-c', '0', 'env', '-u', 'ROS_LOCALHOST_ONLY',
        f'FASTRTPS_DEFAULT_PROFILES_FILE={LOOPBACK}',
        'ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT', 'chrt', '--fifo', '10', sys.executable]
    for name in ('policy_node', 'learner_node'):
        argv = commands[name]
        # After the params file, so that it wins over the node's section.
        assert argv.index('checkpoint:=/w/ft.safetensors') > argv.index('--params-file')
    assert not any('checkpoint' in arg for arg in commands['goal_checker'])
    recorder = commands['recorder']
    assert recorder[recorder.index('-o') + 1] == str(tmp_path / 'bag')
    assert {'/base/scan', '/base/cmd_vel', '/base/odom', '/macn/decision'} <= set(recorder)
    assert '/scan' not in recorder


def test_a_real_time_policy_keeps_fast_dds_sender_thread_out_of_real_time(tmp_path, monkeypatch):
    for profile in (UDP_ONLY, LOOPBACK):  # and shared memory out (test_dds_loopback_only.py)
        shipped = profile.read_text()
        assert '<builtin_controllers_sender_thread>' in shipped
        assert '<scheduling_policy>0</scheduling_policy>' in shipped  # SCHED_OTHER
        assert '<useBuiltinTransports>false</useBuiltinTransports>' in shipped
    monkeypatch.delenv('FASTRTPS_DEFAULT_PROFILES_FILE', raising=False)
    monkeypatch.delenv('FASTDDS_DEFAULT_PROFILES_FILE', raising=False)
    assert real_time(0, ['node']) == ['node']
    assert profile_warning() == ''
    # Off LOCALHOST the range stays as it is; Humble's ROS_LOCALHOST_ONLY means LOCALHOST.
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    assert real_time(10, ['node']) == ['env', f'FASTRTPS_DEFAULT_PROFILES_FILE={UDP_ONLY}',
                                       'chrt', '--fifo', '10', 'node']
    monkeypatch.delenv('ROS_AUTOMATIC_DISCOVERY_RANGE')
    monkeypatch.setenv('ROS_LOCALHOST_ONLY', '1')
    assert f'FASTRTPS_DEFAULT_PROFILES_FILE={LOOPBACK}' in real_time(10, ['node'])
    # A profiles file of the user's own is kept; one that does not place the thread is warned of.
    own = tmp_path / 'own.xml'
    own.write_text('<profiles/>\n')
    monkeypatch.setenv('FASTDDS_DEFAULT_PROFILES_FILE', str(own))
    assert real_time(10, ['node']) == ['chrt', '--fifo', '10', 'node']
    warning = profile_warning()
    assert f'FASTDDS_DEFAULT_PROFILES_FILE={own} is used as it is' in warning
    assert str(UDP_ONLY) in warning
    monkeypatch.setenv('FASTDDS_DEFAULT_PROFILES_FILE', str(UDP_ONLY))
    assert profile_warning() == ''
    # An install without the shipped profile is refused at load, before any chrt.
    monkeypatch.setattr(placement, 'params_dirs', lambda: [])
    assert 'is in no params folder of macn_nav' in real_time_refusal(10)


def locked_in_child(prefix) -> tuple:
    """Ask a child started through ``prefix`` to :func:`placement.lock_memory`: its say, VmLck."""
    code = ('import json, sys; from macn_nav.placement import lock_memory; '
            'print(json.dumps(lock_memory()), flush=True); sys.stdin.read()')
    child = subprocess.Popen(prefix + [sys.executable, '-c', code], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    try:
        outcome = json.loads(child.stdout.readline())
        return outcome, locked_kb(child.pid)
    finally:
        child.stdin.close()
        assert child.wait(timeout=60) == 0


def locked_kb(pid) -> int:
    """Read the memory process ``pid`` holds locked (VmLck, kB)."""
    with open(f'/proc/{pid}/status') as status:
        return next(int(line.split()[1]) for line in status if line.startswith('VmLck'))


def test_a_real_time_process_locks_its_memory_or_says_why_not():
    assert placement.lock_memory() is None  # this process is not real-time: nothing to do
    assert locked_in_child([]) == (None, 0)
    if real_time_refusal(10) != '':
        pytest.skip('a child of this process may not run real-time here')
    (locked, reason), held_kb = locked_in_child(['chrt', '--fifo', '10'])
    assert locked == (held_kb > 0), (reason, held_kb)
    assert reason.startswith('memory locked' if locked else 'memory not locked (')
    # Without CAP_IPC_LOCK (setpriv, util-linux) and under a 64 kB limit it cannot lock.
    (locked, reason), held_kb = locked_in_child(
        ['setpriv', '--bounding-set', '-ipc_lock', 'prlimit', '--memlock=65536', 'chrt',
         '--fifo', '10'])
    assert (locked, held_kb) == (False, 0)
    assert reason.startswith('memory not locked (Cannot allocate memory)'), reason
    assert 'CAP_IPC_LOCK or a memlock limit' in reason


@pytest.mark.parametrize('text, reason', [
    ('policy_node: {ros__parameters: {}}\n', 'no macn_robot: ros__parameters'),
    ('macn_robot: {ros__parameters: {learnr: true}}\n', "unknown macn_robot keys ['learnr']"),
    ('macn_robot: {ros__parameters: {learner: 1}}\n', 'macn_robot.learner must be a bool'),
    ('macn_robot: {ros__parameters: {remap: {scan: 3}}}\n', 'must be a topic name'),
    ("macn_robot: {ros__parameters: {control_cpus: 'first'}}\n", 'is not a CPU list'),
    ("macn_robot: {ros__parameters: {learner_cpus: '0,100000'}}\n", 'names CPUs [100000]'),
    ("macn_robot: {ros__parameters: {control_cpus: '1-0'}}\n", 'the range 1-0 is empty'),
    ('macn_robot: {ros__parameters: {control_cpus: 0}}\n', 'control_cpus must be a str'),
    ('macn_robot: {ros__parameters: {control_priority: 100}}\n',
     '100 is not a real-time priority (1 to 99; 0: none)'),
    ('macn_robot: {ros__parameters: {control_priority: -1}}\n', '-1 is not a real-time'),
    ('macn_robot: {ros__parameters: {control_priority: true}}\n', 'must be a int'),
    ('macn_robot: {ros__parameters: {}}\ngoal_checker: {goal.x: 1.0}\n',
     'goal_checker has no ros__parameters'),
    ('macn_robot: [\n', 'is not valid YAML'),
])
def test_a_yaml_it_cannot_use_is_one_line_and_exit_2(tmp_path, capsys, text, reason):
    path = tmp_path / 'robot.yaml'
    path.write_text(text)
    with pytest.raises(RobotConfigError, match='robot.yaml'):
        load_robot_config(path)
    assert robot.main([str(path)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and reason in err and str(path) in err, err


def test_a_real_time_priority_it_may_not_take_is_one_line_and_exit_2(tmp_path):
    path = write_config(tmp_path / 'robot.yaml', control_priority=10)
    if resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= 10:
        pytest.skip('this machine gives every process real-time priority 10 (rtprio)')
    # Where this process has CAP_SYS_NICE, its child goes without (setpriv, util-linux).
    without = ['setpriv', '--bounding-set', '-sys_nice'] if real_time_refusal(10) == '' else []
    result = subprocess.run(without + ROBOT + [str(path)], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result
    assert 'control_priority: priority 10 refused (chrt: ' in result.stderr
    assert 'it needs CAP_SYS_NICE or an rtprio limit of at least 10' in result.stderr


def test_the_robot_bring_up_imports_no_simulator():
    code = ('import json, sys, macn_nav.cli.robot; print(json.dumps(sorted({name.split(".")[0] '
            "for name in sys.modules} & {'pybullet', 'gymnasium', 'sim_bridge'})))")
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0 and json.loads(result.stdout) == [], result.stderr


def start_stand_in_robot(launch):
    """sim_bridge on the base's topics, taking TwistStamped like a Jazzy diff_drive_controller."""
    remaps = [item for source, target in BASE.items() for item in ('-r', f'{source}:={target}')]
    return launch([sys.executable, '-m', 'sim_bridge.node', '--ros-args', '-p',
                   'cmd_vel_stamped:=true', *remaps], name='sim_bridge',
                  ready_line='simulating circuit')


def is_zero(message) -> bool:
    return (message.twist.linear.x, message.twist.angular.z) == (0.0, 0.0)


def test_macn_robot_drives_the_robot_and_ctrl_c_leaves_a_zero_command_last(launch, ros_node,
                                                                           tmp_path):
    sim = start_stand_in_robot(launch)
    bag = tmp_path / 'bag'
    config = write_config(tmp_path / 'robot.yaml', managed=True, record=str(bag))
    bringup = launch(ROBOT + [str(config)], name='macn_robot', ready_line='running;',
                     timeout=180.0, stop_timeout=ROBOT_STOP_S)
    for name in ('policy_node', 'goal_checker', 'recorder'):
        log = bringup.search(rf'^{name}: pid \d+, log (\S+)')
        assert log and os.path.isfile(log.group(1)), bringup.log()

    commands, odoms, events = [], [], []
    node = ros_node.node
    node.create_subscription(TwistStamped, '/base/cmd_vel', commands.append, 10)
    node.create_subscription(Odometry, '/base/odom', odoms.append, 10)
    node.create_subscription(String, EPISODE_TOPIC,
                             lambda m: events.append(EpisodeEvent.from_json(m.data)),
                             latched_qos())
    health = {}  # the policy's newest /diagnostics values
    node.create_subscription(DiagnosticArray, '/diagnostics',
                             lambda array: health.update(policy_values(array)), 10)
    start = node.create_client(Trigger, '/goal_checker/start_episode')
    assert start.wait_for_service(timeout_sec=30.0)

    def started_with_a_pose():
        # The goal checker follows the base's odometry: a start event knows the pose. One
        # started before its first odometry message does not; the operator starts again.
        start_episode(ros_node, start, events, timeout=30.0)
        return any(e.event == 'start' and e.pose is not None for e in events)
    assert ros_node.spin_until(started_with_a_pose, timeout=60.0), events
    # The bag must hold the drive: measure it from when the policy's cmd_vel writer has matched
    # the robot's, this test's and the recorder's readers (as the policy reports it).
    assert ros_node.spin_until(lambda: int(health.get('cmd_vel_subscribers', 0)) >= 3,
                               timeout=60.0), health
    assert ros_node.spin_until(lambda: odoms, timeout=30.0)
    origin = odoms[-1].pose.pose.position

    def driven():
        position = odoms[-1].pose.pose.position
        return any(not is_zero(c) for c in commands) and math.hypot(
            position.x - origin.x, position.y - origin.y) > 0.05
    assert ros_node.spin_until(driven, timeout=60.0), bringup.log()
    assert {c.header.frame_id for c in commands} == {'scarab'}

    # Ctrl-C: forwarded to every node; the policy's final zero is the last command, recorded.
    assert bringup.stop(signal.SIGINT, timeout=60.0) == 0, bringup.log()
    assert ros_node.spin_until(lambda: is_zero(commands[-1]), timeout=10.0)
    bringup.wait_for_line(r'^stopped: policy_node 0, goal_checker 0, recorder 0', timeout=5.0)
    recorded = [deserialize_message(message.data, TwistStamped)
                for message in BagReader(bag).messages(topics=['/base/cmd_vel'])]
    assert any(not is_zero(c) for c in recorded) and is_zero(recorded[-1])
    assert sim.running(), 'the bring-up touched the robot'


def threads(pid) -> list:
    """``(name, scheduling class)`` of each thread of ``pid`` (``os.SCHED_*``)."""
    tasks = os.listdir(f'/proc/{pid}/task')
    return [(Path(f'/proc/{pid}/task/{task}/comm').read_text().strip(),
             os.sched_getscheduler(int(task))) for task in tasks]


def thread_classes(pid) -> list:
    """Return the scheduling class of each thread of ``pid``, sorted (``os.SCHED_*``)."""
    return sorted(kind for _, kind in threads(pid))


def real_time_threads() -> list:
    """``(pid, tid, name, priority, CPUs)`` of every user-space real-time thread, for a report."""
    found = []
    for stat_path in glob.glob('/proc/[0-9]*/task/[0-9]*/stat'):
        try:
            with open(stat_path) as stat:
                name, fields = stat.read().rsplit(')', 1)
            fields = fields.split()
            tid = int(stat_path.split('/')[4])
            # Field 9 (the task's flags) marks kernel threads (PF_KTHREAD); 40, 41: rt_priority
            # and policy, counted from the state (field 3), which starts ``fields``.
            kernel_thread = int(fields[6]) & 0x00200000
            if kernel_thread or int(fields[38]) not in (os.SCHED_FIFO, os.SCHED_RR):
                continue
            found.append((int(stat_path.split('/')[2]), tid, name.split('(', 1)[1],
                          int(fields[37]), sorted(os.sched_getaffinity(tid))))
        except (OSError, IndexError, ValueError):
            continue  # exited while listed
    return found


def test_control_cpus_pin_every_thread_of_the_policy(launch, ros_node, tmp_path):
    control = max(os.sched_getaffinity(0))
    # Real time too where a child may take it (CAP_SYS_NICE and a real-time budget).
    priority = 10 if real_time_refusal(10) == '' else 0
    config = write_config(tmp_path / 'robot.yaml', control_cpus=str(control),
                          control_priority=priority)
    bringup = launch(ROBOT + [str(config)], name='macn_robot', ready_line='running;',
                     timeout=180.0, stop_timeout=ROBOT_STOP_S)
    policy = int(bringup.search(r'^policy_node: pid (\d+)').group(1))
    checker = int(bringup.search(r'^goal_checker: pid (\d+)').group(1))
    # Once it is ready its DDS threads exist too: every one on the control CPU.
    log = tmp_path / 'logs' / 'policy_node.log'
    # Starting takes a few seconds of CPU: a real-time policy that cannot get them in 120 s
    # shares its CPU with another real-time thread that will not yield, which the report names.
    assert ros_node.spin_until(lambda: 'policy ready' in log.read_text(), timeout=120.0), (
        f'real-time threads (pid, tid, name, priority, CPUs): {real_time_threads()}')
    assert {os.sched_getaffinity(int(task)) == {control}
            for task in os.listdir(f'/proc/{policy}/task')} == {True}
    assert os.sched_getaffinity(checker) == os.sched_getaffinity(0)
    if priority:
        # Every thread real-time but two: the weights loader, which leaves it as it starts, and
        # Fast DDS's asynchronous sender, started out of it by the profile (placement.real_time).
        def loader_left():
            classes = thread_classes(policy)
            return classes.count(os.SCHED_OTHER) == 2 and set(classes) == {
                os.SCHED_OTHER, os.SCHED_FIFO}
        assert ros_node.spin_until(loader_left, timeout=10.0), thread_classes(policy)
        assert [name for name, kind in threads(policy) if kind == os.SCHED_OTHER
                and name.startswith('dds.asyn.')], threads(policy)
        assert os.sched_getparam(policy).sched_priority == priority
        assert set(thread_classes(checker)) == {os.SCHED_OTHER}
        # The real-time process locks its memory (or says why not); the other does not try.
        assert ros_node.spin_until(lambda: 'memory locked' in log.read_text() or
                                   'memory not locked (' in log.read_text(), timeout=30.0)
        assert ('memory locked' in log.read_text()) == (locked_kb(policy) > 0), log.read_text()
        assert locked_kb(checker) == 0
    assert bringup.stop(signal.SIGINT, timeout=60.0) == 0, bringup.log()


def test_macn_robot_exits_non_zero_when_a_node_dies(launch, ros_node, tmp_path):
    config = write_config(tmp_path / 'robot.yaml')
    bringup = launch(ROBOT + [str(config)], name='macn_robot', ready_line='running;',
                     timeout=180.0, stop_timeout=ROBOT_STOP_S)
    # Both nodes up (their services answer), then the policy dies.
    for service in ('/goal_checker/start_episode', '/policy_node/get_parameters'):
        client = ros_node.node.create_client(
            Trigger if 'episode' in service else GetParameters, service)
        assert client.wait_for_service(timeout_sec=60.0), service
    policy = int(bringup.search(r'^policy_node: pid (\d+)').group(1))
    checker = int(bringup.search(r'^goal_checker: pid (\d+)').group(1))
    os.kill(policy, signal.SIGKILL)
    assert bringup.process.wait(timeout=60.0) == 1, bringup.log()
    died = bringup.wait_for_line(r'error: policy_node exited with -9; its log: (\S+);',
                                 timeout=5.0)
    assert died.group(1).endswith('policy_node.log')
    bringup.wait_for_line(r'^stopped: policy_node -9, goal_checker 0', timeout=5.0)
    assert not os.path.exists(f'/proc/{checker}'), 'the goal checker was left running'


def exited(pid) -> bool:
    """Tell whether the process has ended: gone, or a zombie not reaped yet by its new parent."""
    try:
        with open(f'/proc/{pid}/stat') as stat:
            return stat.read().rsplit(')', 1)[1].split()[0] in 'ZX'
    except FileNotFoundError:
        return True


def test_a_killed_macn_robot_takes_its_nodes_with_it(launch, ros_node, tmp_path):
    config = write_config(tmp_path / 'robot.yaml')
    bringup = launch(ROBOT + [str(config)], name='macn_robot', ready_line='running;',
                     timeout=180.0, stop_timeout=ROBOT_STOP_S)
    nodes = {name: int(bringup.search(rf'^{name}: pid (\d+)').group(1))
             for name in ('policy_node', 'goal_checker')}
    log = tmp_path / 'logs' / 'policy_node.log'
    assert ros_node.spin_until(lambda: 'policy ready' in log.read_text(), timeout=120.0)
    # No chance to stop them itself: each gets SIGINT from the kernel as on Ctrl-C.
    os.kill(bringup.process.pid, signal.SIGKILL)
    assert ros_node.spin_until(lambda: all(map(exited, nodes.values())), timeout=60.0), {
        name: exited(pid) for name, pid in nodes.items()}
