"""
``managed_policy_node``: ``policy_node`` as a ROS 2 managed (lifecycle) node, named policy_node.

It starts unconfigured, with only ``checkpoint`` declared, and moves through the standard
lifecycle on ``/policy_node/change_state`` (``lifecycle_msgs/srv/ChangeState``; nav2's
``lifecycle_manager`` or ``ros2 lifecycle set /policy_node configure``):

* configure: loads and verifies ``checkpoint`` and declares every other parameter (their
  defaults come from the checkpoint; a params file's values apply). A checkpoint that is missing,
  truncated or incompatible, or a bad parameter, fails the transition (success false, back to
  unconfigured); the reason goes to the log and to ``/diagnostics``. Nothing is published yet.
* activate: starts the control loop; from here on it drives exactly like ``policy_node``
  (watchdog, episode ends, hot-swapped weights, ``cmd_vel_stamped``).
* deactivate: stops the loop, publishes one zero command (waited for by reliable subscribers)
  and publishes no command after it until the next activate.
* cleanup: releases the weights, publishers, subscriptions, the loader thread and the
  parameters configure declared; back to unconfigured, where ``checkpoint`` may change.
* shutdown (from any state): a zero command first when active, then the same release.

SIGINT / SIGTERM while active also sends the final zero command. ``/diagnostics`` reports the
lifecycle state once a second (``lifecycle_state``; while active the loop's health too).
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from macn_nav.control import load_weights
from macn_nav.nodes.parameters import declare_text, reject_non_finite
from macn_nav.nodes.policy_loop import PolicyLoop, publish_status, STATUS_NAME
from macn_nav.nodes.policy_node import CHECKPOINT_DESCRIPTION, checkpoint_path
from macn_nav.nodes.policy_parameters import declare_policy_parameters
from macn_nav.nodes.runner import main_for
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn


class ManagedPolicyNode(LifecycleNode):
    """The policy's control loop, built at configure and run while active."""

    def __init__(self):
        super().__init__('policy_node')
        declare_text(self, 'checkpoint', '', CHECKPOINT_DESCRIPTION + ' (read at configure)')
        self.loop = None
        self.declared = []  # the parameters configure declared, undeclared at cleanup
        self.failure = None  # why the last configure failed
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(1.0, self.publish_health)
        self.get_logger().info('managed policy ready: unconfigured (configure loads '
                               f'{checkpoint_path(self.get_parameter("checkpoint").value)})')

    def state_label(self) -> str:
        """Name the lifecycle state: unconfigured, inactive, active or finalized."""
        return self._state_machine.current_state[1]

    def on_set_parameters(self, parameters):
        """Unconfigured: any finite value (read at configure); configured: the loop decides."""
        if self.loop is None:
            return reject_non_finite(parameters)
        return self.loop.on_set_parameters(parameters)

    def on_configure(self, state) -> TransitionCallbackReturn:
        """Load and verify the checkpoint, declare the parameters, build the loop (not run)."""
        path = checkpoint_path(self.get_parameter('checkpoint').value)
        before = set(self.list_parameters([], 0).names)
        try:
            weights = load_weights(path)
            settings = declare_policy_parameters(self, weights)
        except Exception as error:  # noqa: B902 - any reason fails the transition, named
            self.declared = sorted(set(self.list_parameters([], 0).names) - before)
            self._undeclare()
            self.failure = f'configure failed: {type(error).__name__}: {error}'
            self.get_logger().error(f'{self.failure} (checkpoint {path})')
            return TransitionCallbackReturn.FAILURE
        self.declared = sorted(set(self.list_parameters([], 0).names) - before)
        self.failure = None
        self.loop = PolicyLoop(self, weights, settings,
                               fixed='can only be set while unconfigured (cleanup first)')
        self.get_logger().info(f'configured: {self.loop.describe()}')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        """Start the control loop."""
        self.loop.start()
        self.get_logger().info('activated: driving')
        return super().on_activate(state)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        """Stop the control loop and the robot (one zero command)."""
        self.loop.halt()
        self.get_logger().info('deactivated: stopped, publishing nothing')
        return super().on_deactivate(state)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        """Release the loop, its weights and the parameters configure declared."""
        self._release()
        self.get_logger().info('cleaned up: unconfigured')
        return super().on_cleanup(state)

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        """Stop the robot if it was driven, then release everything."""
        self.on_exit()
        self._release()
        self.get_logger().info('shut down: finalized')
        return super().on_shutdown(state)

    def on_error(self, state) -> TransitionCallbackReturn:
        """Stop and release, back to unconfigured."""
        self.on_exit()
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _release(self):
        if self.loop is not None:
            self.loop.close()
            self.loop = None
        self._undeclare()

    def _undeclare(self):
        for name in self.declared:
            self.undeclare_parameter(name)
        self.declared = []

    def on_exit(self):
        """Process exit (and shutdown): a final zero command when the loop was driving."""
        if self.loop is not None and self.loop.active:
            self.loop.halt()

    def publish_health(self):
        """Report the state on /diagnostics; while the loop drives, between two steps."""
        if self.loop is None:
            self.report_health()
        else:
            self.loop.between_steps(self.report_health)

    def report_health(self):
        """Report the lifecycle state (and, while active, the loop's health) on /diagnostics."""
        label = self.state_label()
        if self.loop is not None and self.loop.active:
            status = self.loop.health()
            status.message = f'{label}: {status.message}'
        else:
            status = DiagnosticStatus(name=STATUS_NAME, hardware_id='policy',
                                      level=DiagnosticStatus.OK, message=label)
            if self.loop is not None:
                status.message = f'{label}: weights {self.loop.controller.weights.version}, ' \
                                 'not driving'
            elif self.failure is not None and label == 'unconfigured':
                status.level = DiagnosticStatus.ERROR
                status.message = f'{label}: {self.failure}'
        status.values.insert(0, KeyValue(key='lifecycle_state', value=label))
        publish_status(self, self.diagnostics, status)


main = main_for(ManagedPolicyNode, section='policy_node', events=True)


if __name__ == '__main__':
    main()
