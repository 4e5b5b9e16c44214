"""
``managed_policy_node`` driven through its lifecycle by a real ``ChangeState`` client over DDS.

In each state the test checks what crosses the wire: ``cmd_vel`` publishers and messages,
decisions, ``/diagnostics`` (the state, the reason of a failed configure) and ``/rosout``.
"""

import signal
import sys

from diagnostic_msgs.msg import DiagnosticStatus
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from macn_nav.nodes.messages import command_type
import pytest
from rcl_interfaces.msg import Log, Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from checkpoints import write_checkpoint  # noqa: I100 - test helper module
from test_cmd_vel_types import CommandProbe, is_zero

MANAGED = [sys.executable, '-m', 'macn_nav.nodes.managed_policy_node', '--ros-args']


class Lifecycle:
    """A ``ChangeState`` / ``GetState`` client of ``/policy_node`` and a ``/diagnostics`` eye."""

    def __init__(self, ros_node, probe):
        self.ros, self.probe = ros_node, probe
        self.change = ros_node.node.create_client(ChangeState, '/policy_node/change_state')
        self.get = ros_node.node.create_client(GetState, '/policy_node/get_state')
        assert self.change.wait_for_service(timeout_sec=30.0)
        assert self.get.wait_for_service(timeout_sec=30.0)

    def call(self, client, request):
        future = client.call_async(request)
        assert self.ros.spin_until(future.done, timeout=30.0), 'no answer'
        return future.result()

    def transition(self, transition_id) -> bool:
        """Request a transition; whether the node says it succeeded."""
        request = ChangeState.Request(transition=Transition(id=transition_id))
        return self.call(self.change, request).success

    def state(self) -> str:
        return self.call(self.get, GetState.Request()).current_state.label

    def reports(self, label, count=2):
        """Stream scans until ``count`` new /diagnostics statuses say ``label``; the last."""
        start = len(self.probe.health)

        def reported():
            return len(self.said(label, start)) >= count
        assert self.probe.stream_until(reported, 30.0), [
            s.message for s in self.probe.health[start:]]
        return self.said(label, start)[-1]

    def said(self, label, start=0):
        return [s for s in self.probe.health[start:]
                if {v.key: v.value for v in s.values}.get('lifecycle_state') == label]


def publishers(ros_node, count):
    """Wait until ``/cmd_vel`` has ``count`` publishers in the graph."""
    return ros_node.spin_until(lambda: ros_node.node.count_publishers('/cmd_vel') == count,
                               timeout=20.0)


def stopped(ros_node, probe) -> bool:
    """Wait until the newest command received is a zero one."""
    return ros_node.spin_until(lambda: probe.messages and is_zero(probe.messages[-1]),
                               timeout=5.0)


def set_checkpoint(ros_node, path):
    client = ros_node.node.create_client(SetParameters, '/policy_node/set_parameters')
    assert client.wait_for_service(timeout_sec=10.0)
    value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(path))
    future = client.call_async(SetParameters.Request(
        parameters=[Parameter(name='checkpoint', value=value)]))
    assert ros_node.spin_until(future.done, timeout=10.0)
    return future.result().results[0]


def test_each_lifecycle_state_puts_on_the_wire_what_it_promises(launch, ros_node, tmp_path):
    good = write_checkpoint(tmp_path / 'good.safetensors', version='managed-v1')
    truncated = tmp_path / 'truncated.safetensors'
    truncated.write_bytes(good.read_bytes()[:-100])
    node = launch(MANAGED + ['-p', f'checkpoint:={truncated}'], name='managed_policy_node',
                  ready_line='managed policy ready: unconfigured')
    probe = CommandProbe(ros_node, stamped=False)
    logs = []
    ros_node.node.create_subscription(Log, '/rosout', logs.append, 100)
    life = Lifecycle(ros_node, probe)

    # Unconfigured: no cmd_vel publisher, nothing sent while scans stream.
    assert life.state() == 'unconfigured'
    life.reports('unconfigured')
    assert ros_node.node.count_publishers('/cmd_vel') == 0 and probe.messages == []

    # A truncated checkpoint fails configure; the client sees why on /diagnostics and /rosout.
    assert not life.transition(Transition.TRANSITION_CONFIGURE)
    assert life.state() == 'unconfigured'
    status = life.reports('unconfigured', count=1)
    assert 'configure failed' in status.message and 'truncated' in status.message, status
    assert status.level == DiagnosticStatus.ERROR
    assert ros_node.spin_until(lambda: any('configure failed' in log.msg and 'truncated' in
                                           log.msg for log in logs), timeout=10.0)
    assert probe.messages == [] and node.running()

    # Configured with good weights: inactive, the publisher exists, nothing is sent.
    assert set_checkpoint(ros_node, good).successful
    assert life.transition(Transition.TRANSITION_CONFIGURE)
    assert life.state() == 'inactive'
    assert publishers(ros_node, 1)
    assert 'managed-v1' in life.reports('inactive').message
    assert probe.messages == [] and probe.decisions == []
    refused = set_checkpoint(ros_node, good)
    assert not refused.successful and 'unconfigured' in refused.reason

    # Active: it drives on the scans.
    assert life.transition(Transition.TRANSITION_ACTIVATE)
    assert probe.stream_until(lambda: len(probe.decisions) >= 5 and any(
        not is_zero(message) for message in probe.messages), 30.0)
    assert all(d.weights_version == 'managed-v1' for d in probe.decisions)
    assert life.reports('active', count=1).message.startswith('active: ')

    # Deactivate: one zero command (acknowledged before the answer); then nothing while scans
    # stream.
    assert life.transition(Transition.TRANSITION_DEACTIVATE)
    assert stopped(ros_node, probe)
    sent, decided = len(probe.messages), len(probe.decisions)
    life.reports('inactive')
    assert len(probe.messages) == sent and len(probe.decisions) == decided

    # Activate again: it drives again; deactivate, then cleanup releases the publisher.
    assert life.transition(Transition.TRANSITION_ACTIVATE)
    assert probe.stream_until(lambda: any(
        not is_zero(message) for message in probe.messages[sent:]), 30.0)
    assert life.transition(Transition.TRANSITION_DEACTIVATE)
    assert stopped(ros_node, probe)
    assert life.transition(Transition.TRANSITION_CLEANUP)
    assert life.state() == 'unconfigured'
    assert publishers(ros_node, 0)
    assert life.reports('unconfigured').level == DiagnosticStatus.OK  # no failure left over
    node.wait_for_line('cleaned up: unconfigured', timeout=5.0)

    # Shutdown: finalized, still reported, and SIGINT ends the process cleanly.
    assert life.transition(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
    assert life.state() == 'finalized'
    life.reports('finalized', count=1)
    sent = len(probe.messages)
    assert node.stop(signal.SIGINT) == 0, node.log()
    assert len(probe.messages) == sent, 'a node that was not active sent a command on exit'


@pytest.mark.parametrize('stamped', [False, True], ids=['Twist', 'TwistStamped'])
def test_shutdown_and_signals_while_active_leave_a_zero_command_last(launch, ros_node,
                                                                     tmp_path, stamped):
    good = write_checkpoint(tmp_path / 'good.safetensors', version='managed-v1')
    node = launch(MANAGED + ['-p', f'checkpoint:={good}', '-p',
                             f'cmd_vel_stamped:={str(stamped).lower()}'],
                  name='managed_policy_node', ready_line='managed policy ready')
    probe = CommandProbe(ros_node, stamped)
    life = Lifecycle(ros_node, probe)

    def drive():
        assert life.transition(Transition.TRANSITION_CONFIGURE)
        assert life.transition(Transition.TRANSITION_ACTIVATE)
        assert probe.stream_until(lambda: probe.messages and not is_zero(probe.messages[-1]),
                                  30.0)

    drive()
    assert life.transition(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert life.state() == 'finalized'
    assert stopped(ros_node, probe)
    assert isinstance(probe.messages[-1], command_type(stamped))
    assert publishers(ros_node, 0)
    assert node.stop(signal.SIGINT) == 0, node.log()

    # A second node, driving when SIGINT comes: the final zero command is the last.
    node = launch(MANAGED + ['-p', f'checkpoint:={good}', '-p',
                             f'cmd_vel_stamped:={str(stamped).lower()}'],
                  name='managed_policy_node_2', ready_line='managed policy ready')
    life = Lifecycle(ros_node, probe)
    drive()
    node.process.send_signal(signal.SIGINT)
    probe.stream_until(lambda: node.process.poll() is not None, 20.0)
    assert node.process.wait(timeout=10.0) == 0, node.log()
    assert stopped(ros_node, probe)
