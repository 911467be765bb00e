"""launch_testing check of demo.launch.py, run by ``launch_test`` (test_launch_testing.py drives it).

Includes the installed ``demo.launch.py`` with the simulator config and alignment parameters given as
launch arguments (``config:=... params_file:=...``), waits for the alignment node's final line (DOV of
both estimators) and the monitor's table, then lets launch_testing shut the launch down (SIGINT) and
checks that every process exited with status 0.
"""

import os
import re
import unittest
from pathlib import Path

import launch_testing
import launch_testing.actions
import launch_testing.asserts
from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource

DONE_TIMEOUT_S = float(os.environ.get("DOV_DEMO_CHECK_TIMEOUT_S", "240"))


def generate_test_description():
    demo = Path(get_package_share_directory("dov_align_ros")) / "launch" / "demo.launch.py"
    include = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(str(demo)),
        launch_arguments={"speed": "8", "config": os.environ["DOV_DEMO_SIM_CONFIG"],
                          "params_file": os.environ["DOV_DEMO_PARAMS_FILE"]}.items())
    return LaunchDescription([include, launch_testing.actions.ReadyToTest()])


class TestDemoRuns(unittest.TestCase):
    def test_alignment_reaches_done_with_a_dov(self, proc_output):
        proc_output.assertWaitFor(re.compile(r"done: .*DOV\[lsq\] eta"), timeout=DONE_TIMEOUT_S,
                                  stream="stderr", strict_proc_matching=False)

    def test_monitor_prints_the_dov_beside_the_truth(self, proc_output):
        proc_output.assertWaitFor("deflection of the vertical, arcsec", timeout=DONE_TIMEOUT_S,
                                  stream="stdout", strict_proc_matching=False)


@launch_testing.post_shutdown_test()
class TestDemoShutdown(unittest.TestCase):
    def test_every_process_exits_0(self, proc_info):
        launch_testing.asserts.assertExitCodes(proc_info, allowable_exit_codes=[0])
