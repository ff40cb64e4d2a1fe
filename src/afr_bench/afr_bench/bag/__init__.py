"""rosbag2-compatible MCAP recording, replay and recovery for the bench (see bags/README.md).

ROS-free: typestore (types, hashes), writer (BagWriter), reader (read_messages), gaps (StepTracker),
reindex (recovery). rclpy nodes: recorder, player.
"""
