"""``dov-align experiment heading``: the heading of both estimators on the same noise draws, beside the
gyrocompass limit ``ARW / (omega_ie cos L sqrt(T))``.

Table 1 scenario (60 s at rest, then 300 s of rotation; 10 deg tilted base; 0.01 deg/h drift on every
gyro), the gyro/encoder calibration on. ``kalman``: the paper's filter (its ``eps_z`` freed of the
``eps_z sin(tilt)`` leak by the calibration); ``lsq``: the x/y-gyro least squares over the encoder
angle (:mod:`dov_align_ros.core.heading_lsq`, the default ``heading_estimator: best``). Reported per
estimator: mean and RMS error, mean reported 1-sigma, RMS of error / 1-sigma (1 when the 1-sigma is
right), and a noise-free run (the systematic part: eq. 60-like DOV terms, leaks). With N draws the RMS
itself scatters by about ``1 / sqrt(2 N)`` (22 % for 10 draws, 9 % for 60).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...core import theory
from ...core.units import ARCSEC, DPSH
from .runner import load_scenario, rms, run_alignment

NAME = "heading"
SCENARIO = "sim_table1.yaml"
ESTIMATORS = {"kalman": "kalman", "lsq": "best"}  # name -> heading_estimator


def _one(sc, seed: int, estimator: str) -> tuple[float, float]:
    run = run_alignment(sc, seed, encoder_calibration=True, heading_estimator=ESTIMATORS[estimator])
    got = run.result.heading_estimator
    if got != estimator:
        raise RuntimeError(f"heading came from {got}, not {estimator}")
    return float(run.attitude_errors_arcsec()[2]), float(run.result.attitude_sigma_rad[2] / ARCSEC)


def run(runs: int, seed: int, progress) -> dict[str, Any]:
    sc = load_scenario(SCENARIO)
    quiet = load_scenario(SCENARIO, {"imu": {"noise": False}})
    out: dict[str, Any] = {"runs": runs, "seed": seed, "estimators": {}}
    for name in ESTIMATORS:
        pairs = []
        for k in range(runs):
            pairs.append(_one(sc, seed + k, name))
            progress()
        err, sig = np.array(pairs).T
        out["estimators"][name] = {
            "mean_arcsec": float(err.mean()), "rms_arcsec": rms(err), "sigma_arcsec": float(sig.mean()),
            "normalised_rms": rms(err / sig), "noise_free_arcsec": _one(quiet, seed, name)[0],
            "errors_arcsec": err.tolist(),
        }
    arw = float(np.mean(sc.imu.gyro_arw_dpsh)) * DPSH
    out["limit_arcsec"] = theory.heading_floor(arw, math.radians(sc.site.latitude_deg), 300.0) / ARCSEC
    return out


def steps(runs: int) -> int:
    return runs * len(ESTIMATORS)


def report(res: dict[str, Any]) -> str:
    lim = res["limit_arcsec"]
    lines = [f"Heading: Table 1 scenario, calibration on, {res['runs']} noise draws (seeds {res['seed']}..), "
             "arcsec", "",
             f"{'estimator':>9} | {'mean':>6} {'RMS':>6} {'RMS/limit':>9} | {'1-sigma':>7} "
             f"{'RMS(err/sigma)':>14} | {'noise-free':>10}"]
    for name, e in res["estimators"].items():
        lines.append(f"{name:>9} | {e['mean_arcsec']:6.1f} {e['rms_arcsec']:6.1f} "
                     f"{e['rms_arcsec'] / lim:9.2f} | {e['sigma_arcsec']:7.1f} {e['normalised_rms']:14.2f} | "
                     f"{e['noise_free_arcsec']:10.2f}")
    n = res["runs"]
    lines += ["", f"  limit ARW/(omega_ie cos L sqrt(300 s)) = {lim:.1f}\"; the RMS of {n} draws scatters by "
                  f"~{100 / math.sqrt(2 * n):.0f} %, the mean by ~{lim / math.sqrt(n):.0f}\""]
    return "\n".join(lines)
