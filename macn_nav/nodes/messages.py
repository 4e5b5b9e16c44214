"""Conversions between ROS messages and the ROS-free core types."""

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Twist, TwistStamped
from macn_nav.actions import ActionSet
from macn_nav.events import PayloadError
from macn_nav.scan import laserscan_fields, scan_to_input, ScanLimits, ScanSpec


def twist_for_action(action_set: ActionSet, index: int) -> Twist:
    """Build the Twist that executes action ``index``; every other field is zero."""
    linear_x, angular_z = action_set.command(index)
    twist = Twist()
    twist.linear.x = linear_x
    twist.angular.z = angular_z
    return twist


def action_for_twist(action_set: ActionSet, twist: Twist) -> int:
    """Find the action nearest to a Twist (exact inverse of :func:`twist_for_action`)."""
    return action_set.nearest(twist.linear.x, twist.angular.z)


def zero_twist() -> Twist:
    """Build the stop command."""
    return Twist()


def command_type(stamped: bool):
    """``cmd_vel``'s message type: ``TwistStamped`` when ``stamped``, else ``Twist``."""
    return TwistStamped if stamped else Twist


def command_message(twist: Twist, stamped: bool, stamp: Time = None, frame_id: str = ''):
    """``twist`` as ``cmd_vel`` carries it: itself, or a ``TwistStamped`` of ``stamp``."""
    if not stamped:
        return twist
    message = TwistStamped(twist=twist)
    message.header.frame_id = frame_id
    if stamp is not None:
        message.header.stamp = stamp
    return message


def twist_of(message) -> Twist:
    """Return the ``Twist`` of a ``cmd_vel`` message, ``Twist`` or ``TwistStamped``."""
    return message.twist if isinstance(message, TwistStamped) else message


def scan_message_to_input(scan, spec: ScanSpec, limits: ScanLimits):
    """Turn a ``sensor_msgs/LaserScan`` into model input (``ScanError`` when unusable)."""
    return scan_to_input(spec=spec, limits=limits, **laserscan_fields(scan))


def parse_payload(node, payload_type, message, what, **log_options):
    """
    Parse a ``std_msgs/String`` payload of ``payload_type``; None (and a log line) if refused.

    ``log_options`` go to the logger (e.g. ``throttle_duration_sec`` for high-rate topics).
    """
    try:
        return payload_type.from_json(message.data)
    except PayloadError as error:
        node.get_logger().error(f'ignored bad {what}: {error}', **log_options)
        return None
