# sim_bridge: the pybullet Scarab on the robot's topics.
sim_bridge:
  ros__parameters:
    world: circuit           # circuit, circuit2, levine_world or map:<path to map yaml>
    randomization: nominal   # nominal, reality_gap, domain_randomization, real_scarab
    random_start: false      # draw the start pose along the corridor at each reset
    # start: [1.0, 2.0, 0.0]  # map worlds: start [x, y, yaw] (unset: the map YAML's start key)
    # goal: [3.0, 2.0, 0.4]   # map worlds: goal disc [x, y, radius] (unset: the YAML's goal key)
    seed: 0
    real_time_factor: 1.0    # simulated s per wall s, [0.1, 100]; not 1 needs publish_clock
    publish_clock: false     # publish /clock (other nodes: use_sim_time:=true)
    command_timeout: 0.5     # s of sim time after which an old cmd_vel stops the robot
    cmd_vel_stamped: false   # take cmd_vel as geometry_msgs/TwistStamped instead of Twist
    laser_frame: laser
    odom_frame: odom
    base_frame: base_link
    scan.beams: 100
    scan.fov: 4.18879
    scan.range_min: 0.02
    scan.range_max: 5.6
