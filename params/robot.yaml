# macn_robot: the policy stack on a real robot from this one file (README "On a real robot").
# macn_robot reads its own section; every node gets this file as --params-file and reads its own
# section, so any parameter of params/policy.yaml, goal_checker.yaml or learner.yaml can be set
# here. Copy it, edit the remaps, the goal region and the checkpoint, run: macn_robot robot.yaml
macn_robot:
  ros__parameters:
    checkpoint: ''             # weights of policy_node (and learner_node); '' = shipped circuit
    managed: false             # true: managed_policy_node, configured + activated by macn_robot
    learner: false             # true: also learner_node (on-robot fine-tuning, its section below)
    record: ''                 # bag directory of macn_bag record; '' = no recording
    log_dir: runs/robot_logs   # each node's log: <log_dir>/<node>.log
    control_cpus: ''           # CPUs of policy_node, a taskset list ('0'); '' = any. Run the
                               # lidar and base drivers there too (taskset -c 0 ros2 launch ...)
    learner_cpus: ''           # CPUs of learner_node ('1'): its updates off the control core
    control_priority: 0        # 1-99: policy_node in SCHED_FIFO at that priority (chrt; needs
                               # CAP_SYS_NICE or an rtprio limit); 0 = the normal class
    remap:                     # topic remaps given to every node (from: to)
      scan: /scan              # the lidar
      cmd_vel: /cmd_vel        # the base (diff_drive_controller: /diff_drive_controller/cmd_vel)
      pose: /vicon/scarab/pose   # motion capture (goal_checker pose_source: pose)
      odom: /odom              # or odometry (goal_checker pose_source: odometry)
policy_node:
  ros__parameters:
    cmd_vel_stamped: false     # true: geometry_msgs/TwistStamped (Jazzy diff_drive_controller, nav2)
    cmd_vel_frame_id: base_link
    watchdog_timeout: 0.3      # s without a valid scan before stopping
    greedy: false
goal_checker:
  ros__parameters:
    pose_source: pose          # 'pose' (PoseStamped, motion capture) or 'odometry'
    goal.type: circle          # the goal region, in the pose source's frame
    goal.x: 0.0
    goal.y: 0.0
    goal.radius: 0.5
    max_steps: 500             # control steps before a timeout
    auto_start: false          # an operator starts each episode: /goal_checker/start_episode
learner_node:
  ros__parameters:
    output_dir: runs/finetune  # learner state, published checkpoints, best.safetensors
    goal_reward: 500.0         # 1000 for circuit2
