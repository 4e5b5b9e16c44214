"""
The control loop of ``policy_node`` and ``managed_policy_node``: scans in, ``cmd_vel`` out.

:class:`PolicyLoop` wires the loop onto a node (its parameters:
:mod:`macn_nav.nodes.policy_parameters`): the ``cmd_vel`` (``Twist`` or ``TwistStamped``) and
decision publishers, the scan, episode and weights subscriptions, the weights loader thread and,
between :meth:`PolicyLoop.start` and :meth:`PolicyLoop.halt`, the control timer.
:meth:`PolicyLoop.close` releases all of it. The decisions themselves are
:class:`macn_nav.control.Controller`'s.

The control timer runs at twice the control rate and its expiries alternate between a control
step and a quiet slot half a period after it, phase-locked to the steps (a rate change restarts
both; under sim time, where ``/clock`` advances a period at once, every expiry is a step and the
slot's work follows it). The quiet slot is where work beside the loop goes: the node's 1 Hz
health report (:meth:`PolicyLoop.between_steps`; on its own timer, started with the control
timer, it ran just before every tenth command) and the start of a deferred weights load.

In ``control_mode: timer`` each valid scan's step is taken as it arrives
(:meth:`Controller.prepare`) and the tick commits the newest scan's step and publishes it: the
tick's work, and so the command's period, does not depend on whether a scan came since the last
tick (with a lidar at the control rate, the scans and the ticks otherwise interleave by chance).

The loader loads a rollback (``when: now``) at once, and an update for the next episode only
while the loop holds the robot stopped (an episode ended, the watchdog, halted), starting in a
quiet slot: the load's CPU then never competes with a period that drives, nor with a command
going out, and the update still drives the next episode (one offered before the episode's
first decision drives it, :meth:`Controller.offer`).
"""

import math
import os
import re
import threading
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist
from macn_nav.checkpoint_file import CheckpointError
from macn_nav.control import Controller, load_weights, WeightsError
from macn_nav.events import (Decision, DECISION_TOPIC, EPISODE_TOPIC, EpisodeEvent,
                             WEIGHTS_TOPIC, WeightsUpdate)
from macn_nav.nodes.messages import command_message, command_type, parse_payload
from macn_nav.nodes.messages import scan_message_to_input, twist_for_action
from macn_nav.nodes.parameters import reject_non_finite
from macn_nav.nodes.policy_parameters import checked_action_set, PolicySettings
from macn_nav.nodes.policy_parameters import RUNTIME_PARAMETERS
from macn_nav.nodes.qos import command_qos, DECISION_DEPTH, latched_qos
from macn_nav.placement import runs_real_time
from macn_nav.scan import ScanError
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan
from std_msgs.msg import String

STATUS_NAME = 'macn_nav/policy_node'
"""The ``DiagnosticStatus.name`` both policy nodes report under on ``/diagnostics``."""

STAGES = ('adapter', 'inference', 'publish')
"""
Where a scan's time in the node goes, each on ``/diagnostics`` as ``<stage>_ms_p50`` / ``_max``
over the last second: LaserScan -> model input, the policy step, ``cmd_vel`` + decision out.
"""


class PolicyLoop:
    """The policy's publishers, subscriptions, loader and control timer on one node."""

    def __init__(self, node, weights, settings: PolicySettings,
                 fixed='can only be set at start-up'):
        self.node = node
        self.fixed = fixed  # why other parameters than RUNTIME_PARAMETERS are refused
        self.settings = settings
        self.control_rate = settings.control_rate
        self.watchdog_timeout = settings.watchdog_timeout
        self.action_set = settings.action_set
        self.controller = Controller(weights, greedy=settings.greedy, seed=settings.seed)
        self.commands = node.create_publisher(command_type(settings.stamped), 'cmd_vel',
                                              command_qos())
        self.decisions = node.create_publisher(String, DECISION_TOPIC, DECISION_DEPTH)
        # Only the newest update matters: a late joiner gets the last one, not a history.
        self.weights_updates = node.create_subscription(String, WEIGHTS_TOPIC, self.on_weights,
                                                        latched_qos(depth=1))
        self.subscriptions = [
            node.create_subscription(LaserScan, 'scan', self.on_scan, qos_profile_sensor_data),
            node.create_subscription(String, EPISODE_TOPIC, self.on_episode, latched_qos()),
            self.weights_updates]
        self.newest_update = None
        self.closed = False
        self.update_ready = threading.Condition()
        self.quiet = threading.Event()  # set at each quiet slot, half a period after a step
        self.quiet_work = None  # what between_steps left for the next quiet slot
        self.next_step = 0.0  # when (ROS time, s) the next control step is due
        self.slot_missed = False  # whether the last expiry was a step, with no slot after it
        self.loader = threading.Thread(target=self._load_updates, daemon=True)
        self.loader.start()
        self.timer = None

        self.latest = None  # (model input, scan stamp, receipt time in s) of the newest valid scan
        self.used_stamp = None
        self.command = (Twist(), None)  # the command held between scans, and its stamp
        self.stopped_reason = None
        self.watchdog_tripped = False
        self.episode = 0
        self.step = 0
        self.steps_this_second = 0
        self.stage_ms = {stage: [] for stage in STAGES}  # this second's, per stage
        self.scan_errors = {}
        self.refusal = None  # why the scans since the last valid one were refused

    def describe(self) -> str:
        """One line: the weights, actions, rate, watchdog and command type."""
        weights = self.controller.weights
        kind = 'TwistStamped' if self.settings.stamped else 'Twist'
        return (f'weights {weights.version} ({weights.path}), {len(self.action_set)} actions at '
                f'{self.action_set.forward_speed} m/s, {self.control_rate} Hz, watchdog '
                f'{self.watchdog_timeout} s, cmd_vel {kind}')

    @property
    def active(self) -> bool:
        """Whether the control timer runs (between :meth:`start` and :meth:`halt`)."""
        return self.timer is not None

    def start(self):
        """Start the control timer: from now on the loop drives (or stops) the robot."""
        if self.timer is None:
            self.timer = self.node.create_timer(0.5 / self.control_rate, self.on_timer)
            self.next_step, self.slot_missed = self.now() + 0.5 / self.control_rate, False

    def halt(self):
        """Stop the control timer and the robot: one zero command, waited for (0.5 s)."""
        if self.timer is not None:
            self.node.destroy_timer(self.timer)
            self.timer = None
        self.quiet_work = None  # with no slot to come, the next request runs at once
        self.stop_robot()
        self.standstill_changed()

    def between_steps(self, work):
        """
        Run ``work()`` in the next quiet slot, half a period after a step; now if none comes.

        For the node's own periodic work, on the executor's thread. On a timer of its own,
        started with the control timer, the 1 Hz health report ran just before every tenth
        command (~1.5 ms late: the idle jitter p99; BENCHMARKS.md, "Control loop over DDS"),
        and right after a command it delayed the command's delivery to a driver on the same
        core. The newest request replaces one not run yet.
        """
        if self.active:
            self.quiet_work = work
        else:
            work()

    @property
    def standing_still(self) -> bool:
        """Whether the loop holds the robot stopped: between episodes, on the watchdog, halted."""
        return self.stopped_reason is not None or self.watchdog_tripped or not self.active

    def standstill_changed(self):
        """Wake the loader: an update it holds back until the robot stands still may load."""
        with self.update_ready:
            self.update_ready.notify()

    def stop_robot(self):
        """Publish a zero command and wait up to 0.5 s for reliable subscribers to take it."""
        self.commands.publish(self.command_message(Twist(), None))
        self.commands.wait_for_all_acked(Duration(seconds=0.5))

    def close(self):
        """Release everything the loop created on its node; it cannot be started again."""
        if self.timer is not None:
            self.node.destroy_timer(self.timer)
            self.timer = None
        for subscription in self.subscriptions:
            self.node.destroy_subscription(subscription)
        self.node.destroy_publisher(self.commands)
        self.node.destroy_publisher(self.decisions)
        with self.update_ready:
            self.closed = True
            self.update_ready.notify()
        self.loader.join(timeout=10.0)

    def on_set_parameters(self, parameters) -> SetParametersResult:
        """Apply runtime changes of rate, timeout, speed and rates; refuse anything unsafe."""
        finite = reject_non_finite(parameters)
        if not finite.successful:
            return finite
        changes = {parameter.name: parameter.value for parameter in parameters}
        fixed = set(changes) - RUNTIME_PARAMETERS
        if fixed:
            return SetParametersResult(successful=False,
                                       reason=f'{sorted(fixed)} {self.fixed}')
        try:
            action_set = checked_action_set(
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
            if self.timer is not None:
                self.timer.timer_period_ns = int(0.5e9 / self.control_rate)
                self.timer.reset()
                self.next_step = self.now() + 0.5 / self.control_rate
        return SetParametersResult(successful=True)

    def now(self) -> float:
        """ROS time in seconds (sim time under ``use_sim_time``)."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def command_message(self, twist, scan_stamp):
        """``twist`` as ``cmd_vel`` carries it; stamped with the scan's stamp, or now."""
        if not self.settings.stamped:
            return twist
        if scan_stamp is None or self.settings.stamp_source == 'now':
            stamp = self.node.get_clock().now().to_msg()
        else:
            stamp = Time(sec=scan_stamp[0], nanosec=scan_stamp[1])
        return command_message(twist, True, stamp, self.settings.frame_id)

    def on_scan(self, scan):
        started = time.perf_counter()
        try:
            model_input = scan_message_to_input(scan, self.settings.spec,
                                                self.settings.scan_limits)
            self.stage_ms['adapter'].append((time.perf_counter() - started) * 1e3)
        except ScanError as error:
            self.refusal = str(error)
            self.log_scan_error(self.refusal)
            return
        self.refusal = None
        stamp = (int(scan.header.stamp.sec), int(scan.header.stamp.nanosec))
        self.latest = (model_input, stamp, self.now())
        if not (self.active and self.stopped_reason is None):
            return
        if self.settings.act_on_scan:
            self.watchdog_tripped = False
            self.used_stamp = stamp
            self.command = (self.decide(model_input, stamp), stamp)
        else:  # the step now; the tick commits it if this is still the newest scan
            started = time.perf_counter()
            self.controller.prepare(model_input)
            self.stage_ms['inference'].append((time.perf_counter() - started) * 1e3)

    def log_scan_error(self, reason):
        # One line per distinct reason every 2 s: a flood of bad scans must not flood the log.
        # Reasons that differ only in their numbers (how many readings were invalid) are one.
        kind = re.sub(r'\d+(\.\d+)?', '#', reason)
        now = time.monotonic()
        if now - self.scan_errors.get(kind, -math.inf) >= 2.0:
            self.scan_errors[kind] = now
            self.node.get_logger().error(f'dropped unusable scan: {reason}')

    def on_episode(self, message):
        event = parse_payload(self.node, EpisodeEvent, message, 'episode event')
        if event is None:
            return
        if event.ends_episode:
            self.stopped_reason = f'episode ended ({event.event})'
            self.node.get_logger().info(f'episode {event.episode} {event.event}: stopping')
            self.standstill_changed()
        else:
            self.controller.begin_episode()
            self.stopped_reason = None
            self.episode += 1
            self.step = 0
            self.node.get_logger().info(f'episode {event.episode} started: memory reset, '
                                        f'weights {self.controller.weights.version}')

    def on_weights(self, message):
        update = parse_payload(self.node, WeightsUpdate, message, 'weights update')
        if update is None:
            return
        with self.update_ready:
            self.newest_update = update
            self.update_ready.notify()
        if update.when != 'now' and not self.standing_still:
            self.node.get_logger().info(f'weights {update.version} ({update.reason}) received: '
                                        'loads once the robot stands still')

    def _update_due(self) -> bool:
        # A swap at once (a rollback) loads at once. One for the next episode waits until the
        # robot stands still, where it is swapped in anyway, so that its load (digest, parse,
        # step: ~4 ms of CPU) takes nothing from the periods that drive the robot.
        update = self.newest_update
        return update is not None and (update.when == 'now' or self.standing_still)

    def _load_updates(self):
        # One loader, newest update wins: two updates in quick succession (an update, then a
        # rollback) can never be applied out of order.
        leave_real_time()
        while True:
            with self.update_ready:
                self.update_ready.wait_for(lambda: self.closed or self._update_due())
                if self.closed:
                    return
                update, self.newest_update = self.newest_update, None
            if update.when != 'now':
                # Start in a quiet slot, so that the load holds neither the core nor the GIL
                # while a command goes out (a stopped robot's zero commands keep their rate
                # too; started as a step ended, a load made that command's arrival at a driver
                # on this core ~2 ms late). Not waiting longer than two periods for a loop
                # without a timer (inactive).
                self.quiet.clear()
                self.quiet.wait(timeout=2.0 / self.control_rate)
                if self.closed:
                    return
            self._load_update(update)

    def _load_update(self, update):
        try:
            weights = load_weights(update.checkpoint)
            if weights.version != update.version:
                raise WeightsError(f'update names version {update.version!r}, the file holds '
                                   f'{weights.version!r}')
            self.controller.offer(weights, now=update.when == 'now')
        except (CheckpointError, WeightsError, OSError) as error:
            self.node.get_logger().error(f'refused weights {update.checkpoint}: {error}; still '
                                         f'driving {self.controller.weights.version}')
            return
        self.node.get_logger().info(f'weights {weights.version} ({update.reason}) accepted, '
                                    f'swap {update.when.replace("_", " ")}')

    def on_timer(self):
        # A step by the clock, not by counting expiries: under sim time /clock advances a whole
        # period at once and the timer fires once per advance, each time a step. Due means
        # within a quarter period, so that a late expiry is still the one it was.
        now, half = self.now(), 0.5 / self.control_rate
        if self.next_step - now > 2 * half:  # the clock went back (a replay's /clock restarted)
            self.next_step = now
        if now < self.next_step - 0.5 * half:
            self.slot_missed = False
            self.quiet_slot()
            return
        self.next_step = max(self.next_step + 2 * half, now + half)
        slot_missed, self.slot_missed = self.slot_missed, True
        self.control_step()
        if slot_missed:  # no slot between two steps: its work comes after the command
            self.quiet_slot()

    def quiet_slot(self):
        """Start what waits for a quiet slot: a deferred load, the work of between_steps."""
        self.quiet.set()
        work, self.quiet_work = self.quiet_work, None
        if work is not None:
            work()

    def control_step(self):
        """Publish the period's command: the newest scan's decision, held, or a stop."""
        latest = self.latest
        if self.stopped_reason is not None:
            self.publish_command(Twist(), None)
            return
        if latest is None or self.now() - latest[2] > self.watchdog_timeout:
            if not self.watchdog_tripped:
                refused = f' (the last was refused: {self.refusal})' if self.refusal else ''
                self.node.get_logger().warn(
                    f'no valid scan for {self.watchdog_timeout} s: stopping{refused}')
                self.watchdog_tripped = True
                self.standstill_changed()
            self.publish_command(Twist(), None)
            return
        if self.watchdog_tripped:
            self.node.get_logger().info('scans are back: driving')
            self.watchdog_tripped = False
        if self.settings.act_on_scan:
            return
        model_input, stamp, _ = latest
        if stamp == self.used_stamp:
            self.publish_command(*self.command)  # no new scan: hold the last command
        else:
            self.used_stamp = stamp
            self.command = (self.decide(model_input, stamp), stamp)

    def decide(self, model_input, stamp) -> Twist:
        """Run the policy on one scan; publish the command first, then the decision."""
        started = time.perf_counter()
        step = self.controller.decide(model_input)
        decided = time.perf_counter()
        if self.settings.act_on_scan:  # in timer mode the step was taken as the scan came
            self.stage_ms['inference'].append((decided - started) * 1e3)
        if step is None:
            self.node.get_logger().error('model output is not finite: stopping for this step',
                                         throttle_duration_sec=2.0)
            self.publish_command(Twist(), None)
            return Twist()
        command = twist_for_action(self.action_set, step.action)
        self.publish_command(command, stamp)
        decision = Decision(scan_stamp=stamp, action=step.action,
                            probabilities=step.probabilities, value=step.value,
                            weights_version=step.version, episode=self.episode,
                            step=self.step, episode_start=step.episode_start,
                            greedy=self.controller.greedy)
        self.decisions.publish(String(data=decision.to_json()))
        self.stage_ms['publish'].append((time.perf_counter() - decided) * 1e3)
        self.step += 1
        return command

    def publish_command(self, twist, scan_stamp):
        self.commands.publish(self.command_message(twist, scan_stamp))
        self.steps_this_second += 1

    def health(self) -> DiagnosticStatus:
        """Report the loop's status of the last second (and reset the second's counters)."""
        stages = [(stage, np.array(times or [0.0])) for stage, times in self.stage_ms.items()]
        self.stage_ms = {stage: [] for stage in STAGES}
        status = DiagnosticStatus(name=STATUS_NAME, hardware_id='policy')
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
            *((f'{stage}_ms_{name}', f'{figure(samples):.3f}') for stage, samples in stages
              for name, figure in (('p50', np.median), ('max', np.max))),
            ('weights_version', self.controller.weights.version),
            ('scan_refused', self.refusal or ''),
            ('episode', self.episode), ('step', self.step),
            # Matched endpoints, as DDS sees them from this node: is the base listening?
            ('cmd_vel_subscribers', self.commands.get_subscription_count()),
            ('decision_subscribers', self.decisions.get_subscription_count()),
            ('weights_publishers', self.weights_updates.get_publisher_count()))]
        self.steps_this_second = 0
        return status


def leave_real_time():
    """
    Move the calling thread to Linux's normal class if it runs real-time, else do nothing.

    A process started under ``chrt --fifo`` (``macn_robot``'s ``control_priority``) runs every
    thread real-time, and a real-time thread keeps its core until it blocks: loading a weights
    update held the control core from the drivers beside it for up to 28 ms (BENCHMARKS.md,
    "Control loop over DDS"). Background work runs as an ordinary thread instead.
    """
    if runs_real_time():
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def publish_status(node, publisher, status: DiagnosticStatus):
    """Publish one status on ``/diagnostics``, stamped now."""
    array = DiagnosticArray(status=[status])
    array.header.stamp = node.get_clock().now().to_msg()
    publisher.publish(array)
