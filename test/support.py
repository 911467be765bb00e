"""Helpers shared by the test modules: paths, running ``dov-align`` in a subprocess, short scenarios."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import yaml

from imu_sim_ros.config import load_sim_config
from imu_sim_ros.simulator import Simulator

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
SHARED_DATA = ROOT.parent / "shared" / "data"
TABLE1 = ROOT / "config" / "sim_table1.yaml"

# imu section overrides that switch every sensor error off
ERROR_FREE = {
    "gyro_drift_dph": [0.0, 0.0, 0.0],
    "gyro_arw_dpsh": [0.0, 0.0, 0.0],
    "accel_bias_ug": [0.0, 0.0, 0.0],
    "accel_vrw_ug_rthz": [0.0, 0.0, 0.0],
    "gyro_scale_ppm": [0.0, 0.0, 0.0],
    "accel_scale_ppm": [0.0, 0.0, 0.0],
    "gyro_misalignment_arcsec": [0.0] * 6,
    "accel_misalignment_arcsec": [0.0] * 6,
    "accel_lever_arm_m": [[0.0] * 3] * 3,
    "encoder_noise_arcsec": 0.0,
    "noise": False,
}


def cli_env() -> dict[str, str]:
    """Environment for a ``dov-align`` subprocess: this source tree, LOCALHOST discovery, a private domain."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = env.get("DOV_TEST_ROS_DOMAIN_ID", "57")
    return env


def run_cli(*args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dov_align_ros.offline.cli", *map(str, args)],
                          capture_output=True, text=True, env=cli_env(), timeout=timeout)


def short_sim_dict(duration_s: float = 40.0, rest_s: float = 10.0, move_deg: float = 300.0,
                   move_s: float = 30.0) -> dict:
    """config/sim_table1.yaml shortened: still for ``rest_s``, then ``move_deg`` in ``move_s``."""
    data = yaml.safe_load((ROOT / "config" / "sim_table1.yaml").read_text())
    data["time"]["duration_s"] = duration_s
    data["turntable"]["sequence"] = [{"rest_s": rest_s}, {"move_deg": move_deg, "duration_s": move_s}]
    return data


def short_sim(**kw: float) -> Simulator:
    return Simulator(load_sim_config(short_sim_dict(**kw)))


def direct_result(sim_config, params_file, seed: int | None = None):
    """The pipeline fed directly with the simulator's samples, as ``dov-align replay`` feeds it: what a
    node on one host gives for the same run (test_node_alignment checks that to 1e-6 arcsec).
    Returns (simulator, final AlignmentResult)."""
    from dov_align_ros.core.config import AlignmentConfig
    from dov_align_ros.core.pipeline import AlignmentPipeline
    from dov_align_ros.core.turntable_sync import TurntableSync
    from dov_align_ros.offline.replay import load_params_file

    sim = Simulator(load_sim_config(sim_config), seed=seed)
    pipe = AlignmentPipeline(AlignmentConfig.from_params(load_params_file(params_file).alignment))
    tr = sim.truth
    pipe.set_site(tr.lat_deg, tr.lon_deg, tr.h_m)
    pipe.set_reference(tr.q_bn_xyzw)
    sync = TurntableSync(expect_turntable=None, timeout_s=1.0)
    blk = sim.all_samples()
    sync.add_joint(blk.stamp_ns, blk.theta)
    sync.add_imu(blk.stamp_ns, blk.omega_p, blk.f_p)
    for batch in (sync.ready(), sync.flush()):
        if batch is not None and len(batch):
            pipe.push(batch.stamp_ns, batch.omega_p, batch.f_p, batch.theta)
    return sim, pipe.finish()
