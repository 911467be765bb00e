"""IMU + turntable simulator: exact truth and sensor error models (no ROS imports)."""
