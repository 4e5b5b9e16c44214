"""Test peer: waits for LaserScans on /scan, prints a line for each, exits after a count."""

import sys

import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan


def main():
    wanted = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    rclpy.init()
    node = rclpy.create_node('scan_listener')
    received = []

    def on_scan(scan):
        received.append(scan)
        print(f'scan received {len(received)} beams={len(scan.ranges)}', flush=True)

    node.create_subscription(LaserScan, 'scan', on_scan, qos_profile_sensor_data)
    try:
        while rclpy.ok() and len(received) < wanted:
            rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
