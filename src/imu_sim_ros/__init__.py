"""IMU + turntable simulator: exact truth and sensor error models (no ROS imports); its ROS node is the
subpackage :mod:`imu_sim_ros.ros` (``imu_sim_node``)."""
