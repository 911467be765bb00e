"""The ROS-free core: samples in, attitude, misalignment and DOV out (no rclpy, rosbags or matplotlib)."""
