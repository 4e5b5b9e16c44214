"""
``sim_bridge``: the pybullet Scarab on the robot's topics, so the ROS stack runs without a robot.

Subscribes ``cmd_vel`` (``geometry_msgs/Twist``, or ``geometry_msgs/TwistStamped`` with
``cmd_vel_stamped: true``, as a Jazzy ``diff_drive_controller`` takes it), publishes ``scan``
(``sensor_msgs/LaserScan``, REP 117, sensor-data QoS) and ``odom`` (``nav_msgs/Odometry``, the
ground-truth pose) once per 0.1 s control step of simulated time. With ``real_time_factor`` 1
it steps in real time and stamps with the system clock; with ``publish_clock`` it also publishes
``/clock`` (the other nodes then run with ``use_sim_time``) and may step faster than real time.
A command older than ``command_timeout`` s of simulated time stops the robot, like a real base's
watchdog.

A map world (``world:=map:<yaml>``) takes its task from ``start`` ``[x, y, yaw]`` and ``goal``
``[x, y, radius]``, or from the map YAML's keys of those names; an impossible task (the robot off
the map or in a wall, the goal in a wall, the start inside the goal) stops the node at start-up
with one line saying why.

``~/reset`` (``std_srvs/Trigger``) starts a new episode: a new start pose (fixed or random) and,
in circuit2, a new draw of the bookshelf. After a collision or reaching the goal the robot stays
where it is until the next reset (the goal checker decides about episodes, not the simulator).

``bumper`` (``std_msgs/Bool``, reliable), with every scan: True from the step on which the
simulated body touched an obstacle or came closer than ``collision_range`` on a true range,
until the next reset, as a real base's bumper reports a contact. The goal checker ends the
episode on it, so a crash that the noisy scan does not show is still a collision (the scan
alone would leave the stopped robot to time out, its steps rewarded as if alive).
"""

import math

from builtin_interfaces.msg import Time
from macn_nav.nodes.messages import command_type, twist_of
from macn_nav.nodes.parameters import declare_bool, declare_float, declare_int, declare_text
from macn_nav.nodes.parameters import declare_scan_spec
from macn_nav.nodes.qos import command_qos
from macn_nav.nodes.runner import main_for
from macn_nav.robot import ScarabConfig
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock as ClockMessage
from sensor_msgs.msg import LaserScan
from sim_bridge.episodes import EpisodeBatch
from sim_bridge.randomization import PRESETS
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

SIM_EPOCH_NS = 1_000_000_000
"""Simulated time of the first step (1 s: ROS treats time 0 as "not set")."""


def declare_numbers(node, name, count, description):
    """Declare an optional list of ``count`` numbers; returns floats, or None while unset."""
    value = node.declare_parameter(
        name, None, ParameterDescriptor(description=description, dynamic_typing=True)).value
    if value is None:
        return None
    # Integer and double arrays alike: -p start:=[1, 2, 0] means what it says.
    if isinstance(value, (str, bytes)) or not hasattr(value, '__len__') or len(value) != count \
            or not all(type(item) in (int, float) for item in value):
        raise ValueError(f'parameter {name} must be a list of {count} numbers, got {value!r}')
    return tuple(float(item) for item in value)


class SimBridge(Node):
    """Steps one simulated Scarab per control period and publishes what its sensors see."""

    def __init__(self):
        super().__init__('sim_bridge')
        world = declare_text(self, 'world', 'circuit',
                             'circuit, circuit2, levine_world or map:<path to map yaml>')
        randomization = declare_text(self, 'randomization', 'nominal',
                                     'Dynamics / sensor preset (reality_gap: a stand-in real '
                                     'robot)', tuple(PRESETS))
        random_start = declare_bool(self, 'random_start', False,
                                    'Draw the start pose along the corridor at each reset')
        start = declare_numbers(self, 'start', 3, 'Map worlds: start pose [x, y, yaw] '
                                "(unset: the map YAML's start)")
        goal = declare_numbers(self, 'goal', 3, 'Map worlds: goal disc [x, y, radius] '
                               "(unset: the map YAML's goal)")
        world_options = {key: value for key, value in (('start', start), ('goal', goal))
                         if value is not None}
        self.seed = declare_int(self, 'seed', 0, 0, 2 ** 31 - 1, 'Seed of every random draw')
        self.real_time_factor = declare_float(
            self, 'real_time_factor', 1.0, 0.1, 100.0,
            'Simulated seconds per wall second (needs publish_clock when not 1)')
        self.publish_clock = declare_bool(self, 'publish_clock', False,
                                          'Publish /clock; the other nodes use use_sim_time')
        self.command_timeout = declare_float(
            self, 'command_timeout', 0.5, 0.05, 10.0,
            'Simulated seconds after which an old cmd_vel no longer drives the robot')
        stamped = declare_bool(self, 'cmd_vel_stamped', False,
                               'Take cmd_vel as geometry_msgs/TwistStamped instead of '
                               'geometry_msgs/Twist')
        self.frame_id = declare_text(self, 'laser_frame', 'laser', 'frame_id of the scans')
        self.odom_frame = declare_text(self, 'odom_frame', 'odom', 'frame_id of odom')
        self.base_frame = declare_text(self, 'base_frame', 'base_link', 'child frame of odom')
        if self.real_time_factor != 1.0 and not self.publish_clock:
            raise ValueError('real_time_factor other than 1 needs publish_clock:=true')
        self.robot = ScarabConfig()
        self.spec = declare_scan_spec(self)
        self.batch = EpisodeBatch(world, 1, spec=self.spec, robot=self.robot,
                                  randomization=randomization, random_start=random_start,
                                  max_steps=2 ** 62, world_options=world_options)
        self.batch.rngs[0] = np.random.default_rng(self.seed)

        self.scans = self.create_publisher(LaserScan, 'scan', qos_profile_sensor_data)
        self.odometry = self.create_publisher(Odometry, 'odom', 10)
        self.bumper = self.create_publisher(Bool, 'bumper', 10)
        self.in_contact = False
        self.clock = self.create_publisher(ClockMessage, '/clock', 10) if self.publish_clock \
            else None
        self.create_subscription(command_type(stamped), 'cmd_vel', self.on_command,
                                 command_qos())
        self.create_service(Trigger, '~/reset', self.on_reset)
        self.sim_ns = SIM_EPOCH_NS
        self.command = (0.0, 0.0)
        self.command_ns = None
        self.episode = 0
        self.reset_episode()
        period = self.robot.control_period / self.real_time_factor
        # Wall-clock timer: this node is the clock source, so it must not wait on /clock.
        self.create_timer(period, self.on_step, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f'simulating {world} ({randomization}) at {self.real_time_factor}x real time'
            f'{", publishing /clock" if self.publish_clock else ""}')

    def stamp(self) -> Time:
        """Stamp for outgoing messages: simulated time with /clock, else the system clock."""
        if self.clock is None:
            return self.get_clock().now().to_msg()
        return Time(sec=self.sim_ns // 10 ** 9, nanosec=self.sim_ns % 10 ** 9)

    def on_command(self, message):
        twist = twist_of(message)
        linear, angular = twist.linear.x, twist.angular.z
        if not (math.isfinite(linear) and math.isfinite(angular)):
            self.get_logger().error('ignored a non-finite cmd_vel', throttle_duration_sec=2.0)
            return
        self.command = (linear, angular)
        self.command_ns = self.sim_ns

    def on_reset(self, request, response):
        pose = self.reset_episode()
        response.success = True
        response.message = f'episode {self.episode} from ({pose[0]:.2f}, {pose[1]:.2f}, ' \
                           f'{pose[2]:.2f})'
        return response

    def reset_episode(self):
        _, info = self.batch.reset_one(0)
        self.command, self.command_ns = (0.0, 0.0), None
        self.in_contact = False
        self.episode += 1
        # The reset takes one control period of simulated time: every scan gets its own stamp,
        # which the learner and the open-loop evaluation pair decisions by.
        self.sim_ns += int(round(self.robot.control_period * 1e9))
        self.publish(info['ranges'], info['pose'], (0.0, 0.0))
        return info['pose']

    def on_step(self):
        fresh = (self.command_ns is not None and (self.sim_ns - self.command_ns)
                 <= self.command_timeout * 1e9)
        command = self.command if fresh else (0.0, 0.0)
        self.sim_ns += int(round(self.robot.control_period * 1e9))
        if self.batch.running[0]:
            _, _, _, _, infos = self.batch.step_commands(np.array([command]))
            ranges, pose = infos[0]['ranges'], infos[0]['pose']
            self.in_contact = infos[0]['outcome'] == 'collision'
        else:  # the episode ended in a collision or at the goal: the robot stands still
            ranges, pose, command = self.last_ranges, self.last_pose, (0.0, 0.0)
        self.publish(ranges, pose, command)

    def publish(self, ranges, pose, command):
        self.last_ranges, self.last_pose = ranges, pose
        stamp = self.stamp()
        scan = LaserScan()
        scan.header.stamp, scan.header.frame_id = stamp, self.frame_id
        scan.angle_min = self.spec.angle_min
        scan.angle_increment = self.spec.increment
        scan.angle_max = self.spec.angle_min + (self.spec.beams - 1) * self.spec.increment
        scan.scan_time = self.robot.control_period
        scan.range_min, scan.range_max = self.spec.range_min, self.spec.range_max
        scan.ranges = np.asarray(ranges, dtype=np.float32).tolist()
        self.scans.publish(scan)
        self.bumper.publish(Bool(data=self.in_contact))
        odometry = Odometry()
        odometry.header.stamp, odometry.header.frame_id = stamp, self.odom_frame
        odometry.child_frame_id = self.base_frame
        odometry.pose.pose.position.x, odometry.pose.pose.position.y = float(pose[0]), \
            float(pose[1])
        odometry.pose.pose.orientation.z = math.sin(0.5 * float(pose[2]))
        odometry.pose.pose.orientation.w = math.cos(0.5 * float(pose[2]))
        odometry.twist.twist.linear.x, odometry.twist.twist.angular.z = command
        self.odometry.publish(odometry)
        # The sensors of time t go out before the clock reaches t: a node's timer that fires at
        # t (the policy's control step, the goal checker's) finds them already delivered, and
        # decides on this step's scan rather than the previous one.
        if self.clock is not None:
            self.clock.publish(ClockMessage(clock=stamp))

    def on_shutdown(self):
        """Release the pybullet client."""
        self.batch.close()


main = main_for(SimBridge, 'sim_bridge')


if __name__ == '__main__':
    main()
