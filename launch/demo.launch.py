"""The main job as a launch file: ``imu_sim_node`` (paper Table 1 run) + ``alignment_node``.

    ros2 launch dov_align_ros demo.launch.py [speed:=8] [config:=SIM_YAML] [params_file:=FILE]
        [monitor:=true|false]

The simulator runs ``config`` (default: the installed ``config/sim_table1.yaml``, 360 s) at ``speed``
times real time; its timeline starts once the alignment node listens, and it exits when every sample
is out. The alignment node logs each phase change and, at ``done``, attitude and DOV with their
1-sigma; ``monitor:=true`` (the default) adds the demo monitor, which prints the result beside the
simulated truth; once it has and the simulator has exited, the launch shuts down (every process exits,
status 0), so the command finishes by itself. With ``monitor:=false`` the aligner keeps re-publishing
the final values until Ctrl-C (SIGINT), which stops every process cleanly.
"""

import sys
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, ExecuteProcess, RegisterEventHandler
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = "dov_align_ros"


def generate_launch_description() -> LaunchDescription:
    share = Path(get_package_share_directory(PACKAGE))
    speed, config = LaunchConfiguration("speed"), LaunchConfiguration("config")
    args = [
        DeclareLaunchArgument("speed", default_value="8.0",
                              description="simulated seconds per wall-clock second (0.1-100)"),
        DeclareLaunchArgument("config", default_value=str(share / "config" / "sim_table1.yaml"),
                              description="simulator YAML (schema of config/sim_table1.yaml)"),
        DeclareLaunchArgument("params_file", default_value=str(share / "config" / "alignment.yaml"),
                              description="ROS 2 parameters YAML of alignment_node"),
        DeclareLaunchArgument("monitor", default_value="true", choices=["true", "false"],
                              description="print the result beside the simulated truth"),
    ]
    aligner = Node(
        package=PACKAGE, executable="alignment_node", name="alignment_node",
        parameters=[LaunchConfiguration("params_file")], output="screen", emulate_tty=True)
    simulator = Node(
        package=PACKAGE, executable="imu_sim_node", name="imu_sim_node",
        parameters=[{"config_file": config,
                     "speed_factor": ParameterValue(speed, value_type=float),
                     "exit_when_done": True, "wait_for_subscribers": 1}],
        output="screen", emulate_tty=True)
    monitor = ExecuteProcess(  # the venv's (or the system's) interpreter that runs the launch
        cmd=[sys.executable, "-m", "dov_align_ros.ros.monitor", "--sim-config", config],
        name="monitor", output="screen", condition=IfCondition(LaunchConfiguration("monitor")))
    over: set[str] = set()  # the demo is over once the simulator has exited and the monitor has printed

    def exited(name: str):
        def on_exit(event, context):
            over.add(name)
            if over == {"monitor", "simulator"}:
                return [EmitEvent(event=Shutdown(reason="the monitor printed the result"))]
            return []
        return on_exit
    done = [RegisterEventHandler(OnProcessExit(target_action=action, on_exit=exited(name)),
                                 condition=IfCondition(LaunchConfiguration("monitor")))
            for name, action in (("monitor", monitor), ("simulator", simulator))]
    return LaunchDescription(args + [monitor, aligner, simulator, *done])
