"""The alignment node alone, for a robot or a lab where the IMU and turntable streams already exist.

    ros2 launch dov_align_ros alignment.launch.py [params_file:=FILE] [namespace:=NS]
        [use_sim_time:=true|false] [log_level:=debug|info|warn|error]

``params_file`` defaults to the installed ``share/dov_align_ros/config/alignment.yaml`` (the same file
``dov-align replay --params-file`` reads). Under ``namespace:=robot1`` every relative topic moves with
the node: ``/robot1/imu/data_raw`` in, ``/robot1/alignment/dov`` out. ``use_sim_time:=true`` when a
``/clock`` is published (``ros2 bag play --clock``, an accelerated ``imu_sim_node``); the alignment
itself takes its time from ``header.stamp`` either way.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = "dov_align_ros"


def generate_launch_description() -> LaunchDescription:
    share = Path(get_package_share_directory(PACKAGE))
    args = [
        DeclareLaunchArgument("params_file", default_value=str(share / "config" / "alignment.yaml"),
                              description="ROS 2 parameters YAML of alignment_node"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace of the node and of all its relative topics"),
        DeclareLaunchArgument("use_sim_time", default_value="false", choices=["true", "false"],
                              description="follow /clock for the node's own clock"),
        DeclareLaunchArgument("log_level", default_value="info",
                              choices=["debug", "info", "warn", "error", "fatal"],
                              description="logger level of alignment_node"),
    ]
    node = Node(
        package=PACKAGE,
        executable="alignment_node",
        name="alignment_node",
        namespace=LaunchConfiguration("namespace"),
        parameters=[LaunchConfiguration("params_file"),
                    {"use_sim_time": ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)}],
        arguments=["--ros-args", "--log-level", LaunchConfiguration("log_level")],
        output="screen",
        emulate_tty=True,
        # Remapping examples (global remappings reach the node's input companion too, see docs/user-guide.md):
        # remappings=[
        #     ("imu/data_raw", "/vectornav/imu"),            # IMU driver with another topic name
        #     ("turntable/joint_states", "/joint_states"),   # robot_state_publisher's joint states
        #     ("reference/attitude", "/survey/attitude"),    # surveyed base attitude
        #     ("fix", "/gnss/fix"),                          # site from a GNSS receiver
        #     ("alignment/dov", "dov"),                      # shorter output names
        # ],
    )
    return LaunchDescription(args + [node])
