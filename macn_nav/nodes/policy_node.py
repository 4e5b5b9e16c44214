"""
``policy_node``: the MACN policy driving a robot from its lidar at a fixed control rate.

Every ``1 / control_rate`` s (ROS time) it takes the newest *valid* scan and publishes a
``cmd_vel`` command plus a :class:`~macn_nav.events.Decision` on ``macn/decision``; a scan is used
once, so the recurrent state advances once per scan, and between scans the last command is held.
With ``control_mode: scan`` it decides as each scan arrives instead (lowest latency).
``cmd_vel`` is a ``geometry_msgs/Twist``, or with ``cmd_vel_stamped: true`` a
``geometry_msgs/TwistStamped`` (what Jazzy's ``diff_drive_controller`` and nav2 take) whose
header carries ``cmd_vel_frame_id`` and the stamp of the scan the command was decided on
(``cmd_vel_stamp: now``: the time of publishing; stops are always stamped now).
It stops the robot (zero command, repeated every period) when:

* no valid scan arrived for ``watchdog_timeout`` s (the watchdog), until scans return; a blind
  scan (too many invalid or too-close readings, :class:`~macn_nav.scan.ScanLimits`) is not
  valid, and ``/diagnostics`` names why the last scan was refused;
* the model's output is not finite;
* an episode ended (``macn/episode`` goal / collision / timeout), until the next start;
* the process is asked to stop (SIGINT / SIGTERM): a final zero command goes out before exit.

Weights come from ``checkpoint`` (empty: the shipped circuit weights) and are hot-swapped when a
:class:`~macn_nav.events.WeightsUpdate` arrives on ``macn/weights``: loaded and verified in a
background thread, swapped at the next episode start (or at once when the update says ``now``);
a checkpoint that fails to load is refused with a log line and the old weights keep driving.
Health goes to ``/diagnostics`` once a second. ``managed_policy_node`` is the same loop as a
lifecycle (managed) node.
"""

from diagnostic_msgs.msg import DiagnosticArray
from macn_nav.control import load_weights
from macn_nav.nodes.parameters import declare_text
from macn_nav.nodes.policy_loop import PolicyLoop, publish_status
from macn_nav.nodes.policy_parameters import declare_policy_parameters
from macn_nav.nodes.runner import main_for
from macn_nav.weights import default_checkpoint
from rclpy.node import Node

CHECKPOINT_DESCRIPTION = 'Checkpoint to drive with; empty: the shipped circuit weights'


def checkpoint_path(value: str) -> str:
    """Return the file a ``checkpoint`` parameter names (empty: the shipped circuit weights)."""
    return value or str(default_checkpoint('circuit'))


class PolicyNode(Node):
    """Subscribes ``scan``, publishes ``cmd_vel`` and decisions at ``control_rate``."""

    def __init__(self):
        super().__init__('policy_node')
        path = declare_text(self, 'checkpoint', '', CHECKPOINT_DESCRIPTION)
        weights = load_weights(checkpoint_path(path))
        self.loop = PolicyLoop(self, weights, declare_policy_parameters(self, weights))
        self.add_on_set_parameters_callback(self.loop.on_set_parameters)
        self.diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(1.0, self.publish_health)
        self.loop.start()
        self.get_logger().info(f'policy ready: {self.loop.describe()}')

    def publish_health(self):
        """Report the loop's health on ``/diagnostics``, between two control steps."""
        self.loop.between_steps(
            lambda: publish_status(self, self.diagnostics, self.loop.health()))

    def on_shutdown(self):
        """Stop the robot: a zero command, waited for by reliable subscribers (up to 0.5 s)."""
        self.loop.halt()


main = main_for(PolicyNode, events=True)


if __name__ == '__main__':
    main()
