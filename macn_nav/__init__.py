"""macn_nav: memory-augmented actor-critic navigation from a sparse lidar scan (ROS 2 Jazzy)."""
