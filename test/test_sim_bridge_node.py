"""``sim_bridge`` and ``goal_checker`` over real DDS: sensors, motion, episodes."""

import math
import sys

from geometry_msgs.msg import PoseStamped, Twist
from macn_nav.events import EPISODE_TOPIC, EpisodeEvent
from macn_nav.nodes.qos import latched_qos
from macn_nav.scan import ScanSpec
from nav_msgs.msg import Odometry
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from ros_harness import start_episode  # noqa: I100 - test helper modules
from test_sim_maps import write_room_map

SIM = [sys.executable, '-m', 'sim_bridge.node', '--ros-args', '-p', 'publish_clock:=true',
       '-p', 'real_time_factor:=5.0']
CHECKER = [sys.executable, '-m', 'macn_nav.nodes.goal_checker', '--ros-args']


def latched_events(ros_node):
    events = []
    ros_node.node.create_subscription(
        String, EPISODE_TOPIC, lambda m: events.append(EpisodeEvent.from_json(m.data)),
        latched_qos())
    return events


def stamp_seconds(stamp):
    return stamp[0] + stamp[1] * 1e-9


def test_scans_follow_the_spec_and_the_robot_moves_on_cmd_vel(launch, ros_node):
    launch(SIM, name='sim_bridge', ready_line='simulating circuit')
    scans, odoms = [], []
    ros_node.node.create_subscription(LaserScan, 'scan', scans.append, qos_profile_sensor_data)
    ros_node.node.create_subscription(Odometry, 'odom', odoms.append, 10)
    assert ros_node.spin_until(lambda: len(odoms) >= 3, timeout=20.0)
    spec = ScanSpec()
    scan = scans[-1]
    assert len(scan.ranges) == spec.beams
    assert math.isclose(scan.angle_min, spec.angle_min, rel_tol=1e-6)
    assert math.isclose(scan.angle_increment, spec.increment, rel_tol=1e-6)
    start = odoms[-1].pose.pose.position
    commands = ros_node.node.create_publisher(Twist, 'cmd_vel', 1)
    forward = Twist()
    forward.linear.x = 0.2
    # Under load discovery can take longer than any fixed number of odometry messages:
    # wait for the sim's subscription to match, then until the robot has moved.
    assert ros_node.spin_until(lambda: commands.get_subscription_count() >= 1, timeout=20.0)

    def driven():
        commands.publish(forward)
        moved = odoms[-1].pose.pose.position
        return math.hypot(moved.x - start.x, moved.y - start.y) > 0.05
    assert ros_node.spin_until(driven, timeout=20.0)
    # No new command: the base's own timeout (0.5 s of sim time, however slow the sim runs
    # under load) stops the robot, and it stays where it stopped.
    assert ros_node.spin_until(lambda: odoms[-1].twist.twist.linear.x == 0.0, timeout=20.0)
    still = odoms[-1].pose.pose.position
    ros_node.spin_for(0.5)
    assert (odoms[-1].pose.pose.position.x, odoms[-1].pose.pose.position.y) == (still.x, still.y)


def test_collision_ends_the_episode_and_auto_start_resets_the_world(launch, ros_node):
    launch(SIM, name='sim_bridge', ready_line='simulating circuit')
    launch(CHECKER + ['-p', 'use_sim_time:=true', '-p', 'world:=circuit', '-p',
                      'auto_start:=true', '-p', 'reset_service:=/sim_bridge/reset',
                      '-p', 'reset_pause:=1.5'],
           name='goal_checker', ready_line='goal checker ready')
    events = latched_events(ros_node)
    bumper = []
    ros_node.node.create_subscription(Bool, 'bumper', lambda m: bumper.append(m.data), 10)
    commands = ros_node.node.create_publisher(Twist, 'cmd_vel', 1)
    ram = Twist()
    ram.linear.x = 0.5
    ram.angular.z = 1.0  # circle into the corridor wall

    def collided():
        commands.publish(ram)
        return any(event.event == 'collision' for event in events)
    assert ros_node.spin_until(collided, timeout=40.0), [e.event for e in events]
    collision = next(e for e in events if e.event == 'collision')
    assert collision.steps > 0 and collision.pose is not None

    def restarted():
        return any(e.event == 'start' and e.episode == collision.episode + 1 for e in events)
    assert ros_node.spin_until(restarted, timeout=20.0), [e.event for e in events]
    # The next start waits reset_pause seconds of sim time (the stamps are sim time).
    restart = next(e for e in events if e.event == 'start' and e.episode == collision.episode + 1)
    assert stamp_seconds(restart.stamp) - stamp_seconds(collision.stamp) >= 1.5
    # The simulator's contact went out on the bumper, and the reset cleared it.
    assert ros_node.spin_until(lambda: True in bumper and bumper[-1] is False, timeout=20.0)
    assert bumper.index(True) > bumper.index(False)


def test_ends_count_only_on_evidence_from_after_the_start(launch, ros_node):
    """A contact once the bumper read clear, the goal once a pose outside it came, per episode."""
    checker = launch(CHECKER + ['-p', 'pose_source:=pose', '-p', 'collision_range:=0.0',
                                '-p', 'max_steps:=100000', '-p', 'goal.x:=0.0', '-p',
                                'goal.y:=0.0', '-p', 'goal.radius:=0.5'],
                     name='goal_checker', ready_line='goal checker ready')
    events = latched_events(ros_node)
    start = ros_node.node.create_client(Trigger, '/goal_checker/start_episode')
    assert start.wait_for_service(timeout_sec=10.0)
    bumper = ros_node.node.create_publisher(Bool, 'bumper', 10)
    assert ros_node.spin_until(lambda: bumper.get_subscription_count() >= 1, timeout=20.0)
    assert start_episode(ros_node, start, events)
    # A contact left over from before the start (never read clear since): not this episode's.
    stale = 0

    def sent_stale():
        nonlocal stale
        bumper.publish(Bool(data=True))
        stale += 1
        return stale >= 20
    assert ros_node.spin_until(sent_stale, timeout=20.0)
    ros_node.spin_for(0.5)  # several control steps at 10 Hz with the stale contact held
    assert [e.event for e in events] == ['start'], checker.log()
    bumper.publish(Bool(data=False))

    def crashed():
        bumper.publish(Bool(data=True))
        return any(e.event == 'collision' for e in events)
    assert ros_node.spin_until(crashed, timeout=20.0), checker.log()
    assert [e.event for e in events] == ['start', 'collision']
    checker.wait_for_line(r'episode 1: collision after \d+ steps \(contact\)')

    # The previous episode's pose in the goal, arriving after the start: not this episode's.
    poses = ros_node.node.create_publisher(PoseStamped, 'pose', 10)
    assert ros_node.spin_until(lambda: poses.get_subscription_count() >= 1, timeout=20.0)

    def publish_pose(x):
        pose = PoseStamped()
        pose.pose.position.x, pose.pose.orientation.w = x, 1.0
        poses.publish(pose)
    assert start_episode(ros_node, start, events)
    for _ in range(20):
        publish_pose(0.0)
        ros_node.spin_for(0.025)
    assert [e.event for e in events] == ['start', 'collision', 'start'], checker.log()
    publish_pose(3.0)

    def arrived():
        publish_pose(0.0)
        return any(e.event == 'goal' for e in events)
    assert ros_node.spin_until(arrived, timeout=20.0), checker.log()


def test_goal_and_timeout_from_motion_capture_poses(launch, ros_node):
    checker = launch(CHECKER + ['-p', 'pose_source:=pose', '-p', 'goal.x:=2.0', '-p',
                                'goal.y:=1.0', '-p', 'goal.radius:=0.3', '-p', 'max_steps:=20',
                                '-p', 'step_rate:=20.0', '-p', 'collision_range:=0.0'],
                     name='goal_checker', ready_line='goal checker ready')
    events = latched_events(ros_node)
    start = ros_node.node.create_client(Trigger, '/goal_checker/start_episode')
    assert start.wait_for_service(timeout_sec=10.0)
    poses = ros_node.node.create_publisher(PoseStamped, 'pose', 10)

    def publish_pose(x, y):
        pose = PoseStamped()
        pose.pose.position.x, pose.pose.position.y = x, y
        pose.pose.orientation.w = 1.0
        poses.publish(pose)

    def run_episode(x, y, outcome):
        assert start_episode(ros_node, start, events)
        publish_pose(0.0, 0.0)  # the robot placed at the start, outside the goal

        def ended():
            publish_pose(x, y)
            return any(e.event == outcome for e in events)
        assert ros_node.spin_until(ended, timeout=20.0), checker.log()
        return next(e for e in events if e.event == outcome)

    timeout = run_episode(0.0, 0.0, 'timeout')
    assert timeout.steps == 20
    goal = run_episode(2.1, 0.9, 'goal')
    assert goal.pose[:2] == (2.1, 0.9) and goal.episode == timeout.episode + 1


def test_a_map_world_starts_at_its_start_and_an_impossible_task_stops_the_node(
        launch, ros_node, tmp_path):
    room = f'map:{write_room_map(tmp_path)}'
    goal = ['-p', 'goal:=[3.3, 1.0, 0.3]']
    refused = launch(SIM + ['-p', f'world:={room}', '-p', 'start:=[2.1, 1.0, 0.0]', *goal],
                     name='refused')
    refused.wait_for_line('cannot start', timeout=60.0)
    assert refused.process.wait(timeout=30.0) == 2
    assert 'Traceback' not in refused.log()
    fatal = [line for line in refused.log().splitlines() if 'FATAL' in line]
    assert len(fatal) == 1 and 'occupied map cell' in fatal[0], refused.log()
    # Integers are numbers too: [1, 1, 0] is the pose (1.0, 1.0, 0.0).
    launch(SIM + ['-p', f'world:={room}', '-p', 'start:=[1, 1, 0]', *goal], name='sim_bridge',
           ready_line=f'simulating {room}')
    odoms = []
    ros_node.node.create_subscription(Odometry, 'odom', odoms.append, 10)
    assert ros_node.spin_until(lambda: odoms, timeout=20.0)
    position = odoms[0].pose.pose.position
    assert (position.x, position.y) == (1.0, 1.0)
