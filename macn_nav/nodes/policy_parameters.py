"""
The parameters of ``policy_node`` and ``managed_policy_node``'s control loop.

:func:`declare_policy_parameters` declares every one but ``checkpoint`` on a node (some defaults
come from the loaded weights) and returns them as :class:`PolicySettings`; the loop applies
:data:`RUNTIME_PARAMETERS` while it runs and refuses changes to the others.
"""

import math
from typing import NamedTuple

from macn_nav.actions import ActionSet, ActionSetError
from macn_nav.nodes.parameters import declare_bool, declare_float, declare_int, declare_text
from macn_nav.nodes.parameters import declare_scan_limits, declare_scan_spec
from macn_nav.scan import ScanLimits, ScanSpec
from rcl_interfaces.msg import ParameterDescriptor

MAX_ANGULAR_RATE = 10.0
"""Largest angular rate (rad/s) accepted in ``angular_rates``."""

RUNTIME_PARAMETERS = frozenset({'control_rate', 'watchdog_timeout', 'forward_speed',
                                'angular_rates', 'greedy'})
"""The parameters a running loop applies at once; every other one is read when it is built."""

STAMP_SOURCES = ('scan', 'now')
"""Where a stamped ``cmd_vel`` takes ``header.stamp`` from."""


class PolicySettings(NamedTuple):
    """What the loop's parameters say (see :func:`declare_policy_parameters`)."""

    control_rate: float
    watchdog_timeout: float
    action_set: ActionSet
    spec: ScanSpec
    scan_limits: ScanLimits
    greedy: bool
    seed: int
    act_on_scan: bool
    stamped: bool
    frame_id: str
    stamp_source: str


def checked_action_set(forward_speed, rates, count) -> ActionSet:
    """Build the action set of the parameters; ``ValueError`` unless ``count`` safe rates."""
    if len(rates) != count or not all(math.isfinite(r) and abs(r) <= MAX_ANGULAR_RATE
                                      for r in rates):
        raise ValueError(f'angular_rates must be {count} finite values with |w| <= '
                         f'{MAX_ANGULAR_RATE}, got {list(rates)}')
    try:
        return ActionSet(forward_speed, tuple(rates))
    except ActionSetError as error:
        raise ValueError(str(error)) from None


def declare_policy_parameters(node, weights) -> PolicySettings:
    """Declare the loop's parameters on ``node`` (defaults from ``weights``); their values."""
    control_rate = declare_float(node, 'control_rate', 10.0, 1.0, 50.0,
                                 'Control steps per second (paper: 10 Hz)')
    watchdog_timeout = declare_float(
        node, 'watchdog_timeout', 0.3, 0.05, 5.0,
        'Seconds without a valid scan after which the robot is stopped')
    forward_speed = declare_float(
        node, 'forward_speed', weights.action_set.forward_speed, 0.0, 2.0,
        "Forward speed in m/s sent with every action (default: the checkpoint's)")
    rates = node.declare_parameter(
        'angular_rates', list(weights.action_set.angular_rates), ParameterDescriptor(
            description='Angular rate in rad/s of each action, as many as the checkpoint '
                        f"has actions (default: the checkpoint's), |w| <= "
                        f'{MAX_ANGULAR_RATE}')).value
    action_set = checked_action_set(forward_speed, rates, len(weights.action_set))
    spec = declare_scan_spec(node, weights.spec)
    if spec.beams != weights.spec.beams:
        raise ValueError(f'scan.beams {spec.beams} differs from the {weights.spec.beams} '
                         'of the checkpoint')
    scan_limits = declare_scan_limits(node)
    greedy = declare_bool(node, 'greedy', False,
                          'Take the most likely action instead of sampling the policy')
    seed = declare_int(node, 'seed', 0, 0, 2 ** 31 - 1, 'Seed of action sampling')
    act_on_scan = declare_text(
        node, 'control_mode', 'timer', 'timer: decide at control_rate on the newest scan; '
        'scan: decide as each scan arrives (lowest latency; the timer then only enforces '
        'the watchdog)', ('timer', 'scan')) == 'scan'
    stamped = declare_bool(node, 'cmd_vel_stamped', False,
                           'Publish cmd_vel as geometry_msgs/TwistStamped (Jazzy '
                           'diff_drive_controller, nav2) instead of geometry_msgs/Twist')
    frame_id = declare_text(node, 'cmd_vel_frame_id', 'base_link',
                            'header.frame_id of a stamped cmd_vel')
    stamp_source = declare_text(
        node, 'cmd_vel_stamp', 'scan', 'header.stamp of a stamped cmd_vel: scan (the stamp '
        'of the scan the command was decided on; stops are stamped now) or now', STAMP_SOURCES)
    return PolicySettings(control_rate, watchdog_timeout, action_set, spec, scan_limits,
                          greedy, seed, act_on_scan, stamped, frame_id, stamp_source)
