"""Paper Table 5 / Figs. 16-17: DOV compensation at the paper's site.

The DOV of Table 5 (eta = -9.81", xi = 25.64", from EIGEN-6C4 at N 34 1' 48", E 108 45' 52") is put
into the simulator; each profile (single position, dual position, continuous rotation, Table 4 IMU)
is aligned twice on the same samples: without compensation and with the known DOV in the gravity
model. Compensation removes the DOV from the horizontal misalignment (phi_E = -xi, phi_N = eta) and
changes the heading by the DOV term of eq. 60, eta tan(L).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from imu_sim_ros.simulator import Simulator

from ...core.theory import heading_change_from_dov
from ...core.units import ARCSEC
from .runner import FULL_MODEL_DG_UGAL, PAPER_SETTINGS, load_scenario, run_alignment

ETA_ARCSEC, XI_ARCSEC = -9.81, 25.64
PAPER_GDV_MGAL = {"dg_E": 46.58, "dg_N": -121.74}
PROFILES: dict[str, tuple[str, dict[str, Any], dict[str, Any]]] = {
    "single_position": ("sim_dual_position.yaml", {"turntable": {"profile": "static"}}, {}),
    "dual_position": ("sim_dual_position.yaml", {}, {"coarse_s": 120.0, "reuse_s": 120.0, "fine_s": 330.0}),
    "continuous_rotation": ("sim_table1.yaml", {
        "imu.gyro_drift_dph": [0.005] * 3, "imu.gyro_arw_dpsh": [0.0005] * 3,
        "imu.accel_bias_ug": [50.0, 50.0, 0.0], "imu.accel_vrw_ug_rthz": [5.0] * 3}, {}),
}


STAGES = {"coarse": {"fine_s": 0.0, "reuse_s": 0.0}, "fine": {},
          "fine_dg": {"gravity_disturbance_sigma_ugal": FULL_MODEL_DG_UGAL}}
"""coarse: the inertial-frame alignment eq. 60 is derived for; fine: plus the Kalman filter (default,
no gravity-disturbance states); fine_dg: the full 15-state filter with the dg^n states."""


def _misalignment_arcsec(run: Any) -> np.ndarray:
    phi = run.result.misalignment_rad
    assert phi is not None, "the scenario has a reference attitude: the misalignment is known"
    out: np.ndarray = phi / ARCSEC
    return out


def run(runs: int, seed: int, progress) -> dict[str, Any]:
    del runs
    out: dict[str, Any] = {"eta_arcsec": ETA_ARCSEC, "xi_arcsec": XI_ARCSEC, "paper_gdv_mgal": PAPER_GDV_MGAL,
                           "seed": seed, "profiles": {}}
    for name, (scenario, sim_over, align_over) in PROFILES.items():
        over = dict(sim_over)
        over.update({"dov.eta_arcsec": ETA_ARCSEC, "dov.xi_arcsec": XI_ARCSEC})
        sc = load_scenario(scenario, over)
        samples = Simulator(sc, seed=seed).all_samples()
        lat = math.radians(sc.site.latitude_deg)
        prof: dict[str, Any] = {
            "predicted_heading_change_arcsec": heading_change_from_dov(ETA_ARCSEC * ARCSEC, lat) / ARCSEC}
        for stage, stage_over in STAGES.items():
            # eq. 60 is the paper's filter's
            kw = {**PAPER_SETTINGS, **align_over, **stage_over, "heading_estimator": "kalman"}
            plain = run_alignment(sc, seed, samples=samples, **kw)
            comp = run_alignment(sc, seed, samples=samples, compensate_dov=True, eta_arcsec=ETA_ARCSEC,
                                 xi_arcsec=XI_ARCSEC, **kw)
            e0, e1 = plain.attitude_errors_arcsec(), comp.attitude_errors_arcsec()
            m0, m1 = _misalignment_arcsec(plain), _misalignment_arcsec(comp)
            prof[stage] = {
                "without": {"attitude_errors_arcsec": dict(zip(("pitch", "roll", "heading"), e0.tolist())),
                            "misalignment_arcsec": dict(zip(("east", "north", "up"), m0.tolist()))},
                "with": {"attitude_errors_arcsec": dict(zip(("pitch", "roll", "heading"), e1.tolist())),
                         "misalignment_arcsec": dict(zip(("east", "north", "up"), m1.tolist()))},
                # phi_U: the heading misalignment of eq. 60 (the Euler heading also moves with the tilt
                # terms at a 10 deg pitch).
                "heading_change_arcsec": float(m0[2] - m1[2]),
                "euler_heading_change_arcsec": float(e0[2] - e1[2]),
            }
        out["profiles"][name] = prof
        progress()
    return out


def steps(runs: int) -> int:
    return len(PROFILES)


def report(res: dict[str, Any]) -> str:
    lines = [f"DOV compensation (Table 5: eta = {res['eta_arcsec']}\", xi = {res['xi_arcsec']}\"), "
             "Table 4 IMU, attitude errors in arcsec, same samples with and without compensation", "",
             "  profile              stage  |  without: pitch   roll  heading |  with: pitch   roll  heading "
             "| phi_U change (eq. 60: eta tan L)"]
    for name, p in res["profiles"].items():
        for stage in STAGES:
            st = p[stage]
            a, b = st["without"]["attitude_errors_arcsec"], st["with"]["attitude_errors_arcsec"]
            lines.append(
                f"  {name:<20} {stage:<7}| {a['pitch']:14.2f} {a['roll']:6.2f} {a['heading']:8.2f} | "
                f"{b['pitch']:11.2f} {b['roll']:6.2f} {b['heading']:8.2f} | "
                f"{st['heading_change_arcsec']:8.2f} ({p['predicted_heading_change_arcsec']:.2f})")
    lines += ["", "  Paper (Figs. 16-17): without compensation the single-position errors carry DOV and "
              "accelerometer errors together;", "  with it the dual-position and continuous-rotation errors "
              "fall to about zero. eq. 60 is derived for the inertial-frame (coarse) stage;",
              "  in the Kalman stage without dg^n states the gyro-drift states also react to the DOV tilt "
              "(fine); with them (fine_dg) the heading follows eq. 60."]
    return "\n".join(lines)
