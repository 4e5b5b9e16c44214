"""``scan_doctor`` over real DDS: reports usable scans and says why unusable ones are not."""

import math
import sys

from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan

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
