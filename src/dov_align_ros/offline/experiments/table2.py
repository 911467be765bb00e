"""Paper Table 2: DOV from continuous-rotation alignment, Monte Carlo over noise draws.

Table 1 conditions (34.03 N, pitch 10 deg, heading 30 deg, 3600 deg in 300 s, eta = 5", xi = 18"),
N runs with seeds S..S+N-1, each estimator's per-run values, mean and RMSE, beside the paper's
Table 2. The accelerometer z bias is not modulated and leaks into the DOV as nabla_z sin(tilt)/g
(pitfall 3): the experiment runs nabla_z = 0 (the comparison) and nabla_z = 100 ug (Table 1's value
on every axis) on the same noise draws.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...core import theory
from ...core.result import ESTIMATOR_NAMES
from ...core.units import ARCSEC, DPSH, UG
from .runner import PAPER_SETTINGS, load_scenario, rms, run_alignment

SCENARIO = "sim_table1.yaml"
PAPER: dict[str, Any] = {
    "runs": [[4.73, 18.03], [5.14, 18.07], [5.53, 16.62], [5.85, 17.91], [5.01, 17.99], [5.03, 18.26],
             [4.85, 17.31], [4.74, 17.67], [5.18, 17.55], [5.05, 17.91]],
    "mean_eta_arcsec": 5.111, "mean_xi_arcsec": 17.732,
    "rmse_eta_arcsec": 0.349, "rmse_xi_arcsec": 0.479,
}
Z_BIASES_UG = (0.0, 100.0)


def summarize(truth: tuple[float, float], runs: list[dict[str, Any]]) -> dict[str, Any]:
    eta = np.array([r["eta_arcsec"] for r in runs])
    xi = np.array([r["xi_arcsec"] for r in runs])
    return {
        "rmse_eta_arcsec": rms(eta - truth[0]), "rmse_xi_arcsec": rms(xi - truth[1]),
        "mean_eta_arcsec": float(eta.mean()), "mean_xi_arcsec": float(xi.mean()),
        "runs": runs,
    }


def run_case(nabla_z_ug: float, runs: int, seed: int, progress) -> dict[str, Any]:
    sc = load_scenario(SCENARIO)
    bias = list(sc.imu.accel_bias_ug)
    bias[2] = nabla_z_ug
    sc = sc.replace(**{"imu.accel_bias_ug": bias})
    per: dict[str, list[dict[str, Any]]] = {name: [] for name in ESTIMATOR_NAMES}
    truth = (sc.dov.eta_arcsec, sc.dov.xi_arcsec)
    for k in range(runs):
        run = run_alignment(sc, seed + k, **PAPER_SETTINGS)
        for name in ESTIMATOR_NAMES:
            if name in run.result.dov:
                e, x = run.dov_arcsec(name)
                per[name].append({"seed": seed + k, "eta_arcsec": e, "xi_arcsec": x})
        progress()
    tilt = theory.tilt_of(run.sim.truth.C_b_n)
    return {
        "accel_bias_z_ug": nabla_z_ug,
        "truth": {"eta_arcsec": truth[0], "xi_arcsec": truth[1]},
        "estimators": {name: summarize(truth, rs) for name, rs in per.items() if rs},
        "z_bias_leak_arcsec": theory.z_bias_leak(nabla_z_ug * UG, tilt, run.sim.truth.g_mps2) / ARCSEC,
    }


def floors(sc) -> dict[str, float]:
    g = 9.79
    arw = float(np.mean(sc.imu.gyro_arw_dpsh)) * DPSH
    vrw = float(np.mean(sc.imu.accel_vrw_ug_rthz)) * UG
    return {
        "kalman_tilt_floor_arcsec": theory.kalman_tilt_floor(arw, vrw, g) / ARCSEC,
        "accel_average_floor_arcsec": theory.accel_average_floor(vrw, g, sc.time.duration_s) / ARCSEC,
        "heading_floor_arcsec": theory.heading_floor(arw, math.radians(sc.site.latitude_deg), 300.0) / ARCSEC,
    }


def run(runs: int, seed: int, progress) -> dict[str, Any]:
    cases = [run_case(z, runs, seed, progress) for z in Z_BIASES_UG]
    out = dict(cases[0])
    out["paper"] = PAPER
    out["with_z_bias"] = cases[1]
    out["theory"] = floors(load_scenario(SCENARIO))
    return out


def steps(runs: int) -> int:
    return runs * len(Z_BIASES_UG)


def report(res: dict[str, Any]) -> str:
    t = res["truth"]
    lines = [f"Table 2: DOV by continuous-rotation alignment (truth eta = {t['eta_arcsec']:g}\", "
             f"xi = {t['xi_arcsec']:g}\"; accelerometer z bias {res['accel_bias_z_ug']:g} ug)", ""]
    names = list(res["estimators"])
    hdr = "  run " + "".join(f"| {n + ' eta':>12} {n + ' xi':>12} " for n in names) + "| paper eta   paper xi"
    lines.append(hdr)
    n_runs = len(res["estimators"][names[0]]["runs"])
    for k in range(n_runs):
        row = f"  {k + 1:3d} "
        for n in names:
            r = res["estimators"][n]["runs"][k]
            row += f"| {r['eta_arcsec']:12.3f} {r['xi_arcsec']:12.3f} "
        if k < len(PAPER["runs"]):
            row += f"| {PAPER['runs'][k][0]:9.2f} {PAPER['runs'][k][1]:10.2f}"
        lines.append(row)
    for key, label in (("mean", "mean"), ("rmse", "RMSE")):
        row = f" {label:>4} "
        for n in names:
            e = res["estimators"][n]
            row += f"| {e[key + '_eta_arcsec']:12.3f} {e[key + '_xi_arcsec']:12.3f} "
        row += f"| {PAPER[key + '_eta_arcsec']:9.3f} {PAPER[key + '_xi_arcsec']:10.3f}"
        lines.append(row)
    th = res["theory"]
    lines += ["", f"  theory: Kalman tilt floor sqrt(ARW VRW/g) = {th['kalman_tilt_floor_arcsec']:.3f}\", "
              f"accelerometer-average floor VRW/(g sqrt(T)) = {th['accel_average_floor_arcsec']:.3f}\""]
    z = res["with_z_bias"]
    lines += ["", f"  with accelerometer z bias {z['accel_bias_z_ug']:g} ug (same noise draws): "
              f"predicted leak nabla_z sin(tilt)/g = {z['z_bias_leak_arcsec']:.2f}\" "
              "(inseparable from the DOV)"]
    for n, e in z["estimators"].items():
        lines.append(f"    {n:>7}: mean eta {e['mean_eta_arcsec']:.3f}\" xi {e['mean_xi_arcsec']:.3f}\", "
                     f"RMSE eta {e['rmse_eta_arcsec']:.3f}\" xi {e['rmse_xi_arcsec']:.3f}\"")
    return "\n".join(lines)
