"""pybullet Scarab simulator on the robot's topics (ROS-free core; the bridge node is separate)."""
