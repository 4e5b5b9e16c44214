"""Test peer: publishes LaserScans on /scan and prints every Twist it receives on /cmd_vel."""

import math

from geometry_msgs.msg import Twist
from macn_nav.nodes.runner import main_for
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan


class ScanTwistPeer(Node):
    """Publishes a 100-beam scan at 20 Hz; echoes received Twists to stdout."""

    def __init__(self):
        super().__init__('scan_twist_peer')
        self.publisher = self.create_publisher(LaserScan, 'scan', qos_profile_sensor_data)
        self.create_subscription(Twist, 'cmd_vel', self.on_twist, 10)
        self.sequence = 0
        self.create_timer(0.05, self.publish_scan)
        print('peer ready', flush=True)

    def publish_scan(self):
        scan = LaserScan()
        scan.header.stamp = self.get_clock().now().to_msg()
        scan.header.frame_id = 'laser'
        scan.angle_min = -math.radians(120.0)
        scan.angle_increment = math.radians(240.0) / 100
        scan.angle_max = scan.angle_min + 99 * scan.angle_increment
        scan.range_min = 0.02
        scan.range_max = 5.6
        scan.ranges = [1.0 + 0.01 * self.sequence] * 99 + [math.inf]
        self.publisher.publish(scan)
        self.sequence += 1

    def on_twist(self, twist):
        print(f'twist linear.x={twist.linear.x!r} angular.z={twist.angular.z!r}', flush=True)


main = main_for(ScanTwistPeer)


if __name__ == '__main__':
    main()
