"""
``policy_node``: the MACN policy driving a robot from its lidar at a fixed control rate.

Every ``1 / control_rate`` s (ROS time) it takes the newest *valid* scan and publishes a
``cmd_vel`` Twist plus a :class:`~macn_nav.events.Decision` on ``macn/decision``; a scan is used
once, so the recurrent state advances once per scan, and between scans the last command is held.
With ``control_mode: scan`` it decides as each scan arrives instead (lowest latency).
It stops the robot (zero Twist, repeated every period) when:

* no valid scan arrived for ``watchdog_timeout`` s (the watchdog), until scans return; a blind
  scan (too many invalid or too-close readings, :class:`~macn_nav.scan.ScanLimits`) is not
  valid, and ``/diagnostics`` names why the last scan was refused;
* the model's output is not finite;
* an episode ended (``macn/episode`` goal / collision / timeout), until the next start;
* the process is asked to stop (SIGINT / SIGTERM): a final zero Twist goes out before exit.

Weights come from ``checkpoint`` (empty: the shipped circuit weights) and are hot-swapped when a
:class:`~macn_nav.events.WeightsUpdate` arrives on ``macn/weights``: loaded and verified in a
background thread, swapped at the next episode start (or at once when the update says ``now``);
a checkpoint that fails to load is refused with a log line and the old weights keep driving.
Health goes to ``/diagnostics`` once a second.
"""

import math
import re
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist
from macn_nav.actions import ActionSet, ActionSetError
from macn_nav.checkpoint import CheckpointError
from macn_nav.control import Controller, load_weights, WeightsError
from macn_nav.events import (Decision, DECISION_TOPIC, EPISODE_TOPIC, EpisodeEvent,
                             WEIGHTS_TOPIC, WeightsUpdate)
from macn_nav.nodes.messages import parse_payload, scan_message_to_input, twist_for_action
from macn_nav.nodes.parameters import declare_bool, declare_float, declare_int, declare_text
from macn_nav.nodes.parameters import declare_scan_limits, declare_scan_spec, reject_non_finite
from macn_nav.nodes.qos import command_qos, latched_qos
from macn_nav.nodes.runner import main_for
from macn_nav.scan import ScanError
from macn_nav.weights import default_checkpoint
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan
from std_msgs.msg import String
import torch

MAX_ANGULAR_RATE = 10.0
"""Largest angular rate (rad/s) accepted in ``angular_rates``."""


class PolicyNode(Node):
    """Subscribes ``scan``, publishes ``cmd_vel`` and decisions at ``control_rate``."""

    def __init__(self):
        super().__init__('policy_node')
        path = declare_text(self, 'checkpoint', '',
                            'Checkpoint to drive with; empty: the shipped circuit weights')
        weights = load_weights(path or default_checkpoint('circuit'))
        self.control_rate = declare_float(self, 'control_rate', 10.0, 1.0, 50.0,
                                          'Control steps per second (paper: 10 Hz)')
        self.watchdog_timeout = declare_float(
            self, 'watchdog_timeout', 0.3, 0.05, 5.0,
            'Seconds without a valid scan after which the robot is stopped')
        forward_speed = declare_float(
            self, 'forward_speed', weights.action_set.forward_speed, 0.0, 2.0,
            "Forward speed in m/s sent with every action (default: the checkpoint's)")
        rates = self.declare_parameter(
            'angular_rates', list(weights.action_set.angular_rates), ParameterDescriptor(
                description='Angular rate in rad/s of each action, as many as the checkpoint '
                            f"has actions (default: the checkpoint's), |w| <= "
                            f'{MAX_ANGULAR_RATE}')).value
        self.action_set = self._action_set(forward_speed, rates, len(weights.action_set))
        spec = declare_scan_spec(self, weights.spec)
        if spec.beams != weights.spec.beams:
            raise ValueError(f'scan.beams {spec.beams} differs from the {weights.spec.beams} '
                             'of the checkpoint')
        self.spec = spec
        self.scan_limits = declare_scan_limits(self)
        torch.set_num_threads(declare_int(self, 'torch_threads', 1, 1, 16,
                                          'Threads torch may use for one forward pass'))
        greedy = declare_bool(self, 'greedy', False,
                              'Take the most likely action instead of sampling the policy')
        seed = declare_int(self, 'seed', 0, 0, 2 ** 31 - 1, 'Seed of action sampling')
        self.act_on_scan = declare_text(
            self, 'control_mode', 'timer', 'timer: decide at control_rate on the newest scan; '
            'scan: decide as each scan arrives (lowest latency; the timer then only enforces '
            'the watchdog)', ('timer', 'scan')) == 'scan'
        self.add_on_set_parameters_callback(self.on_set_parameters)

        self.controller = Controller(weights, greedy=greedy, seed=seed)
        self.commands = self.create_publisher(Twist, 'cmd_vel', command_qos())
        self.decisions = self.create_publisher(String, DECISION_TOPIC, 10)
        self.diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(LaserScan, 'scan', self.on_scan, qos_profile_sensor_data)
        self.create_subscription(String, EPISODE_TOPIC, self.on_episode, latched_qos())
        # Only the newest update matters: a late joiner gets the last one, not a history.
        self.create_subscription(String, WEIGHTS_TOPIC, self.on_weights, latched_qos(depth=1))
        self.newest_update = None
        self.update_ready = threading.Condition()
        threading.Thread(target=self._load_updates, daemon=True).start()
        self.timer = self.create_timer(1.0 / self.control_rate, self.on_control_step)
        self.create_timer(1.0, self.publish_health)

        self.latest = None  # (model input, scan stamp, receipt time in s) of the newest valid scan
        self.used_stamp = None
        self.command = Twist()
        self.stopped_reason = None
        self.watchdog_tripped = False
        self.episode = 0
        self.step = 0
        self.steps_this_second = 0
        self.inference_ms = []
        self.scan_errors = {}
        self.refusal = None  # why the scans since the last valid one were refused
        self.get_logger().info(
            f'policy ready: weights {weights.version} ({weights.path}), '
            f'{len(self.action_set)} actions at {self.action_set.forward_speed} m/s, '
            f'{self.control_rate} Hz, watchdog {self.watchdog_timeout} s')

    def _action_set(self, forward_speed, rates, count) -> ActionSet:
        if len(rates) != count or not all(math.isfinite(r) and abs(r) <= MAX_ANGULAR_RATE
                                          for r in rates):
            raise ValueError(f'angular_rates must be {count} finite values with |w| <= '
                             f'{MAX_ANGULAR_RATE}, got {list(rates)}')
        try:
            return ActionSet(forward_speed, tuple(rates))
        except ActionSetError as error:
            raise ValueError(str(error)) from None

    def on_set_parameters(self, parameters) -> SetParametersResult:
        """Apply runtime changes of rate, timeout, speed and rates; refuse anything unsafe."""
        finite = reject_non_finite(parameters)
        if not finite.successful:
            return finite
        changes = {parameter.name: parameter.value for parameter in parameters}
        fixed = set(changes) - {'control_rate', 'watchdog_timeout', 'forward_speed',
                                'angular_rates', 'greedy'}
        if fixed:
            return SetParametersResult(successful=False,
                                       reason=f'{sorted(fixed)} can only be set at start-up')
        try:
            action_set = self._action_set(
                changes.get('forward_speed', self.action_set.forward_speed),
                changes.get('angular_rates', self.action_set.angular_rates),
                len(self.action_set))
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        self.action_set = action_set
        self.watchdog_timeout = changes.get('watchdog_timeout', self.watchdog_timeout)
        self.controller.greedy = changes.get('greedy', self.controller.greedy)
        if 'control_rate' in changes:
            self.control_rate = changes['control_rate']
            self.timer.timer_period_ns = int(1e9 / self.control_rate)
            self.timer.reset()
        return SetParametersResult(successful=True)

    def now(self) -> float:
        """ROS time in seconds (sim time under ``use_sim_time``)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def on_scan(self, scan):
        try:
            model_input = scan_message_to_input(scan, self.spec, self.scan_limits)
        except ScanError as error:
            self.refusal = str(error)
            self.log_scan_error(self.refusal)
            return
        self.refusal = None
        stamp = (int(scan.header.stamp.sec), int(scan.header.stamp.nanosec))
        self.latest = (model_input, stamp, self.now())
        if self.act_on_scan and self.stopped_reason is None:
            self.watchdog_tripped = False
            self.used_stamp = stamp
            self.command = self.decide(model_input, stamp)

    def log_scan_error(self, reason):
        # One line per distinct reason every 2 s: a flood of bad scans must not flood the log.
        # Reasons that differ only in their numbers (how many readings were invalid) are one.
        kind = re.sub(r'\d+(\.\d+)?', '#', reason)
        now = time.monotonic()
        if now - self.scan_errors.get(kind, -math.inf) >= 2.0:
            self.scan_errors[kind] = now
            self.get_logger().error(f'dropped unusable scan: {reason}')

    def on_episode(self, message):
        event = parse_payload(self, EpisodeEvent, message, 'episode event')
        if event is None:
            return
        if event.ends_episode:
            self.stopped_reason = f'episode ended ({event.event})'
            self.get_logger().info(f'episode {event.episode} {event.event}: stopping')
        else:
            self.controller.begin_episode()
            self.stopped_reason = None
            self.episode += 1
            self.step = 0
            self.get_logger().info(f'episode {event.episode} started: memory reset, weights '
                                   f'{self.controller.weights.version}')

    def on_weights(self, message):
        update = parse_payload(self, WeightsUpdate, message, 'weights update')
        if update is None:
            return
        with self.update_ready:
            self.newest_update = update
            self.update_ready.notify()

    def _load_updates(self):
        # One loader, newest update wins: two updates in quick succession (an update, then a
        # rollback) can never be applied out of order.
        while True:
            with self.update_ready:
                self.update_ready.wait_for(lambda: self.newest_update is not None)
                update, self.newest_update = self.newest_update, None
            self._load_update(update)

    def _load_update(self, update):
        try:
            weights = load_weights(update.checkpoint)
            if weights.version != update.version:
                raise WeightsError(f'update names version {update.version!r}, the file holds '
                                   f'{weights.version!r}')
            self.controller.offer(weights, now=update.when == 'now')
        except (CheckpointError, WeightsError, OSError) as error:
            self.get_logger().error(f'refused weights {update.checkpoint}: {error}; still '
                                    f'driving {self.controller.weights.version}')
            return
        self.get_logger().info(f'weights {weights.version} ({update.reason}) accepted, '
                               f'swap {update.when.replace("_", " ")}')

    def on_control_step(self):
        latest = self.latest
        if self.stopped_reason is not None:
            self.publish_command(Twist())
            return
        if latest is None or self.now() - latest[2] > self.watchdog_timeout:
            if not self.watchdog_tripped:
                refused = f' (the last was refused: {self.refusal})' if self.refusal else ''
                self.get_logger().warn(
                    f'no valid scan for {self.watchdog_timeout} s: stopping{refused}')
            self.watchdog_tripped = True
            self.publish_command(Twist())
            return
        if self.watchdog_tripped:
            self.get_logger().info('scans are back: driving')
            self.watchdog_tripped = False
        if self.act_on_scan:
            return
        model_input, stamp, _ = latest
        if stamp == self.used_stamp:
            self.publish_command(self.command)  # no new scan: hold the last command
        else:
            self.used_stamp = stamp
            self.command = self.decide(model_input, stamp)

    def decide(self, model_input, stamp) -> Twist:
        """Run the policy on one scan; publish the command first, then the decision."""
        started = time.perf_counter()
        step = self.controller.decide(model_input)
        self.inference_ms.append((time.perf_counter() - started) * 1e3)
        if step is None:
            self.get_logger().error('model output is not finite: stopping for this step',
                                    throttle_duration_sec=2.0)
            self.publish_command(Twist())
            return Twist()
        command = twist_for_action(self.action_set, step.action)
        self.publish_command(command)
        decision = Decision(scan_stamp=stamp, action=step.action,
                            probabilities=step.probabilities, value=step.value,
                            weights_version=step.version, episode=self.episode,
                            step=self.step, episode_start=step.episode_start,
                            greedy=self.controller.greedy)
        self.decisions.publish(String(data=decision.to_json()))
        self.step += 1
        return command

    def publish_command(self, twist):
        self.commands.publish(twist)
        self.steps_this_second += 1

    def publish_health(self):
        samples = np.array(self.inference_ms) if self.inference_ms else np.zeros(1)
        self.inference_ms = []
        status = DiagnosticStatus(name='macn_nav/policy_node', hardware_id='policy')
        if self.watchdog_tripped:
            status.level = DiagnosticStatus.ERROR
            status.message = 'watchdog: no valid scan' + (
                f'; the last was refused: {self.refusal}' if self.refusal else '')
        elif self.stopped_reason is not None:
            status.level, status.message = DiagnosticStatus.OK, self.stopped_reason
        else:
            status.level, status.message = DiagnosticStatus.OK, 'driving'
        status.values = [KeyValue(key=key, value=str(value)) for key, value in (
            ('command_rate_hz', self.steps_this_second),
            ('inference_ms_p50', f'{np.percentile(samples, 50):.3f}'),
            ('inference_ms_max', f'{samples.max():.3f}'),
            ('weights_version', self.controller.weights.version),
            ('scan_refused', self.refusal or ''),
            ('episode', self.episode), ('step', self.step))]
        self.steps_this_second = 0
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics.publish(array)

    def on_shutdown(self):
        """Stop the robot: a zero Twist, waited for by reliable subscribers (up to 0.5 s)."""
        self.stopped_reason = 'shutting down'
        self.commands.publish(Twist())
        self.commands.wait_for_all_acked(Duration(seconds=0.5))


main = main_for(PolicyNode)


if __name__ == '__main__':
    main()
