"""The simulator on ROS 2: ``imu_sim_node`` (:mod:`.sim_node`) and the process plumbing it shares with the
alignment node (:mod:`.runtime`). Only these modules of ``imu_sim_ros`` import rclpy or ROS messages; the
physics (the modules one level up) imports neither, and nothing here imports ``dov_align_ros``."""
