"""Run one simulated alignment through the pipeline; shared by every experiment."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from imu_sim_ros.config import SimConfig, load_sim_config
from imu_sim_ros.simulator import Simulator

from ...core.config import AlignmentConfig
from ...core.pipeline import AlignmentPipeline
from ...core.result import AlignmentResult
from ...core.rotations import dcm_to_euler, quat_to_dcm
from ...core.units import ARCSEC

BLOCK = 6000
PAPER_SETTINGS = {"encoder_calibration": False}
"""What the paper's own experiments (Tables 2-6) set beyond the shipped defaults: its IMU has no encoder
offset to calibrate."""
FULL_MODEL_DG_UGAL = 10000.0
"""Prior of the gravity-disturbance states when an experiment runs the full 15-state model of eq. 75
(10 mGal, about 2" of DOV). With them the filter's heading responds to a DOV as eq. 60 says (eta tan L);
without them (the default, as the paper does on a static base) the drift states absorb part of the
DOV tilt and the heading moves by about 0.25" per arcsecond of xi more, but its 1-sigma is several
times smaller."""


def config_path(name: str) -> Path:
    """A config file shipped with the package: the source tree's ``config/`` or the installed share."""
    here = Path(__file__).resolve()
    for base in [here.parents[4] / "config"] + _share_dirs():
        p = base / name
        if p.is_file():
            return p
    raise FileNotFoundError(f"config file {name} not found (looked in the source tree, the ament share and "
                            f"{Path(sys.prefix) / 'share'})")


def _share_dirs() -> list[Path]:
    """The installed ``share/dov_align_ros/config``: through the ament index (a ROS 2 prefix, or a venv
    with ``AMENT_PREFIX_PATH`` set), then under the interpreter's own prefix, where ``pip install`` puts
    the data files (a venv used without sourcing anything)."""
    dirs = []
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(Path(get_package_share_directory("dov_align_ros")) / "config")
    except Exception:  # not an ament prefix (or not indexed there)
        pass
    return dirs + [Path(sys.prefix) / "share" / "dov_align_ros" / "config"]


def load_scenario(name: str, overrides: dict[str, Any] | None = None) -> SimConfig:
    return load_sim_config(config_path(name), overrides or {})


@dataclass
class Run:
    """One alignment: the simulator's truth and the pipeline's result."""

    sim: Simulator
    result: AlignmentResult

    @property
    def truth_eta_arcsec(self) -> float:
        return self.sim.truth.eta_rad / ARCSEC

    @property
    def truth_xi_arcsec(self) -> float:
        return self.sim.truth.xi_rad / ARCSEC

    def dov_arcsec(self, estimator: str) -> tuple[float, float]:
        d = self.result.dov[estimator]
        return d.eta_rad / ARCSEC, d.xi_rad / ARCSEC

    def attitude_errors_arcsec(self) -> np.ndarray:
        """(pitch, roll, heading) computed minus true, arcsec."""
        q = self.result.q_bn_xyzw
        assert q is not None, "the alignment gave no attitude"
        return attitude_errors_arcsec(quat_to_dcm(q), self.sim.truth.C_b_n)


def attitude_errors_arcsec(C_computed: np.ndarray, C_true: np.ndarray) -> np.ndarray:
    a = np.array(dcm_to_euler(C_computed))
    b = np.array(dcm_to_euler(C_true))
    d = a - b
    d[2] = (d[2] + math.pi) % (2 * math.pi) - math.pi
    return d / ARCSEC


def alignment_config_for(sim: Simulator, **changes: Any) -> AlignmentConfig:
    """The pipeline configured for the simulated site and sensors (filter noise = the sensor's)."""
    tr = sim.truth
    imu = sim.cfg.imu
    base: dict[str, Any] = dict(
        latitude_deg=tr.lat_deg, longitude_deg=tr.lon_deg, height_m=tr.h_m,
        gravity_model=sim.cfg.gravity.model,
        gyro_arw_dpsh=max(float(np.mean(imu.gyro_arw_dpsh)), 1e-6),
        accel_vrw_ug_rthz=max(float(np.mean(imu.accel_vrw_ug_rthz)), 1e-3),
        gyro_drift_sigma_dph=max(float(np.max(np.abs(imu.gyro_drift_dph))), 1e-4),
        accel_bias_sigma_ug=max(float(np.max(np.abs(imu.accel_bias_ug[:2]))), 1.0),
    )
    if not imu.noise:  # a quiet sensor: tell the filter (a tenth of the configured densities)
        base["gyro_arw_dpsh"] *= 0.1
        base["accel_vrw_ug_rthz"] *= 0.1
    base.update(changes)
    return AlignmentConfig(**base)


def run_alignment(sim_cfg: SimConfig, seed: int, samples=None, **align_changes: Any) -> Run:
    """Simulate ``sim_cfg`` with ``seed`` and align; ``samples`` reuses an already generated block."""
    sim = Simulator(sim_cfg, seed=seed)
    pipe = AlignmentPipeline(alignment_config_for(sim, **align_changes))
    pipe.set_reference(sim.truth.q_bn_xyzw)
    blk = samples if samples is not None else sim.all_samples()
    for k in range(0, len(blk.stamp_ns), BLOCK):
        sl = slice(k, k + BLOCK)
        pipe.push(blk.stamp_ns[sl], blk.omega_p[sl], blk.f_p[sl], blk.theta[sl])
    return Run(sim, pipe.finish())


def rms(values) -> float:
    v = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(v * v)))
