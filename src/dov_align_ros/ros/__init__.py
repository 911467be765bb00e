"""ROS 2 adapters of the alignment: ``alignment_node`` and its helpers (conversions, parameters,
diagnostics), plus the demo monitor. Only these modules import rclpy; the physics lives in the ROS-free
``dov_align_ros`` modules and is driven exactly as ``dov-align replay`` drives it."""
