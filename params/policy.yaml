# policy_node (and managed_policy_node): drives the robot from its lidar with a MACN checkpoint
# (see README).
policy_node:
  ros__parameters:
    checkpoint: ''            # '' = the shipped circuit weights
    control_rate: 10.0        # Hz, [1, 50]
    control_mode: timer       # 'timer' (fixed rate) or 'scan' (decide on each scan)
    watchdog_timeout: 0.3     # s without a valid scan before stopping, [0.05, 5]
    forward_speed: 0.2        # m/s, [0, 2]
    angular_rates: [-1.0, -0.5, 0.0, 0.5, 1.0]   # rad/s, one per action of the checkpoint
    cmd_vel_stamped: false    # publish geometry_msgs/TwistStamped (diff_drive_controller) not Twist
    cmd_vel_frame_id: base_link   # header.frame_id of a stamped cmd_vel
    cmd_vel_stamp: scan       # stamp of a stamped cmd_vel: 'scan' (its scan's) or 'now'
    scan.beams: 100           # must equal the checkpoint's
    scan.fov: 4.18879         # rad (240 deg)
    scan.range_min: 0.02      # m
    scan.range_max: 5.6       # m
    scan.max_invalid_share: 0.5   # invalid (NaN, negative) share in view that refuses a scan, [0, 1]
    scan.max_too_close_share: 0.5   # too-close (< range_min, -inf) share that refuses it, [0, 1]
    greedy: false             # most likely action instead of sampling
    seed: 0
