"""ROS 2 nodes of gait_support (the only modules that import rclpy)."""
