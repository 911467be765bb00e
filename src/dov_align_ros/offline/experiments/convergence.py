"""``dov-align experiment convergence``: DOV 1-sigma and error against time, and the stopping rule.

Table 1 sensors and site with the turntable turning from 2 s on (12 deg/s; ``fine_s: auto`` so the
alignment runs to the end of the 360 s of data), N noise draws. Every second the pipeline's current
estimates are read: each estimator's reported 1-sigma (larger component) and its RMS error over the
draws (both components), beside the averaging limit ``VRW / (g sqrt(T))``. Then the same draws with
``target_dov_sigma_arcsec`` (0.2"): ``time_to_target_s`` of the lsq estimator against the limit's
time ``(VRW / (g sigma))^2``, on this profile and on Table 1's (60 s at rest before the rotation), and
against the optimum for a timeline that starts at rest (:func:`~dov_align_ros.core.theory.lsq_time_to_sigma`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from imu_sim_ros.simulator import Simulator

from ...core import theory
from ...core.config import AlignmentConfig
from ...core.pipeline import AlignmentPipeline
from ...core.units import ARCSEC, UG
from .runner import alignment_config_for, load_scenario, run_alignment

NAME = "convergence"
SCENARIO = "sim_table1.yaml"
EARLY_ROTATION = {"turntable": {"sequence": [{"rest_s": 2.0}, {"move_deg": 4320.0, "duration_s": 360.0}]},
                  "imu": {"accel_bias_ug": [100.0, 100.0, 0.0]}}
TARGET_ARCSEC = 0.2
READ_EVERY_S = 1.0
G = 9.79


def history(sim: Simulator, cfg: AlignmentConfig) -> dict[str, np.ndarray]:
    """(t, sigma, error) of each estimator, read every READ_EVERY_S of data."""
    pipe = AlignmentPipeline(cfg)
    pipe.set_reference(sim.truth.q_bn_xyzw)
    blk = sim.all_samples()
    step = int(round(READ_EVERY_S * sim.rate_hz))
    truth = np.array([sim.truth.eta_rad, sim.truth.xi_rad])
    out: dict[str, list] = {"t": [], "kalman_sigma": [], "kalman_err": [], "lsq_sigma": [], "lsq_err": []}
    for a in range(0, len(blk), step):
        sl = slice(a, a + step)
        pipe.push(blk.stamp_ns[sl], blk.omega_p[sl], blk.f_p[sl], blk.theta[sl])
        res = pipe.result()
        out["t"].append(float(blk.t_s[min(a + step, len(blk)) - 1]))
        for name in ("kalman", "lsq"):
            d = res.dov.get(name)
            if d is None:
                out[f"{name}_sigma"].append(math.nan)
                out[f"{name}_err"].append([math.nan, math.nan])
            else:
                out[f"{name}_sigma"].append(max(d.eta_sigma_rad, d.xi_sigma_rad) / ARCSEC)
                out[f"{name}_err"].append(list((np.array([d.eta_rad, d.xi_rad]) - truth) / ARCSEC))
    return {k: np.array(v, dtype=float) for k, v in out.items()}


def _nanmean(a: np.ndarray, axis) -> np.ndarray:
    """Mean over the finite values; NaN where there are none (before an estimator has a value)."""
    ok = np.isfinite(a)
    n = ok.sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.where(ok, a, 0.0).sum(axis=axis) / n, np.nan)


def run(runs: int, seed: int, progress) -> dict[str, Any]:
    sc = load_scenario(SCENARIO, EARLY_ROTATION)
    hist = []
    for k in range(runs):
        sim = Simulator(sc, seed=seed + k)
        hist.append(history(sim, alignment_config_for(sim, fine_s=math.inf)))
        progress()
    t = hist[0]["t"]
    vrw = float(np.mean(sc.imu.accel_vrw_ug_rthz)) * UG
    curves: dict[str, Any] = {"t_s": t.tolist(),
                              "limit_arcsec": (vrw / (G * np.sqrt(np.maximum(t, 1e-3))) / ARCSEC).tolist()}
    for name in ("kalman", "lsq"):
        sig = _nanmean(np.array([h[f"{name}_sigma"] for h in hist]), axis=0)
        err = np.array([h[f"{name}_err"] for h in hist])  # runs, t, 2
        curves[f"{name}_sigma_arcsec"] = sig.tolist()
        curves[f"{name}_rms_error_arcsec"] = np.sqrt(_nanmean(err**2, axis=(0, 2))).tolist()
    t_limit = (vrw / (G * TARGET_ARCSEC * ARCSEC)) ** 2
    stops = {}
    for label, scen in (("rotation_from_2s", sc), ("table1_60s_rest", load_scenario(SCENARIO))):
        first = scen.turntable.sequence[0] if scen.turntable.sequence else None
        rest_s = first.duration_s if first is not None and first.kind == "rest" else 0.0
        t_timeline = theory.lsq_time_to_sigma(t_limit, rest_s)
        times: list[float] = []
        errs = []
        for k in range(runs):
            r = run_alignment(scen, seed + k, fine_s=math.inf, target_dov_sigma_arcsec=TARGET_ARCSEC)
            if r.result.time_to_target_s is None:
                raise RuntimeError(f"run {k}: the lsq DOV 1-sigma never reached {TARGET_ARCSEC}\"")
            times.append(r.result.time_to_target_s)
            errs.append(np.array(r.dov_arcsec("lsq")) - [r.truth_eta_arcsec, r.truth_xi_arcsec])
            progress()
        e = np.array(errs)
        stops[label] = {"time_to_target_s": times, "mean_time_to_target_s": float(np.mean(times)),
                        "ratio_to_limit": float(np.mean(times)) / t_limit,
                        "rest_s": rest_s, "timeline_limit_time_s": t_timeline,
                        "ratio_to_timeline_limit": float(np.mean(times)) / t_timeline,
                        "lsq_rmse_eta_arcsec": float(np.sqrt(np.mean(e[:, 0] ** 2))),
                        "lsq_rmse_xi_arcsec": float(np.sqrt(np.mean(e[:, 1] ** 2)))}
    return {"curves": curves, "target_arcsec": TARGET_ARCSEC, "limit_time_s": t_limit, "stops": stops,
            "runs": runs, "seed": seed}


def steps(runs: int) -> int:
    return 3 * runs


def report(res: dict[str, Any]) -> str:
    c = res["curves"]
    t = np.array(c["t_s"])
    lines = [f"Convergence: Table 1 sensors, rotation from 2 s, {res['runs']} noise draws; 1-sigma (larger "
             "component, mean over draws) and RMS error, arcsec", "",
             f"{'t s':>6} | {'limit':>6} | {'lsq sigma':>9} {'rms err':>7} | "
             f"{'kalman sigma':>12} {'rms err':>7}"]
    for ts in (10, 30, 60, 100, 120, 180, 240, 300, 360):
        k = int(np.argmin(np.abs(t - ts)))
        lines.append(f"{t[k]:6.0f} | {c['limit_arcsec'][k]:6.3f} | {c['lsq_sigma_arcsec'][k]:9.3f} "
                     f"{c['lsq_rms_error_arcsec'][k]:7.3f} | {c['kalman_sigma_arcsec'][k]:12.3f} "
                     f"{c['kalman_rms_error_arcsec'][k]:7.3f}")
    lines += ["", f"  target {res['target_arcsec']:g}\": the averaging limit reaches it after "
              f"{res['limit_time_s']:.1f} s"]
    for label, s in res["stops"].items():
        lines.append(f"  {label:>17}: time_to_target_s mean {s['mean_time_to_target_s']:.1f} s "
                     f"({s['ratio_to_limit']:.2f}x the limit's; {s['ratio_to_timeline_limit']:.2f}x the "
                     f"{s['timeline_limit_time_s']:.1f} s with {s['rest_s']:g} s at rest first, "
                     "theory.lsq_time_to_sigma), lsq RMSE at the stop "
                     f"eta {s['lsq_rmse_eta_arcsec']:.3f}\" xi {s['lsq_rmse_xi_arcsec']:.3f}\"")
    return "\n".join(lines)


def plot(res: dict[str, Any], out_dir: str | Path) -> Path:
    """convergence.png: sigma and RMS error of both estimators against time, log-log, with the limit."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    c = res["curves"]
    t = np.array(c["t_s"])
    fig = Figure(figsize=(7, 4.5))
    ax = fig.add_subplot()
    ax.loglog(t, c["limit_arcsec"], "k--", label="VRW / (g sqrt(T))")
    for name, col in (("lsq", "tab:blue"), ("kalman", "tab:red")):
        ax.loglog(t, c[f"{name}_sigma_arcsec"], color=col, label=f"{name} 1-sigma")
        ax.loglog(t, c[f"{name}_rms_error_arcsec"], color=col, ls=":", label=f"{name} RMS error")
    ax.axhline(res["target_arcsec"], color="grey", lw=0.8)
    ax.set_xlabel("time since start of data, s")
    ax.set_ylabel("DOV, arcsec")
    ax.set_ylim(0.03, 100)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", lw=0.3)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "convergence.png"
    fig.savefig(path, dpi=110)
    return path
