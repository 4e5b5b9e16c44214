"""``policy_node`` over real DDS: rate, watchdog, bad scans, signals, parameters, hot-swap."""

import math
import signal
import sys
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist
from macn_nav.control import load_weights
from macn_nav.events import (Decision, DECISION_TOPIC, EPISODE_TOPIC, EpisodeEvent,
                             WEIGHTS_TOPIC, WeightsUpdate)
from macn_nav.nodes.policy_loop import PolicyLoop, STAGES
from macn_nav.nodes.policy_parameters import declare_policy_parameters
from macn_nav.nodes.qos import latched_qos
from macn_nav.scan import ScanSpec
import numpy as np
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan
from std_msgs.msg import String

from checkpoints import write_checkpoint  # noqa: I100 - test helper module
from test_scan_real_logs import hokuyo_scans

SPEC = ScanSpec()


def policy_argv(checkpoint, *parameters):
    argv = [sys.executable, '-m', 'macn_nav.nodes.policy_node', '--ros-args',
            '-p', f'checkpoint:={checkpoint}']
    for parameter in parameters:
        argv += ['-p', parameter]
    return argv


def make_scan(count=SPEC.beams, increment=SPEC.increment, angle_min=SPEC.angle_min,
              ranges=None, stamp_ns=None):
    scan = LaserScan()
    stamp_ns = time.time_ns() if stamp_ns is None else stamp_ns
    scan.header.stamp.sec, scan.header.stamp.nanosec = divmod(stamp_ns, 10 ** 9)
    scan.angle_min = angle_min
    scan.angle_increment = increment
    scan.angle_max = angle_min + (count - 1) * increment
    scan.range_min, scan.range_max = 0.02, 5.6
    scan.ranges = [2.0] * count if ranges is None else list(ranges)
    return scan


class Probe:
    """Publishes scans, records every cmd_vel and decision with its arrival time, and health."""

    def __init__(self, ros_node):
        self.ros = ros_node
        self.scans = ros_node.node.create_publisher(LaserScan, 'scan', qos_profile_sensor_data)
        self.commands, self.decisions, self.health = [], [], []
        ros_node.node.create_subscription(
            Twist, 'cmd_vel', lambda m: self.commands.append((time.monotonic(), m)), 10)
        ros_node.node.create_subscription(
            String, DECISION_TOPIC,
            lambda m: self.decisions.append(Decision.from_json(m.data)), 10)
        ros_node.node.create_subscription(
            DiagnosticArray, '/diagnostics', lambda m: self.health.extend(m.status), 10)

    def stream(self, seconds, rate=10.0, scan_factory=make_scan):
        """Publish scans at ``rate`` for ``seconds`` while spinning."""
        self.stream_until(lambda: False, seconds, rate, scan_factory)

    def stream_until(self, predicate, timeout, rate=10.0, scan_factory=make_scan) -> bool:
        """Publish scans at ``rate`` while spinning, until ``predicate()`` or ``timeout`` s."""
        deadline = time.monotonic() + timeout
        next_scan = time.monotonic()
        while time.monotonic() < deadline:
            if predicate():
                return True
            if time.monotonic() >= next_scan:
                self.scans.publish(scan_factory())
                next_scan += 1.0 / rate
            self.ros.executor.spin_once(timeout_sec=max(0.0, min(0.005, next_scan -
                                                                 time.monotonic())))
        return bool(predicate())

    def wait_driving(self, timeout=30.0):
        start = len(self.decisions)

        def driving():
            self.scans.publish(make_scan())
            self.ros.spin_for(0.05)
            return len(self.decisions) > start
        assert self.ros.spin_until(driving, timeout=timeout), 'policy never decided'


@pytest.fixture
def checkpoint(tmp_path):
    return write_checkpoint(tmp_path / 'policy.safetensors', version='test-v1')


@pytest.fixture
def policy(launch, checkpoint):
    return launch(policy_argv(checkpoint), name='policy_node', ready_line='policy ready')


@pytest.mark.parametrize('scan_rate', [10.0, 200.0])
def test_cmd_vel_rate_is_10_hz_with_scans_at_10_and_200_hz(policy, ros_node, scan_rate):
    probe = Probe(ros_node)
    probe.wait_driving()
    probe.commands.clear()
    probe.stream(5.0, rate=scan_rate)
    times = [arrival for arrival, _ in probe.commands]
    rate = (len(times) - 1) / (times[-1] - times[0])
    assert 9.0 <= rate <= 11.0, f'{rate:.2f} Hz'
    assert all(twist.linear.x > 0 for _, twist in probe.commands), 'robot stopped while fed'


def test_watchdog_stops_within_timeout_and_driving_resumes(policy, ros_node):
    probe = Probe(ros_node)
    probe.wait_driving()
    probe.stream(1.0)
    last_scan = time.monotonic()
    probe.commands.clear()
    ros_node.spin_for(1.5)
    stops = [arrival - last_scan for arrival, twist in probe.commands
             if twist.linear.x == 0.0 and twist.angular.z == 0.0]
    assert stops and stops[0] <= 0.3 + 0.1 + 0.05, f'first stop {stops[:1]} s after the last scan'
    after_first_stop = [twist for arrival, twist in probe.commands
                        if arrival - last_scan >= stops[0]]
    assert all(t.linear.x == 0.0 and t.angular.z == 0.0 for t in after_first_stop)
    assert len(after_first_stop) >= 8, 'zero Twist must repeat at the control rate'
    probe.commands.clear()
    probe.stream(1.0)
    assert any(twist.linear.x > 0.0 for _, twist in probe.commands), 'driving did not resume'


def hostile_scans():
    values = [math.nan, math.inf, -math.inf, 9.0, -1.0, 0.001, 2.0]
    yield make_scan(ranges=[values[i % len(values)] for i in range(SPEC.beams)])
    for count in (50, 360, 1081):
        increment = math.radians(270.0) / (count - 1)
        yield make_scan(count=count, increment=increment, angle_min=-math.radians(135.0))
    yield make_scan(increment=-SPEC.increment, angle_min=-SPEC.angle_min)
    yield make_scan(increment=0.0)  # unusable
    inconsistent = make_scan()
    inconsistent.angle_max = 3.0  # 100 ranges cannot span these angles
    yield inconsistent


def test_hostile_scans_give_only_finite_commands_and_clear_logs(policy, ros_node):
    probe = Probe(ros_node)
    probe.wait_driving()
    scans = list(hostile_scans())
    for scan in scans * 3:
        probe.scans.publish(scan)
        ros_node.spin_for(0.1)
    assert policy.running()
    assert all(math.isfinite(t.linear.x) and math.isfinite(t.angular.z)
               for _, t in probe.commands)
    policy.wait_for_line(r'dropped unusable scan: angle_increment is 0', timeout=5.0)
    policy.wait_for_line(r'dropped unusable scan: .*do not match', timeout=5.0)


@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM])
def test_signals_leave_a_zero_twist_last(policy, ros_node, stop_signal):
    probe = Probe(ros_node)
    probe.wait_driving()
    probe.stream(0.5)
    assert probe.commands[-1][1].linear.x > 0.0
    policy.process.send_signal(stop_signal)
    probe.stream(1.5)
    assert policy.process.wait(timeout=10.0) == 0, policy.log()
    last = probe.commands[-1][1]
    assert (last.linear.x, last.angular.z) == (0.0, 0.0)


def set_parameter(ros_node, name, value, node='policy_node'):
    client = ros_node.node.create_client(SetParameters, f'/{node}/set_parameters')
    assert client.wait_for_service(timeout_sec=10.0)
    parameter_value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    request = SetParameters.Request(parameters=[Parameter(name=name, value=parameter_value)])
    future = client.call_async(request)
    assert ros_node.spin_until(future.done, timeout=10.0)
    return future.result().results[0]


def test_start_up_objects_are_frozen_out_of_the_garbage_collector(policy):
    # A full collection over them would pause the control timer for tens of milliseconds.
    frozen = policy.wait_for_line(r'(\d+) start-up objects frozen out of the garbage collector')
    assert int(frozen.group(1)) > 50_000  # torch, numpy and rclpy are in it


def test_diagnostics_say_where_a_scans_time_goes(policy, ros_node):
    probe = Probe(ros_node)
    probe.wait_driving()

    def timed(status):
        values = {value.key: value.value for value in status.values}
        return status.message == 'driving' and values['command_rate_hz'] != '0' and all(
            float(values[f'{stage}_ms_p50']) > 0.0 for stage in STAGES)

    assert probe.stream_until(lambda: any(timed(status) for status in probe.health), 10.0), (
        f'no driving status with every stage timed: {probe.health[-1:]}')
    status = next(status for status in probe.health if timed(status))
    values = {value.key: float(value.value) for value in status.values
              if value.key.endswith(('_ms_p50', '_ms_max'))}
    assert set(values) == {f'{stage}_ms_{name}' for stage in STAGES for name in ('p50', 'max')}
    assert all(values[f'{stage}_ms_max'] >= values[f'{stage}_ms_p50'] for stage in STAGES)


def test_the_health_report_waits_for_the_quiet_slot_between_two_control_steps(
        checkpoint, ros_node):
    # The loop on a node of this process, its timer not spun: its expiries are called here,
    # a step made due by its time (as the timer's clock would) or not, a quiet slot.
    node = ros_node.node
    weights = load_weights(checkpoint)
    loop = PolicyLoop(node, weights, declare_policy_parameters(node, weights))
    reports = []  # the commands published when each report ran

    def expire(step_due):
        # Due now, or in most of a period: however slow this machine, the call is a slot.
        loop.next_step = loop.now() + (0.0 if step_due else 0.9 / loop.control_rate)
        loop.on_timer()
    try:
        loop.start()
        assert loop.timer.timer_period_ns == int(0.5e9 / loop.control_rate)
        loop.control_rate = 1.0  # (the timer is not spun): a second of margin per call
        loop.between_steps(lambda: reports.append(('first', loop.steps_this_second)))
        loop.between_steps(lambda: reports.append(('newest', loop.steps_this_second)))
        expire(step_due=True)  # a control step (no scan: the watchdog's zero command)
        assert reports == [] and loop.steps_this_second == 1
        expire(step_due=False)  # the quiet slot: the newest report, no command
        assert reports == [('newest', 1)] and loop.steps_this_second == 1
        expire(step_due=False)  # a step not yet due: another slot, nothing to do
        assert reports == [('newest', 1)] and loop.steps_this_second == 1
        loop.next_step = loop.now() + 60.0  # as after the clock went back a minute: a step
        loop.on_timer()
        assert loop.steps_this_second == 2
        # Sim time: every expiry a step; what waits for a slot follows the second command.
        loop.between_steps(lambda: reports.append(('sim', loop.steps_this_second)))
        expire(step_due=True)
        assert reports == [('newest', 1), ('sim', 3)] and loop.steps_this_second == 3
        loop.between_steps(lambda: reports.append(('pending', loop.steps_this_second)))
        loop.halt()  # no slot to come: a request now runs at once, the pending one never
        loop.between_steps(lambda: reports.append(('halted', loop.steps_this_second)))
        assert reports == [('newest', 1), ('sim', 3), ('halted', 3)]
    finally:
        loop.close()


def test_under_sim_time_each_clock_advance_of_a_period_is_a_control_step(
        launch, checkpoint, ros_node):
    # sim_bridge advances /clock a whole period at a time, and the policy's timer (two expiries
    # a period) then fires once per advance: each must be a step, with its command (no scans
    # here: the watchdog's zero command). Counting expiries instead made every other one a
    # quiet slot, commands at half the rate.
    launch(policy_argv(checkpoint, 'use_sim_time:=true'), name='policy_node',
           ready_line='policy ready')
    clock = ros_node.node.create_publisher(Clock, '/clock', 10)
    commands = []
    command_reader = ros_node.node.create_subscription(
        Twist, 'cmd_vel', lambda m: commands.append(m), 10)
    assert ros_node.spin_until(lambda: clock.get_subscription_count() > 0 and
                               command_reader.get_publisher_count() > 0, timeout=20.0)
    stamp_ns = 10 ** 12

    def advance():
        nonlocal stamp_ns
        stamp_ns += 10 ** 8  # one 10 Hz period
        before = len(commands)
        sec, nanosec = divmod(stamp_ns, 10 ** 9)
        # The same time again until its command comes: a repeat does not advance the clock.
        for _ in range(20):
            clock.publish(Clock(clock=Time(sec=sec, nanosec=nanosec)))
            if ros_node.spin_until(lambda: len(commands) > before, timeout=0.5):
                return True
        return False
    # Until a first command arrives, the policy's writer may not know this reader yet (one
    # sent before it does is lost): advances until then are not counted.
    assert any(advance() for _ in range(10)), 'no command for 10 clock advances'
    for count in range(12):
        assert advance(), f'no command for clock advance {count} after the first command'


def test_diagnostics_count_the_readers_and_writers_the_policy_matched(policy, ros_node):
    probe = Probe(ros_node)  # one reader of cmd_vel, one of decisions
    probe.wait_driving()

    def counts():
        values = {value.key: value.value for value in probe.health[-1].values}
        return tuple(int(values[key]) for key in (
            'cmd_vel_subscribers', 'decision_subscribers', 'weights_publishers'))
    assert probe.stream_until(lambda: probe.health and counts() == (1, 1, 0), 10.0), counts()
    # A base driver and a learner join: the policy's own endpoints report them.
    node = ros_node.node
    node.create_subscription(Twist, 'cmd_vel', lambda m: None, 10)
    node.create_publisher(String, WEIGHTS_TOPIC, latched_qos(depth=1))
    assert probe.stream_until(lambda: counts() == (2, 1, 1), 10.0), counts()


def test_unsafe_parameter_values_are_rejected(policy, ros_node):
    accepted = [(name, value)
                for name in ('control_rate', 'forward_speed', 'watchdog_timeout')
                for value in (math.nan, 1e9, -1.0, math.inf)
                if set_parameter(ros_node, name, value).successful]
    assert accepted == []
    probe = Probe(ros_node)
    probe.wait_driving()
    probe.stream(0.5)
    assert probe.commands[-1][1].linear.x == pytest.approx(0.2), 'rejected values changed speed'


def test_safe_parameter_change_is_applied(policy, ros_node):
    assert set_parameter(ros_node, 'forward_speed', 0.1).successful
    probe = Probe(ros_node)
    probe.wait_driving()
    probe.stream(0.5)
    assert probe.commands[-1][1].linear.x == pytest.approx(0.1)


def publish_update(ros_node, path, version, when='now'):
    publisher = ros_node.node.create_publisher(String, WEIGHTS_TOPIC, latched_qos())
    update = WeightsUpdate(checkpoint=str(path), version=version, reason='update', when=when)
    publisher.publish(String(data=update.to_json()))
    return publisher


def test_truncated_checkpoint_is_refused_and_old_weights_keep_driving(policy, ros_node,
                                                                      tmp_path):
    good = write_checkpoint(tmp_path / 'next.safetensors', version='test-v2', seed=1)
    truncated = tmp_path / 'truncated.safetensors'
    truncated.write_bytes(good.read_bytes()[:-100])
    probe = Probe(ros_node)
    probe.wait_driving()
    publish_update(ros_node, truncated, 'test-v2')
    policy.wait_for_line(r'refused weights .*truncated', timeout=20.0)
    probe.decisions.clear()
    probe.stream(1.0)
    assert policy.running()
    assert probe.decisions and {d.weights_version for d in probe.decisions} == {'test-v1'}


def test_good_checkpoint_is_swapped_in(policy, ros_node, tmp_path):
    good = write_checkpoint(tmp_path / 'next.safetensors', version='test-v2', seed=1)
    probe = Probe(ros_node)
    probe.wait_driving()
    publish_update(ros_node, good, 'test-v2', when='now')
    policy.wait_for_line(r'weights test-v2 \(update\) accepted', timeout=20.0)
    probe.decisions.clear()
    probe.stream(1.0)
    assert probe.decisions[-1].weights_version == 'test-v2'
    assert probe.decisions[-1].scan_stamp != probe.decisions[0].scan_stamp


def test_an_update_for_the_next_episode_loads_only_once_the_robot_stands_still(
        launch, checkpoint, ros_node, tmp_path):
    # A long watchdog: a pause of this test's own scans must not stop the robot.
    policy = launch(policy_argv(checkpoint, 'watchdog_timeout:=5.0'), name='policy_node',
                    ready_line='policy ready')
    good = write_checkpoint(tmp_path / 'next.safetensors', version='test-v2', seed=1)
    events = ros_node.node.create_publisher(String, EPISODE_TOPIC, latched_qos())
    probe = Probe(ros_node)
    events.publish(String(data=EpisodeEvent('start', 1, 0, (0, 0), None).to_json()))
    policy.wait_for_line('episode 1 started', timeout=20.0)
    probe.wait_driving()
    publish_update(ros_node, good, 'test-v2', when='episode_start')
    assert probe.stream_until(lambda: policy.search(r'weights test-v2 .* received'), 20.0)
    # A load takes milliseconds; through a second of driving this one must wait.
    probe.stream(1.0)
    assert not policy.search(r'weights test-v2 .* accepted'), policy.log()
    events.publish(String(data=EpisodeEvent('goal', 1, 0, (0, 0), None).to_json()))
    policy.wait_for_line(r'weights test-v2 \(update\) accepted', timeout=20.0)
    events.publish(String(data=EpisodeEvent('start', 2, 0, (0, 0), None).to_json()))
    policy.wait_for_line('episode 2 started', timeout=20.0)
    first = len(probe.decisions)
    assert probe.stream_until(lambda: len(probe.decisions) > first, 20.0)
    assert probe.decisions[first].weights_version == 'test-v2'
    assert probe.decisions[first].episode_start
    assert {d.weights_version for d in probe.decisions[:first]} == {'test-v1'}


def stop_for_blind_scans(probe, ranges, geometry=None, reason='too many invalid readings'):
    """
    Stream scans of ``ranges`` until /diagnostics names ``reason``; assert the robot stays stopped.

    Returns the status that named the reason. Commands arrive in order on one reliable topic, so
    from the first zero Twist of this phase on, every command must be zero.
    """
    stamps = set()

    def blind_scan():
        scan = make_scan(ranges=ranges, **(geometry or {}))
        stamps.add((scan.header.stamp.sec, scan.header.stamp.nanosec))
        return scan

    def reason_reported():
        return any(reason in status.message for status in probe.health)

    first = len(probe.commands)
    probe.health.clear()
    assert probe.stream_until(reason_reported, 20.0, scan_factory=blind_scan), (
        f'/diagnostics never named the reason: {[s.message for s in probe.health]}')

    def zero(twist):
        return (twist.linear.x, twist.angular.z) == (0.0, 0.0)

    def stopped_for_ten_periods():
        phase = [twist for _, twist in probe.commands[first:]]
        stop = next((index for index, twist in enumerate(phase) if zero(twist)), None)
        return stop is not None and len(phase) - stop >= 10
    assert probe.stream_until(stopped_for_ten_periods, 20.0, scan_factory=blind_scan)
    phase = [twist for _, twist in probe.commands[first:]]
    after_stop = phase[next(index for index, twist in enumerate(phase) if zero(twist)):]
    assert all(zero(twist) for twist in after_stop), 'the robot moved again on blind scans'
    assert not stamps & {decision.scan_stamp for decision in probe.decisions}, (
        'the policy decided on a blind scan')
    status = next(s for s in probe.health if reason in s.message)
    assert status.level == DiagnosticStatus.ERROR
    assert status.message.startswith(f'watchdog: no valid scan; the last was refused: {reason}')
    assert {value.key: value.value for value in status.values}['scan_refused'] in status.message
    return status


def test_a_blind_lidar_stops_the_robot_and_diagnostics_say_why(policy, ros_node):
    probe = Probe(ros_node)
    spread = np.arange(SPEC.beams) % 10 != 0  # 90 of the 100 readings, all over the view
    for name, ranges, reported in (
            ('all NaN', [math.nan] * SPEC.beams, '100 of the 100'),
            ('all negative', [-1.0] * SPEC.beams, '100 of the 100'),
            ('90 % NaN', np.where(spread, math.nan, 2.0), '90 of the 100')):
        probe.wait_driving()
        status = stop_for_blind_scans(probe, ranges)
        assert f'{reported} inside the model' in status.message, name
    policy.wait_for_line(r'dropped unusable scan: too many invalid readings', timeout=5.0)
    policy.wait_for_line(r'stopping \(the last was refused: too many invalid', timeout=5.0)
    probe.wait_driving()  # a lidar that recovers drives again


def test_a_lidar_reporting_every_reading_too_close_stops_the_robot(policy, ros_node):
    # All zero: a covered window, or a Hokuyo driver reporting an error for every beam.
    probe = Probe(ros_node)
    probe.wait_driving()
    status = stop_for_blind_scans(probe, [0.0] * SPEC.beams,
                                  reason='too many too-close readings')
    assert '100 of the 100 inside the model' in status.message
    assert 'more than max_too_close_share 0.5 allows' in status.message
    policy.wait_for_line(r'dropped unusable scan: too many too-close readings', timeout=5.0)
    refused = set_parameter(ros_node, 'scan.max_too_close_share', 1.0)
    assert not refused.successful and 'start-up' in refused.reason
    probe.wait_driving()


def test_real_hokuyo_scans_drive_until_the_lidar_goes_blind(policy, ros_node, shared_dir):
    probe = Probe(ros_node)
    real = hokuyo_scans(shared_dir)
    geometry = {'count': 681, 'increment': real[0]['angle_increment'],
                'angle_min': real[0]['angle_min']}
    rows = iter(real * 10)

    def real_scan():
        return make_scan(ranges=next(rows)['ranges'], **geometry)

    def driving_on_real_scans():
        return len(probe.decisions) >= 20 and any(s.message == 'driving' for s in probe.health)
    assert probe.stream_until(driving_on_real_scans, 30.0, scan_factory=real_scan), (
        f'{len(probe.decisions)} decisions, health {[s.message for s in probe.health]}')
    moving = [twist for _, twist in probe.commands if twist.linear.x > 0.0]
    started = next(index for index, (_, twist) in enumerate(probe.commands)
                   if twist.linear.x > 0.0)
    assert len(moving) == len(probe.commands) - started, 'the robot stopped on real scans'
    status = stop_for_blind_scans(probe, [math.nan] * 681, geometry)
    assert '681 of the 681 inside the model' in status.message
