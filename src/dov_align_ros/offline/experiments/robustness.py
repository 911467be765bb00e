"""``dov-align experiment robustness``: the error sources beyond Table 1, each alone and all together.

Table 1 conditions (as ``table2``, accelerometer z bias 0), N noise draws shared by every case, both
estimators with the gyro/encoder calibration on (``encoder_calibration``) and, for the cases it
changes, off. Reported: DOV RMSE (eta, xi) and heading error (mean, RMS) beside the averaging limit
``VRW / (g sqrt(T))`` and the heading limit ``ARW / (omega_ie cos L sqrt(T))``.

Case values: encoder 5 ms late; encoder quantized to 5"; gyro scale factors 30-100 ppm; accelerometer
scale factors 10-50 ppm; non-orthogonality 10-30" (the accelerometer pairs symmetric); a 30"/-20" tilt
of the IMU on the table (mounting x, y); a 10" rotation of the accelerometer triad about z
(antisymmetric xy/yx: an encoder zero offset for the accelerometers); bias instability 0.01 deg/h
(gyro, Table 1's drift) and 10 ug (accelerometer x, y; z apart: like any z bias it is not modulated),
correlation time 300 s; ``all`` = every separable source together.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...core import theory
from ...core.units import ARCSEC, DPSH, UG
from .runner import load_scenario, rms, run_alignment

NAME = "robustness"
SCENARIO = "sim_table1.yaml"
CASES: dict[str, dict[str, Any]] = {
    "clean": {},
    "encoder_offset_5ms": {"encoder_time_offset_ms": 5.0},
    "encoder_quantized_5arcsec": {"encoder_resolution_arcsec": 5.0},
    "gyro_scale_30_60_100ppm": {"gyro_scale_ppm": [30.0, 60.0, 100.0]},
    "accel_scale_50_30_10ppm": {"accel_scale_ppm": [50.0, 30.0, 10.0]},
    "nonorthogonality_10_30": {"gyro_misalignment_arcsec": [10.0, -20.0, 30.0, -10.0, 20.0, -30.0],
                               "accel_misalignment_arcsec": [20.0, -30.0, 20.0, 10.0, -30.0, 10.0]},
    "mounting_tilt_30_20": {"mounting_misalignment_arcsec": [30.0, -20.0, 0.0]},
    "accel_triad_z_rot_10": {"accel_misalignment_arcsec": [-10.0, 0.0, 10.0, 0.0, 0.0, 0.0]},
    "gyro_instability_0.01dph": {"gyro_bias_instability_dph": [0.01] * 3, "gyro_bias_corr_time_s": 300.0},
    "accel_instability_10ug": {"accel_bias_instability_ug": [10.0, 10.0, 0.0],
                               "accel_bias_corr_time_s": 300.0},
    "accel_z_instability_10ug": {"accel_bias_instability_ug": [0.0, 0.0, 10.0],
                                 "accel_bias_corr_time_s": 300.0},
}
SEPARABLE = ("encoder_offset_5ms", "encoder_quantized_5arcsec", "gyro_scale_30_60_100ppm",
             "nonorthogonality_10_30", "mounting_tilt_30_20", "gyro_instability_0.01dph",
             "accel_instability_10ug")
"""The sources together in ``all``; those left out (accelerometer scale, z rotation of the accelerometer
triad, z accelerometer instability) are inseparable from the DOV on a single-axis table
(docs/error-budget.md)."""
CASES["all"] = {k: v for name in SEPARABLE for k, v in CASES[name].items()}
CALIBRATION = (False, True)
EARLY_ROTATION = {"turntable": {"sequence": [{"rest_s": 2.0}, {"move_deg": 4320.0, "duration_s": 360.0}]}}
"""Second profile (calibration on only): the table turns from 2 s, so no 60 s of data sit at one angle."""
EARLY_CASES = ("clean", "nonorthogonality_10_30", "accel_instability_10ug", "all")


def run_case(imu: dict[str, Any], calibrate: bool, runs: int, seed: int, progress,
             profile: dict[str, Any] | None = None) -> dict[str, Any]:
    sc = load_scenario(SCENARIO, {"imu": {"accel_bias_ug": [100.0, 100.0, 0.0], **imu}, **(profile or {})})
    truth = np.array([sc.dov.eta_arcsec, sc.dov.xi_arcsec])
    err: dict[str, list] = {"kalman": [], "lsq": []}
    heading, offsets = [], []
    for k in range(runs):
        run = run_alignment(sc, seed + k, encoder_calibration=calibrate, lsq_turning_only=calibrate)
        for name in err:
            err[name].append(np.array(run.dov_arcsec(name)) - truth)
        heading.append(float(run.attitude_errors_arcsec()[2]))
        cal = run.result.encoder_calibration
        if cal is not None:
            offsets.append(cal["encoder_offset_ms"])
        progress()
    out: dict[str, Any] = {"calibration": calibrate}
    for name, runs_err in err.items():
        e = np.array(runs_err)
        out[name] = {"rmse_eta_arcsec": rms(e[:, 0]), "rmse_xi_arcsec": rms(e[:, 1])}
    h = np.array(heading)
    out["heading"] = {"mean_arcsec": float(h.mean()), "rms_arcsec": rms(h), "runs": heading}
    if offsets:
        out["encoder_offset_ms"] = {"mean": float(np.mean(offsets)), "max_abs_error": float(
            np.max(np.abs(np.array(offsets) - imu.get("encoder_time_offset_ms", 0.0))))}
    return out


def limits(sc) -> dict[str, float]:
    arw = float(np.mean(sc.imu.gyro_arw_dpsh)) * DPSH
    vrw = float(np.mean(sc.imu.accel_vrw_ug_rthz)) * UG
    return {
        "accel_average_floor_arcsec": theory.accel_average_floor(vrw, 9.79, sc.time.duration_s) / ARCSEC,
        "heading_floor_arcsec": theory.heading_floor(arw, math.radians(sc.site.latitude_deg), 300.0) / ARCSEC,
    }


def run(runs: int, seed: int, progress) -> dict[str, Any]:
    cases = {name: [run_case(imu, cal, runs, seed, progress) for cal in CALIBRATION]
             for name, imu in CASES.items()}
    for name in EARLY_CASES:
        cases[f"{name} (rot. from 2 s)"] = [run_case(CASES[name], True, runs, seed, progress, EARLY_ROTATION)]
    return {"cases": cases, "case_values": CASES, "runs": runs, "seed": seed,
            "theory": limits(load_scenario(SCENARIO))}


def steps(runs: int) -> int:
    return runs * (len(CASES) * len(CALIBRATION) + len(EARLY_CASES))


def report(res: dict[str, Any]) -> str:
    th = res["theory"]
    lines = [f"Robustness: Table 1 scenario, {res['runs']} noise draws per case (seeds {res['seed']}..), "
             "RMSE against the truth, arcsec", "",
             f"{'case':>37} {'calib':>5} | {'kalman eta':>10} {'xi':>6} | {'lsq eta':>7} {'xi':>6} | "
             f"{'heading mean':>12} {'rms':>6} | offset err ms"]
    for name, rows in res["cases"].items():
        for r in rows:
            off = r.get("encoder_offset_ms")
            k, q, h = r["kalman"], r["lsq"], r["heading"]
            lines.append(
                f"{name:>37} {'on' if r['calibration'] else 'off':>5} | {k['rmse_eta_arcsec']:10.3f} "
                f"{k['rmse_xi_arcsec']:6.3f} | {q['rmse_eta_arcsec']:7.3f} {q['rmse_xi_arcsec']:6.3f} | "
                f"{h['mean_arcsec']:12.1f} {h['rms_arcsec']:6.1f} | "
                + ("" if off is None else f"{off['max_abs_error']:.4f}"))
    lines += ["", f"  limits: DOV averaging VRW/(g sqrt(T)) = {th['accel_average_floor_arcsec']:.3f}\", "
              f"heading ARW/(omega_ie cos L sqrt(300 s)) = {th['heading_floor_arcsec']:.1f}\""]
    return "\n".join(lines)
