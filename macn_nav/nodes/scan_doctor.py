"""
``scan_doctor``: tells whether a lidar's ``/scan`` is usable by the policy, and why not.

Run it against the robot's lidar driver before the policy: it reports the scan rate, geometry,
REP 117 reading classes and what the model input looks like, once per ``report_period``.
"""

import math
import time

from macn_nav.nodes.messages import scan_message_to_input
from macn_nav.nodes.parameters import declare_float, declare_scan_spec, reject_non_finite
from macn_nav.nodes.runner import main_for
from macn_nav.scan import classify_readings, ScanError
import numpy as np
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan


def reading_classes(ranges, range_min, range_max) -> dict:
    """Count the REP 117 reading classes in one scan's ranges."""
    classes = classify_readings(ranges, range_min, range_max)
    return {name: int(np.count_nonzero(mask)) for name, mask in classes._asdict().items()}


class ScanDoctor(Node):
    """Subscribes ``scan`` and logs a usability report every ``report_period`` seconds."""

    def __init__(self):
        super().__init__('scan_doctor')
        self.spec = declare_scan_spec(self)
        period = declare_float(self, 'report_period', 2.0, 0.1, 60.0,
                               'Seconds between two reports')
        self.add_on_set_parameters_callback(reject_non_finite)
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
            model_input = scan_message_to_input(scan, self.spec)
        except ScanError as error:
            self.get_logger().error(f'UNUSABLE scan ({geometry}): {error}')
            return
        self.get_logger().info(
            f'usable scan ({geometry}); readings {classes}; model input {model_input.size} beams, '
            f'min {model_input.min():.3f}, no-return share {np.mean(model_input >= 1.0):.2f}')


main = main_for(ScanDoctor)


if __name__ == '__main__':
    main()
