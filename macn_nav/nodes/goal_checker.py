"""
``goal_checker``: ends episodes from the robot's pose and scan, like the paper's Vicon check.

The pose (motion capture ``geometry_msgs/PoseStamped`` or ``nav_msgs/Odometry``) is used only to
decide whether the goal region is reached; it never reaches the policy. Each control step (a
timer at ``step_rate`` on ROS time, so sim time under ``use_sim_time``) it checks, in this
order: collision (nearest scan reading below ``collision_range``, or a contact on
``bumper_topic``), goal
(:func:`macn_nav.goal.goal_reached`), timeout (``max_steps`` steps), and publishes an
:class:`~macn_nav.events.EpisodeEvent` on ``macn/episode``. The goal region comes from the
``goal.*`` parameters, or from a world's task (:func:`macn_nav.tasks.world_goal`: a built-in
world, or a map YAML's ``goal`` key) without the simulator.

A new episode starts when ``~/start_episode`` (``std_srvs/Trigger``) is called, by an operator
after placing the robot, or by itself when ``auto_start`` is set: then, ``reset_pause``
seconds of ROS time after the end (the time a person takes to carry a robot back; a learner
publishes the weights it learned from the episode meanwhile), it waits for a publisher on
``driver_topic`` and calls ``reset_service`` (the simulator's reset) when one is named.

Each end counts only on evidence of this episode: a collision once a scan has read clear
(nearest reading at least ``collision_range``) since the start, a contact once the bumper
(``std_msgs/Bool``, True while the body touches something; ``sim_bridge`` publishes the
simulator's contact) has read False since the start, the goal once a pose outside the goal
region has come since the start. A topic's messages arrive in order, so the previous episode's
last scans, poses and contacts, still in flight when the reset answers, cannot end the new
episode: its first clear reading comes after them. A robot without a bumper never publishes
one, and the scan alone decides.
"""

import math

from geometry_msgs.msg import PoseStamped
from macn_nav.events import EPISODE_TOPIC, EpisodeEvent
from macn_nav.goal import CircleRegion, goal_reached, RectRegion, validate_region
from macn_nav.nodes.parameters import declare_bool, declare_float, declare_int, declare_text
from macn_nav.nodes.parameters import reject_non_finite
from macn_nav.nodes.qos import latched_qos
from macn_nav.nodes.runner import main_for
from macn_nav.robot import ScarabConfig
from macn_nav.scan import classify_readings
from macn_nav.tasks import world_goal
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

POSE_SOURCES = ('odometry', 'pose')


def yaw_of(quaternion) -> float:
    """Heading (rotation about z) of a ``geometry_msgs/Quaternion``."""
    return math.atan2(2.0 * (quaternion.w * quaternion.z + quaternion.x * quaternion.y),
                      1.0 - 2.0 * (quaternion.y ** 2 + quaternion.z ** 2))


def nearest_obstacle(ranges, range_min, range_max) -> float:
    """Shortest trustworthy reading of a scan in metres (``-inf`` -> 0, none -> ``inf``)."""
    values = np.asarray(ranges, dtype=np.float64)
    trusted = values[classify_readings(values, range_min, range_max).valid]
    if np.any(values == -np.inf):
        return 0.0
    return float(trusted.min()) if trusted.size else math.inf


class GoalChecker(Node):
    """Publishes episode start / goal / collision / timeout events."""

    def __init__(self):
        super().__init__('goal_checker')
        self.pose_source = declare_text(self, 'pose_source', 'odometry',
                                        'Where the pose comes from', POSE_SOURCES)
        self.region = self._declare_region()
        self.collision_range = declare_float(
            self, 'collision_range', ScarabConfig().collision_range, 0.0, 2.0,
            'Nearest scan reading in metres that counts as a collision (0 disables)')
        bumper_topic = declare_text(self, 'bumper_topic', 'bumper',
                                    'std_msgs/Bool contact sensor: True ends the episode in a '
                                    'collision whatever the scan shows; empty: none')
        self.max_steps = declare_int(self, 'max_steps', 500, 1, 1000000,
                                     'Control steps before an episode times out (paper: 500)')
        step_rate = declare_float(self, 'step_rate', 10.0, 1.0, 100.0,
                                  'Control steps per second of ROS time (paper: 10 Hz)')
        self.auto_start = declare_bool(self, 'auto_start', False,
                                       'Start an episode at launch and after every end (sim)')
        self.reset_pause = declare_float(self, 'reset_pause', 0.0, 0.0, 3600.0,
                                         'Seconds of ROS time from an end to the next '
                                         'automatic start (carrying the robot back)')
        self.reset_service = declare_text(self, 'reset_service', '',
                                          'std_srvs/Trigger called before each automatic '
                                          'start; empty: none')
        self.driver_topic = declare_text(self, 'driver_topic', 'cmd_vel',
                                         'Automatic starts wait until this topic has a '
                                         'publisher (the policy), so no episode clock runs '
                                         'while it loads; empty: do not wait')
        self.add_on_set_parameters_callback(reject_non_finite)

        self.events = self.create_publisher(String, EPISODE_TOPIC, latched_qos())
        if self.pose_source == 'odometry':
            self.create_subscription(Odometry, 'odom', self.on_odometry, 10)
        else:
            self.create_subscription(PoseStamped, 'pose', self.on_pose, 10)
        self.create_subscription(PoseStamped, 'goal_pose', self.on_goal_pose, 10)
        self.create_subscription(LaserScan, 'scan', self.on_scan, qos_profile_sensor_data)
        if bumper_topic:
            self.create_subscription(Bool, bumper_topic, self.on_bumper, 10)
        self.create_service(Trigger, '~/start_episode', self.on_start_request)
        self.reset_client = (self.create_client(Trigger, self.reset_service)
                             if self.reset_service else None)
        self.create_timer(1.0 / step_rate, self.on_step)

        self.pose = None
        self.obstacle = math.inf
        self.forget_evidence()
        self.episode = 0
        self.steps = 0
        self.running = False
        self.starting = False
        if self.auto_start:
            self.begin_start()
        self.get_logger().info(f'goal checker ready: goal {self.region}, pose from '
                               f'{self.pose_source}, timeout {self.max_steps} steps')

    def _declare_region(self):
        world = declare_text(self, 'world', '', 'Take the goal region of this world '
                             '(circuit, circuit2, levine_world, or map:<yaml> with a goal key); '
                             'empty: goal.* parameters')
        kind = declare_text(self, 'goal.type', 'circle',
                            'Goal region shape: circle (goal.x, goal.y, goal.radius) or rect '
                            '(goal.x_min, goal.y_min, goal.x_max, goal.y_max)',
                            ('circle', 'rect'))
        if world:
            return world_goal(world)
        if kind == 'circle':
            return validate_region(CircleRegion(
                declare_float(self, 'goal.x', 0.0, -1e4, 1e4, 'Goal centre x in metres'),
                declare_float(self, 'goal.y', 0.0, -1e4, 1e4, 'Goal centre y in metres'),
                declare_float(self, 'goal.radius', 0.5, 0.01, 100.0, 'Goal radius in metres')))
        return validate_region(RectRegion(*(
                declare_float(self, f'goal.{name}', default, -1e4, 1e4,
                              f'Goal rectangle {name} in metres')
                for name, default in (('x_min', -0.5), ('y_min', -0.5), ('x_max', 0.5),
                                      ('y_max', 0.5)))))

    def on_odometry(self, odometry):
        pose = odometry.pose.pose
        self._set_pose(pose.position.x, pose.position.y, yaw_of(pose.orientation))

    def on_pose(self, stamped):
        pose = stamped.pose
        self._set_pose(pose.position.x, pose.position.y, yaw_of(pose.orientation))

    def _set_pose(self, x, y, yaw):
        if all(math.isfinite(value) for value in (x, y, yaw)):
            self.pose = (x, y, yaw)
            self.away_seen = self.away_seen or not goal_reached(self.pose, self.region)
        else:
            self.get_logger().warn('ignored a non-finite pose', throttle_duration_sec=5.0)

    def on_goal_pose(self, stamped):
        position = stamped.pose.position
        radius = self.region.radius if isinstance(self.region, CircleRegion) else 0.5
        try:
            self.region = validate_region(CircleRegion(position.x, position.y, radius))
        except ValueError as error:
            self.get_logger().error(f'refused goal pose: {error}')
            return
        self.get_logger().info(f'new goal region {self.region}')

    def on_scan(self, scan):
        self.obstacle = nearest_obstacle(scan.ranges, scan.range_min, scan.range_max)
        self.scan_clear_seen = self.scan_clear_seen or self.obstacle >= self.collision_range

    def on_bumper(self, message):
        self.bumper_clear_seen = self.bumper_clear_seen or not message.data
        self.contact = bool(message.data) and self.bumper_clear_seen

    def on_start_request(self, request, response):
        if self.starting:
            response.success, response.message = False, 'a start is already in progress'
            return response
        self.start_episode()
        response.success, response.message = True, f'episode {self.episode} started'
        return response

    def begin_start(self):
        """Wait for the driver, reset the world (when a reset service is named), then start."""
        if self.driver_topic and self.count_publishers(self.driver_topic) == 0:
            self.get_logger().info(f'waiting for a publisher on {self.driver_topic}', once=True)
            self.create_timer_once(0.5, self.begin_start)
            return
        if self.reset_client is None:
            self.start_episode()
            return
        self.starting = True
        if not self.reset_client.wait_for_service(timeout_sec=0.0):
            self.get_logger().info(f'waiting for {self.reset_service}', once=True)
            self.create_timer_once(0.5, self.begin_start)
            return
        self.reset_client.call_async(Trigger.Request()).add_done_callback(self._after_reset)

    def create_timer_once(self, seconds, callback):
        """Call ``callback`` once after ``seconds`` of ROS time."""
        timer = None

        def fire():
            self.destroy_timer(timer)
            callback()
        timer = self.create_timer(seconds, fire)

    def _after_reset(self, future):
        result = future.result()
        if result is None or not result.success:
            self.get_logger().error(f'{self.reset_service} failed: '
                                    f'{getattr(result, "message", "no answer")}; retrying')
            self.create_timer_once(1.0, self.begin_start)
            return
        self.pose = None
        self.start_episode()

    def start_episode(self):
        self.starting = False
        self.forget_evidence()
        self.episode += 1
        self.steps = 0
        self.running = True
        self.publish('start')

    def forget_evidence(self):
        """At a start: no scan, contact or pose seen yet counts for the new episode's end."""
        self.contact = False
        self.scan_clear_seen = self.bumper_clear_seen = self.away_seen = False

    def on_step(self):
        if not self.running:
            return
        self.steps += 1
        if self.contact:
            self.end('collision', 'contact')
        elif (self.collision_range > 0.0 and self.scan_clear_seen
              and self.obstacle < self.collision_range):
            self.end('collision', f'nearest reading {self.obstacle:.3f} m')
        elif self.away_seen and goal_reached(self.pose, self.region):
            self.end('goal')
        elif self.steps >= self.max_steps:
            self.end('timeout')

    def end(self, event, cause=''):
        self.running = False
        self.publish(event, cause)
        if self.auto_start and self.reset_pause > 0.0:
            self.create_timer_once(self.reset_pause, self.begin_start)
        elif self.auto_start:
            self.begin_start()

    def publish(self, event, cause=''):
        now = self.get_clock().now().seconds_nanoseconds()
        payload = EpisodeEvent(event=event, episode=self.episode, steps=self.steps,
                               stamp=(int(now[0]), int(now[1])), pose=self.pose)
        self.events.publish(String(data=payload.to_json()))
        because = f' ({cause})' if cause else ''
        self.get_logger().info(f'episode {self.episode}: {event} after {self.steps} steps'
                               f'{because}')


main = main_for(GoalChecker)


if __name__ == '__main__':
    main()
