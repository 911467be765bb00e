"""alignment_node under CPU load: a bag played at 8x real time from another process (``dov-align play``)
while two busy processes compete for both cores. The node's final DOV must equal ``dov-align replay`` of
the same bag to 1e-6", or the result be invalid with /diagnostics ERROR and its reasons (never a
different number reported as valid). Not timed: only the outcome is asserted."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

rclpy = pytest.importorskip("rclpy")

from dov_align_ros.core.units import ARCSEC  # noqa: E402
from dov_align_ros.offline.writer import write_simulation  # noqa: E402
from harness import (  # noqa: E402
    NodeProcess,
    RosSession,
    alignment_status,
    module_command,
    pick_domain,
    ros_env,
    wait_until,
)
from support import SRC, run_cli, short_sim_dict  # noqa: E402

pytestmark = pytest.mark.ros
DOMAIN = pick_domain("test_node_load")
ALIGN = {"coarse_s": 30.0, "fine_s": 60.0, "reuse_s": 20.0}




@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    from imu_sim_ros.config import load_sim_config
    from imu_sim_ros.simulator import Simulator

    tmp = tmp_path_factory.mktemp("node_load")
    sim = Simulator(load_sim_config(short_sim_dict(duration_s=75.0, rest_s=5.0, move_deg=840.0,
                                                   move_s=70.0)), seed=3)
    write_simulation(sim, tmp / "bag", "mcap", progress=False)
    params = tmp / "params.yaml"
    params.write_text("/**:\n  ros__parameters:\n" + "".join(f"    {k}: {v}\n" for k, v in ALIGN.items()))
    js = tmp / "replay.json"
    proc = run_cli("replay", tmp / "bag", "--params-file", params, "--json", js)
    assert proc.returncode in (0, 3), proc.stderr
    return tmp, json.loads(js.read_text())


@pytest.fixture
def busy():
    """Two processes spinning on both cores for the duration of the test."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    yield
    for p in procs:
        p.kill()
        p.wait()


def test_node_under_load_equals_replay_or_is_invalid(bag, busy):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    tmp, want = bag
    s = RosSession(DOMAIN, "test_node_load")
    diags = s.collect(DiagnosticArray, "/diagnostics", QoSProfile(depth=50))
    args = ["--params-file", str(tmp / "params.yaml")]
    node = NodeProcess(module_command("dov_align_ros.ros.alignment_node:main", args), ros_env(DOMAIN),
                       tmp / "alignment_node.log", "alignment_node")
    play = None
    try:
        assert wait_until(lambda: alignment_status(diags) is not None, 60.0), node.output()
        play = subprocess.run(
            [sys.executable, "-m", "dov_align_ros.offline.cli", "play", str(tmp / "bag"), "--rate", "8",
             "--wait-for-subscribers", "30"],
            env=ros_env(DOMAIN, {"PYTHONPATH": str(SRC)}), capture_output=True, text=True, timeout=600)
        assert play.returncode == 0, play.stderr
        done = wait_until(lambda: (alignment_status(diags) or (0, "", {}))[2].get("phase") == "done", 120.0)
        assert done, f"{alignment_status(diags)}\n{node.output()}"
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        dov = s.collect(Vector3Stamped, "alignment/dov", latched)
        assert wait_until(lambda: bool(dov), 20.0), node.output()
        n = len(diags)
        assert wait_until(lambda: len(diags) > n, 10.0)
        level, message, values = alignment_status(diags)
        vec = dov[-1].vector
    finally:
        node.stop()
        s.close()
    if values["valid"] == "true":
        assert want["valid"], (message, want["invalid_reasons"])
        assert values["DOV estimator"] == want["dov"]["estimator"]
        assert abs(vec.x / ARCSEC - want["dov"]["eta_arcsec"]) < 1e-6, (vec.x / ARCSEC, want["dov"])
        assert abs(vec.y / ARCSEC - want["dov"]["xi_arcsec"]) < 1e-6, (vec.y / ARCSEC, want["dov"])
        assert int(values["samples used"]) == want["samples"]["used"]
    else:
        # under load some messages may be lost: then the node must say so, never publish a number
        assert level == 2 and "INVALID" in message, message
        assert math.isnan(vec.x) and math.isnan(vec.y)
