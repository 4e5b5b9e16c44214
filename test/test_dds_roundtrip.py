"""Messages cross real DDS (loopback only) between a node subprocess and the test."""

import math
from pathlib import Path
import re
import sys

from geometry_msgs.msg import Twist
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan

PEER = Path(__file__).parent / 'nodes' / 'scan_twist_peer.py'


def test_laserscan_from_subprocess_reaches_test(launch, ros_node):
    launch([sys.executable, PEER], ready_line='peer ready')
    received = []
    ros_node.node.create_subscription(LaserScan, 'scan', received.append, qos_profile_sensor_data)
    assert ros_node.spin_until(lambda: len(received) >= 3, timeout=20.0), 'no scans received'
    scan = received[-1]
    assert len(scan.ranges) == 100
    assert scan.ranges[-1] == math.inf
    assert scan.header.frame_id == 'laser'
    assert math.isclose(scan.angle_increment, math.radians(2.4), rel_tol=1e-6)


def test_twist_from_test_reaches_subprocess(launch, ros_node):
    peer = launch([sys.executable, PEER], ready_line='peer ready')
    publisher = ros_node.node.create_publisher(Twist, 'cmd_vel', 10)
    assert ros_node.spin_until(lambda: publisher.get_subscription_count() > 0, timeout=20.0)
    twist = Twist()
    twist.linear.x = 0.2
    twist.angular.z = -0.5
    publisher.publish(twist)
    match = peer.wait_for_line(r'twist linear\.x=(\S+) angular\.z=(\S+)', timeout=10.0)
    assert (float(match.group(1)), float(match.group(2))) == (0.2, -0.5)


def test_peer_stops_cleanly_on_sigint(launch):
    peer = launch([sys.executable, PEER], ready_line='peer ready')
    assert peer.stop() == 0, peer.log()
    assert not re.search('Traceback', peer.log())
