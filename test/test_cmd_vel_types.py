"""
``cmd_vel`` as ``Twist`` and as ``TwistStamped`` over real DDS: every safety rule holds for both.

The rules: the watchdog's repeated zero, the zero after an episode end (until the next start)
and the final zero on SIGINT / SIGTERM; a stamped command carries its scan's stamp and the
frame. ``sim_bridge`` drives on either type.
"""

import math
import signal
import sys

from geometry_msgs.msg import TwistStamped
from macn_nav.events import EPISODE_TOPIC, EpisodeEvent
from macn_nav.nodes.messages import command_type, twist_of
from macn_nav.nodes.qos import latched_qos
from nav_msgs.msg import Odometry
import pytest
from std_msgs.msg import String

from checkpoints import write_checkpoint  # noqa: I100 - test helper module
from test_policy_node import policy_argv, Probe

TYPES = [False, True]
IDS = ['Twist', 'TwistStamped']


def is_zero(message) -> bool:
    twist = twist_of(message)
    return (twist.linear.x, twist.angular.z) == (0.0, 0.0)


class CommandProbe(Probe):
    """:class:`Probe`, with the ``cmd_vel`` type of the node under test."""

    def __init__(self, ros_node, stamped):
        super().__init__(ros_node)
        ros_node.node.destroy_subscription(
            next(s for s in ros_node.node.subscriptions if s.topic_name == '/cmd_vel'))
        self.messages = []
        ros_node.node.create_subscription(command_type(stamped), 'cmd_vel',
                                          self.on_command, 10)

    def on_command(self, message):
        self.messages.append(message)
        self.commands.append((0.0, twist_of(message)))

    def zeros_after_last_move(self) -> int:
        """How many zero commands came after the last moving one (all, if none moved)."""
        count = 0
        for message in reversed(self.messages):
            if not is_zero(message):
                break
            count += 1
        return count


@pytest.fixture(params=TYPES, ids=IDS)
def stamped(request):
    return request.param


@pytest.fixture
def policy(launch, tmp_path, stamped):
    checkpoint = write_checkpoint(tmp_path / 'policy.safetensors', version='test-v1')
    return launch(policy_argv(checkpoint, f'cmd_vel_stamped:={str(stamped).lower()}',
                              'cmd_vel_frame_id:=scarab_base'),
                  name='policy_node', ready_line='policy ready')


def test_the_command_type_follows_the_parameter(policy, ros_node, stamped):
    probe = CommandProbe(ros_node, stamped)
    probe.wait_driving()
    assert probe.stream_until(lambda: len(probe.decisions) >= 5, 20.0)
    kinds = {type(message).__name__ for message in probe.messages}
    assert kinds == {'TwistStamped' if stamped else 'Twist'}
    policy.wait_for_line(f'cmd_vel {"TwistStamped" if stamped else "Twist"}', timeout=5.0)
    if stamped:
        decided = {decision.scan_stamp for decision in probe.decisions}
        moving = [message for message in probe.messages if not is_zero(message)]
        assert moving and all(message.header.frame_id == 'scarab_base'
                              for message in probe.messages)
        # A command decided on a scan carries that scan's stamp.
        assert all((message.header.stamp.sec, message.header.stamp.nanosec) in decided
                   for message in moving)


def test_the_watchdog_zero_repeats_until_scans_return(policy, ros_node, stamped):
    probe = CommandProbe(ros_node, stamped)
    probe.wait_driving()
    probe.stream_until(lambda: not is_zero(probe.messages[-1]) if probe.messages else False,
                       20.0)
    # No scans: the watchdog stops the robot and repeats the stop every control period.
    assert ros_node.spin_until(lambda: probe.zeros_after_last_move() >= 8, timeout=20.0)
    if stamped:
        assert all(isinstance(message, TwistStamped) and message.header.stamp.sec > 0
                   for message in probe.messages[-8:])
    count = len(probe.messages)
    assert probe.stream_until(
        lambda: any(not is_zero(message) for message in probe.messages[count:]), 20.0), (
        'driving did not resume')


def publish_event(publisher, kind, episode):
    publisher.publish(String(data=EpisodeEvent(kind, episode, 0, (0, 0), None).to_json()))


def test_an_episode_end_stops_the_robot_until_the_next_start(policy, ros_node, stamped):
    probe = CommandProbe(ros_node, stamped)
    events = ros_node.node.create_publisher(String, EPISODE_TOPIC, latched_qos())
    probe.wait_driving()
    publish_event(events, 'goal', 1)
    policy.wait_for_line(r'episode 1 goal: stopping', timeout=20.0)
    ended = len(probe.messages)
    # Fed with valid scans, the robot stays stopped: every command after the end is zero.
    assert probe.stream_until(lambda: len(probe.messages) - ended >= 10, 20.0)
    after = probe.messages[ended:]
    assert all(is_zero(message) for message in after[1:]), 'moved after the episode ended'
    publish_event(events, 'start', 2)
    policy.wait_for_line(r'episode 2 started', timeout=20.0)
    restarted = len(probe.messages)
    assert probe.stream_until(
        lambda: any(not is_zero(message) for message in probe.messages[restarted:]), 20.0)


@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_leaves_a_zero_command_last(policy, ros_node, stamped, stop_signal):
    probe = CommandProbe(ros_node, stamped)
    probe.wait_driving()
    assert probe.stream_until(lambda: probe.messages and not is_zero(probe.messages[-1]), 20.0)
    policy.process.send_signal(stop_signal)
    probe.stream_until(lambda: policy.process.poll() is not None, 20.0)
    assert policy.process.wait(timeout=10.0) == 0, policy.log()
    # The final zero was acknowledged before the process exited: it is here, and it is last.
    assert ros_node.spin_until(lambda: is_zero(probe.messages[-1]), timeout=5.0)
    assert isinstance(probe.messages[-1], command_type(stamped))


def test_sim_bridge_drives_on_either_type(launch, ros_node, stamped):
    launch([sys.executable, '-m', 'sim_bridge.node', '--ros-args', '-p', 'publish_clock:=true',
            '-p', 'real_time_factor:=5.0', '-p', f'cmd_vel_stamped:={str(stamped).lower()}'],
           name='sim_bridge', ready_line='simulating circuit')
    odoms = []
    ros_node.node.create_subscription(Odometry, 'odom', odoms.append, 10)
    assert ros_node.spin_until(lambda: odoms, timeout=20.0)
    start = odoms[-1].pose.pose.position
    commands = ros_node.node.create_publisher(command_type(stamped), 'cmd_vel', 1)
    forward = command_type(stamped)()
    twist_of(forward).linear.x = 0.2

    def driven():
        commands.publish(forward)
        position = odoms[-1].pose.pose.position
        return math.hypot(position.x - start.x, position.y - start.y) > 0.05
    assert ros_node.spin_until(driven, timeout=20.0)
