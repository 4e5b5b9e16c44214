"""
``scan_doctor``: tells whether a lidar's ``/scan`` is usable by the policy, and why not.

Run it against the robot's lidar driver before the policy: it reports the scan rate, geometry,
REP 117 reading classes and what the model input looks like, once per ``report_period``. A scan
the policy would refuse (bad geometry, or blind: too many invalid or too-close readings) is
reported as UNUSABLE with the reason; a usable one can still draw warnings, when the lidar covers
much less than the model's field of view or reports many readings as too close. Its parameters
are read at start-up only.
"""

import math
import time

from macn_nav.nodes.parameters import declare_float, declare_scan_limits, declare_scan_spec
from macn_nav.nodes.parameters import start_up_only
from macn_nav.nodes.runner import main_for
from macn_nav.scan import adapt_scan, classify_readings, laserscan_fields, ScanError, ScanHealth
from macn_nav.scan import ScanSpec
import numpy as np
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan


def reading_classes(ranges, range_min, range_max) -> dict:
    """Count the REP 117 reading classes in one scan's ranges."""
    classes = classify_readings(ranges, range_min, range_max)
    return {name: int(np.count_nonzero(mask)) for name, mask in classes._asdict().items()}


def health_warnings(health: ScanHealth, spec: ScanSpec, min_coverage: float,
                    warn_too_close_share: float) -> list:
    """Say what in a scan's health is worth a warning, even when the policy can use it."""
    warnings = []
    if health.coverage < min_coverage:
        warnings.append(
            f"the lidar covers {health.coverage:.0%} of the model's "
            f'{math.degrees(spec.fov):.0f} deg field of view: the model reads the rest as no '
            'return (open space)')
    if health.too_close_share > warn_too_close_share:
        warnings.append(
            f"{health.too_close_share:.1%} of the readings inside the model's field of view are "
            'too close (below range_min, or -inf): the model sees an obstacle at the sensor '
            'there; Hokuyo drivers report their errors as 0')
    return warnings


class ScanDoctor(Node):
    """Subscribes ``scan`` and logs a usability report every ``report_period`` seconds."""

    def __init__(self):
        super().__init__('scan_doctor')
        self.spec = declare_scan_spec(self)
        self.scan_limits = declare_scan_limits(self)
        self.min_coverage = declare_float(
            self, 'min_coverage', 0.9, 0.0, 1.0,
            'Warn when the lidar covers less of the model field of view than this share (a 180 '
            'deg SICK under the 240 deg model covers 0.76)')
        # Far below scan.max_too_close_share: a share that is still usable may be worth a look.
        self.warn_too_close_share = declare_float(
            self, 'warn_too_close_share', 0.02, 0.0, 1.0,
            'Warn when more of the readings inside the model field of view than this share are '
            'too close (real logs: SICK 0; a Hokuyo URG passing its errors through as 0: median '
            '0.066, up to 0.137)')
        period = declare_float(self, 'report_period', 2.0, 0.1, 60.0,
                               'Seconds between two reports')
        self.add_on_set_parameters_callback(start_up_only)
        self.create_subscription(LaserScan, 'scan', self.on_scan, qos_profile_sensor_data)
        self.create_timer(period, self.report)
        self.latest = None
        self.count = 0
        self.started = time.monotonic()

    def on_scan(self, scan):
        self.latest = scan
        self.count += 1

    def report(self):
        elapsed = time.monotonic() - self.started
        self.started = time.monotonic()
        rate = self.count / elapsed if elapsed > 0 else 0.0
        self.count = 0
        scan = self.latest
        if scan is None:
            self.get_logger().warn('no scan received on %s' % self.resolve_topic_name('scan'))
            return
        self.latest = None
        classes = reading_classes(scan.ranges, scan.range_min, scan.range_max)
        fov = math.degrees(scan.angle_max - scan.angle_min)
        increment = math.degrees(scan.angle_increment)
        geometry = (f'{len(scan.ranges)} beams, fov {fov:.1f} deg, '
                    f'increment {increment:+.3f} deg, '
                    f'range {scan.range_min:g}..{scan.range_max:g} m, {rate:.1f} Hz')
        try:
            model_input, health = adapt_scan(spec=self.spec, **laserscan_fields(scan))
        except ScanError as error:
            self.get_logger().error(f'UNUSABLE scan ({geometry}): {error}')
            return
        view = (f"inside the model's view: {health.readings} readings, coverage "
                f'{health.coverage:.0%}, invalid {health.invalid_share:.1%}, too close '
                f'{health.too_close_share:.1%}')
        refusal = health.refusal(self.scan_limits)
        if refusal is not None:
            self.get_logger().error(
                f'UNUSABLE scan ({geometry}): {refusal}; readings {classes}; {view}')
        else:
            self.get_logger().info(
                f'usable scan ({geometry}); readings {classes}; model input '
                f'{model_input.size} beams, min {model_input.min():.3f}, no-return share '
                f'{np.mean(model_input >= 1.0):.2f}; {view}')
        for warning in health_warnings(health, self.spec, self.min_coverage,
                                       self.warn_too_close_share):
            self.get_logger().warn(warning)


main = main_for(ScanDoctor)


if __name__ == '__main__':
    main()
