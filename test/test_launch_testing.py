"""demo.launch.py under launch_testing: ``launch_test test/launch_checks/demo_launch_check.py``.

launch_testing's own pytest plugins do not load under pytest 9 (pyproject.toml disables them), so its
runner, ``launch_test``, runs the check in a subprocess: active tests wait for the DOV lines, the
post-shutdown test checks every exit code (0 after launch_testing's SIGINT).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from harness import pick_domain, ros_env
from support import short_sim_dict

pytestmark = pytest.mark.ros
HERE = Path(__file__).resolve().parent


def test_demo_launch_under_launch_testing(ros2_cli, tmp_path):
    launch_test = Path(sys.prefix) / "bin" / "launch_test"
    if not launch_test.is_file():
        pytest.skip(f"{launch_test} is missing (launch_testing comes with ../shared/ros2cli)")
    sim, params = tmp_path / "sim.yaml", tmp_path / "params.yaml"
    sim.write_text(yaml.safe_dump(short_sim_dict(duration_s=60.0, rest_s=5.0, move_deg=660.0, move_s=55.0)))
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"coarse_s": 20.0, "fine_s": 20.0,
                                                                  "reuse_s": 10.0}}}))
    env = ros_env(pick_domain("test_launch_testing"),
                  {"DOV_DEMO_SIM_CONFIG": str(sim), "DOV_DEMO_PARAMS_FILE": str(params),
                   "RCUTILS_COLORIZED_OUTPUT": "0",
                   "PATH": f"{Path(sys.prefix) / 'bin'}{os.pathsep}{os.environ['PATH']}"})
    r = subprocess.run([str(launch_test), str(HERE / "launch_checks" / "demo_launch_check.py")],
                       capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-5000:]
    ran = [line for line in out.splitlines() if line.startswith("Ran ")]
    assert ran and all(not line.startswith("Ran 0 ") for line in ran), out[-3000:]
    assert "FAILED" not in out, out[-3000:]
