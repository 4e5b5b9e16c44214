"""``scan_doctor`` over real DDS: usable scans, why unusable ones are not, and warnings."""

import math
import sys

import numpy as np
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan

from test_policy_node import set_parameter  # noqa: I100 - test helper module
from test_scan_real_logs import carmen_scans, hokuyo_scans

DOCTOR = [sys.executable, '-m', 'macn_nav.nodes.scan_doctor', '--ros-args',
          '-p', 'report_period:=0.3']


def make_scan(count=360, increment=math.radians(1.0)):
    scan = LaserScan()
    scan.angle_min = -math.pi
    scan.angle_increment = increment
    scan.angle_max = scan.angle_min + (count - 1) * increment
    scan.range_min = 0.1
    scan.range_max = 10.0
    scan.ranges = [2.0] * (count - 3) + [math.inf, -math.inf, math.nan]
    return scan


def publish_until(ros_node, doctor, scan, pattern):
    publisher = ros_node.node.create_publisher(LaserScan, 'scan', qos_profile_sensor_data)
    found = []

    def seen():
        publisher.publish(scan)
        ros_node.spin_for(0.05)
        found[:] = [doctor.search(pattern)]
        return found[0] is not None

    assert ros_node.spin_until(seen, timeout=20.0), doctor.log()
    return found[0]


def test_usable_scan_report_counts_rep117_classes(launch, ros_node):
    doctor = launch(DOCTOR, name='scan_doctor')
    match = publish_until(ros_node, doctor, make_scan(),
                          r'usable scan \(360 beams.*readings (\{.*?\})')
    assert match.group(1) == "{'valid': 357, 'no_return': 1, 'too_close': 1, 'invalid': 1}"


def test_unusable_scan_is_reported_with_the_reason(launch, ros_node):
    doctor = launch(DOCTOR, name='scan_doctor')
    publish_until(ros_node, doctor, make_scan(increment=0.0),
                  r'UNUSABLE scan .*angle_increment is 0')
    assert doctor.running()


def test_blind_scan_is_unusable_with_the_reason(launch, ros_node):
    doctor = launch(DOCTOR, name='scan_doctor')
    scan = make_scan()
    scan.ranges = [math.nan] * 360
    publish_until(ros_node, doctor, scan,
                  r'UNUSABLE scan \(360 beams.*too many invalid readings: 240 of the 240 inside '
                  r"the model's field of view \(100\.0%\)")


def test_a_lidar_reporting_every_reading_too_close_is_unusable_with_the_reason(launch, ros_node):
    doctor = launch(DOCTOR, name='scan_doctor')
    scan = make_scan()
    scan.ranges = [0.0] * 360  # below range_min: a covered window, a driver reporting errors as 0
    publish_until(ros_node, doctor, scan,
                  r'UNUSABLE scan \(360 beams.*too many too-close readings: 240 of the 240 '
                  r"inside the model's field of view \(100\.0%\)")
    # It reads its parameters once: a change at runtime is refused, not silently ignored.
    refused = set_parameter(ros_node, 'scan.max_too_close_share', 1.0, node='scan_doctor')
    assert not refused.successful and 'start-up' in refused.reason


def real_scan(ranges, angle_min, angle_increment, range_min, range_max, **_):
    scan = make_scan(count=len(ranges), increment=angle_increment)
    scan.angle_min = angle_min
    scan.angle_max = angle_min + (len(ranges) - 1) * angle_increment
    scan.range_min, scan.range_max = range_min, range_max
    scan.ranges = [float(value) for value in ranges]
    return scan


def test_hokuyo_reporting_errors_as_zero_is_usable_with_a_too_close_warning(
        launch, ros_node, shared_dir):
    doctor = launch(DOCTOR, name='scan_doctor')
    worst = max(hokuyo_scans(shared_dir), key=lambda scan: np.mean(scan['ranges'] < 0.02))
    publish_until(ros_node, doctor, real_scan(**worst),
                  r'usable scan \(681 beams.*too close 13\.7%')
    publish_until(ros_node, doctor, real_scan(**worst),
                  r"13\.7% of the readings inside the model's field of view are too close.*"
                  r'Hokuyo drivers report their errors as 0')
    assert doctor.search('covers') is None, 'a 239 degree URG covers the 240 degree model'


def test_sick_covering_180_degrees_draws_a_coverage_warning(launch, ros_node, shared_dir):
    doctor = launch(DOCTOR, name='scan_doctor')
    intel = next(carmen_scans(shared_dir / 'data/real_scans/intel_research_lab/intel.gfs.log'))
    publish_until(ros_node, doctor, real_scan(**intel),
                  r'usable scan \(180 beams.*coverage 76%, invalid 0\.0%, too close 0\.0%')
    publish_until(ros_node, doctor, real_scan(**intel),
                  r"the lidar covers 76% of the model's 240 deg field of view")
