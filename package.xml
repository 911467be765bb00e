<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dov_align_ros</name>
  <version>0.1.0</version>
  <description>Strapdown INS alignment on a single-axis turntable with deflection-of-the-vertical estimation (Hao et al. 2022), with an IMU/turntable simulator.</description>
  <maintainer email="dev@dov-align.invalid">dov_align_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS: the nodes (ros/), rclpy's parameter and time messages, the ament index (config lookup) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>

  <!-- Python (setup.py install_requires), by rosdep key -->
  <exec_depend>python3-numpy</exec_depend>      <!-- everything -->
  <exec_depend>python3-scipy</exec_depend>      <!-- the simulator's truth rotations -->
  <exec_depend>python3-yaml</exec_depend>       <!-- configs, parameters files -->
  <exec_depend>python3-matplotlib</exec_depend> <!-- the figures of dov-align replay -->
  <exec_depend>python3-tqdm</exec_depend>       <!-- progress bars of dov-align -->
  <exec_depend>python3-rosbags-pip</exec_depend> <!-- bags (dov-align); rosdep installs it with pip -->
  <!-- apsw (setup.py): the SQLite binding rosbags reads sqlite3 bags with, which the reader also uses
       directly; it comes with python3-rosbags-pip (rosbags depends on it) -->
  <!-- optional, only for dov-align survey on a Dask cluster: dask[distributed] (setup.py extra "dask"),
       pip install -c constraints.txt 'dask[distributed]' -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
