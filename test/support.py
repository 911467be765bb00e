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
    """The stream fed directly with the simulator's samples (joint k, then IMU k), as ``dov-align replay``
    feeds a bag: what a node on one host gives for the same run. Returns (simulator, final result)."""
    from dov_align_ros.core.config import AlignmentConfig
    from dov_align_ros.offline.replay import load_params_file

    sim = Simulator(load_sim_config(sim_config), seed=seed)
    return sim, stream_result(sim, AlignmentConfig.from_params(load_params_file(params_file).alignment))


def stream_result(sim: Simulator, cfg):
    """The final result of core.stream fed the simulator's samples one message at a time, joint k
    then IMU k, site and reference from the truth."""
    from dov_align_ros.core.stream import AlignmentStream

    stream = AlignmentStream(cfg)
    tr = sim.truth
    stream.set_site(tr.lat_deg, tr.lon_deg, tr.h_m)
    stream.set_reference(tr.q_bn_xyzw)
    blk = sim.all_samples()
    for k, t in enumerate(blk.stamp_ns.tolist()):
        stream.add_joint(t, ["turntable"], [float(blk.theta[k])])
        stream.add_imu(t, blk.omega_p[k].tolist(), blk.f_p[k].tolist(), "imu_link")
        if k % 500 == 0:
            stream.process()
    return stream.finish()
