"""4G64 mean-value engine model (ROS-free core) and its rclpy plant node: the simulated test bench."""
