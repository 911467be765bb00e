"""scripts/demo.sh, the README's main-job command, runs end to end and exits 0 (within 5 minutes).

Runs inside the already bootstrapped environment (``DOV_ALIGN_ENV_READY=1``: scripts/test.sh has
installed the package), on a private domain with LOCALHOST discovery, and with this source tree first
on PYTHONPATH so that the executables run the code under test.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from harness import pick_domain, ros_env  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]
REPO = Path(__file__).resolve().parents[1]
DOMAIN = pick_domain("test_node_demo")


def test_demo_runs_and_exits_0(tmp_path):
    from importlib.metadata import PackageNotFoundError, distribution

    try:
        distribution("dov_align_ros")
    except PackageNotFoundError:
        pytest.skip("dov_align_ros is not installed in this venv (scripts/test.sh installs it)")
    ready_before = os.environ.get("DOV_ALIGN_ENV_READY")
    env = ros_env(DOMAIN, {"DOV_ALIGN_ENV_READY": "1", "DEMO_LOG_DIR": str(tmp_path / "logs"),
                           "DOV_ALIGN_VENV": sys.prefix})
    r = subprocess.run(["bash", str(REPO / "scripts" / "demo.sh")], env=env, capture_output=True,
                       text=True, timeout=300)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-6000:]
    assert "discovery LOCALHOST" in out
    for phase in ("coarse -> fine", "fine -> done"):
        assert phase in out, out[-4000:]
    assert re.search(r"eta\s+lsq", out) and re.search(r"xi\s+kalman", out), out[-3000:]
    assert "every DOV estimate within" in out
    logs = {p.name: p.read_text() for p in (tmp_path / "logs").glob("*.log")}
    assert "done:" in logs.get("alignment_node.log", ""), logs
    assert "Traceback" not in "".join(logs.values()), logs
    assert os.environ.get("DOV_ALIGN_ENV_READY") == ready_before  # the test did not leak its settings
