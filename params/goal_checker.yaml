# goal_checker: ends episodes from the motion-capture (or odometry) pose and the scan.
goal_checker:
  ros__parameters:
    pose_source: pose        # 'pose' (geometry_msgs/PoseStamped, motion capture) or 'odometry'
    world: ''                # circuit, circuit2, levine_world, map:<yaml>: its goal; '': goal.*
    goal.type: circle        # 'circle' (goal.x, goal.y, goal.radius) or 'rect' (goal.x_min ...)
    goal.x: 0.0              # m, [-1e4, 1e4]
    goal.y: 0.0              # m, [-1e4, 1e4]
    goal.radius: 0.5         # m, [0.01, 100]
    collision_range: 0.18    # m, nearest reading that counts as a collision, [0, 2]; 0: off
    bumper_topic: bumper     # std_msgs/Bool contact sensor, True: a collision; '': none
    max_steps: 500           # control steps before a timeout (paper: 500), [1, 1e6]
    step_rate: 10.0          # Hz of ROS time, [1, 100]
    auto_start: false        # true in simulation: start, and restart after every end
    reset_pause: 0.0         # s of ROS time from an end to the next automatic start, [0, 3600]
    reset_service: ''        # std_srvs/Trigger called before an automatic start
    driver_topic: cmd_vel    # automatic starts wait for a publisher here (the policy); '': no wait
