"""``dov-align experiment motion``: both estimators on a moving base, per motion class, beside the still
base on the same noise draws and the limits (beyond the paper; ../shared/spec/interfaces.md fixes the
reference as the base's mean attitude).

Table 1 scenario (60 s at rest, then 300 s of rotation at 12 deg/s; Table 1 sensors; the shipped
configuration: gyro/encoder calibration on), each class adding one ``motion:`` section to the simulator
(:mod:`imu_sim_ros.config_motion`). Every run goes through the full streaming path the node and
``dov-align replay`` share (:class:`~dov_align_ros.core.stream.AlignmentStream`: screening, the
gyro/encoder check, validity), one message at a time. Reported per class and estimator: RMS error of
eta and xi, the mean reported 1-sigma, RMS of error / 1-sigma (1 when the 1-sigma is right), the largest
|error / 1-sigma| among the results reported valid, how many were valid, and the ratio of the RMS to the
still base's on the same seeds; for the published attitude the heading RMS and how often it was valid.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from imu_sim_ros.simulator import Simulator

from ...core import theory
from ...core.rotations import misalignment, quat_to_dcm
from ...core.stream import AlignmentStream
from ...core.units import ARCSEC, DPSH, UG
from .runner import alignment_config_for, load_scenario, rms

NAME = "motion"
SCENARIO = "sim_table1.yaml"
SWAY_DEMO = [{"axis": "pitch", "amplitude_deg": 5.0, "period_s": 15.0},
             {"axis": "roll", "amplitude_deg": 3.0, "period_s": 12.0},
             {"axis": "yaw", "amplitude_deg": 2.0, "period_s": 30.0}]
"""The sway of PSINS's swaying-base demo (demos/test_align_sway.m): 5/3/2 deg at 15/12/30 s."""
CLASSES: dict[str, dict[str, Any]] = {
    "still": {},
    "gentle sway": {"sway": [{"axis": "pitch", "amplitude_deg": 30 / 3600, "period_s": 8.0},
                             {"axis": "roll", "amplitude_deg": 20 / 3600, "period_s": 6.0,
                              "phase_deg": 50.0}]},
    "sway 5/3/2 deg": {"sway": SWAY_DEMO},
    "sway 5/3/2 deg, 1 m lever": {"sway": SWAY_DEMO, "lever_arm_m": [0.0, 0.0, 1.0]},
    "fast sway 5 deg at 5-7 s": {"sway": [{"axis": "pitch", "amplitude_deg": 5.0, "period_s": 5.0},
                                          {"axis": "roll", "amplitude_deg": 5.0, "period_s": 7.0,
                                           "phase_deg": 30.0}],
                                 "lever_arm_m": [0.3, 0.0, 1.0]},
    "moored boat (angular)": {
        "sway": [{"axis": "roll", "amplitude_deg": 1.0, "period_s": 8.0},
                 {"axis": "pitch", "amplitude_deg": 0.8, "period_s": 6.5, "phase_deg": 40.0},
                 {"axis": "yaw", "amplitude_deg": 0.3, "period_s": 10.0, "phase_deg": 110.0}],
        "random_sway": {"sigma_deg": [0.3, 0.3, 0.1], "period_band_s": [6.0, 10.0], "components": 64},
        "lever_arm_m": [0.0, 0.5, 1.5]},
    "vibration 0.05 g, 10-45 Hz": {"linear_vibration": [
        {"axis": "z", "amplitude_g": 0.05, "frequency_hz": 30.0},
        {"axis": "x", "amplitude_g": 0.05, "frequency_hz": 45.0, "phase_deg": 30.0},
        {"axis": "y", "amplitude_g": 0.05, "frequency_hz": 10.3, "phase_deg": 60.0}]},
    "vibration 10\", 13-27 Hz": {"angular_vibration": [
        {"axis": "roll", "amplitude_arcsec": 10.0, "frequency_hz": 20.0},
        {"axis": "pitch", "amplitude_arcsec": 10.0, "frequency_hz": 13.0, "phase_deg": 45.0},
        {"axis": "yaw", "amplitude_arcsec": 10.0, "frequency_hz": 27.0, "phase_deg": 90.0}],
        "lever_arm_m": [0.0, 0.0, 0.3]},
    "bump 5\" at 3 s": {"bumps": [{"time_s": 3.0, "duration_s": 0.5, "rotation_arcsec": [5.0, 0.0, 0.0]}]},
    "bump 30\" at 200 s": {"bumps": [{"time_s": 200.0, "duration_s": 0.5,
                                      "rotation_arcsec": [20.0, -10.0, 20.0]}]},
    "bump 60\" at 340 s": {"bumps": [{"time_s": 340.0, "duration_s": 0.8,
                                      "rotation_arcsec": [0.0, 60.0, 0.0]}]},
    "floating: heave 1 m": {"translation": [{"axis": "up", "amplitude_m": 1.0, "period_s": 8.0}]},
    "floating: surge 0.5 m": {"translation": [{"axis": "north", "amplitude_m": 0.5, "period_s": 7.0}]},
}
ESTIMATORS = ("kalman", "lsq")


def align(sim: Simulator, cfg) -> Any:
    """The final result of the streaming path fed the simulator's samples one message at a time."""
    stream = AlignmentStream(cfg)
    tr = sim.truth
    stream.set_site(tr.lat_deg, tr.lon_deg, tr.h_m)
    stream.set_reference(tr.q_bn_xyzw)
    blk = sim.all_samples()
    stamps, theta = blk.stamp_ns.tolist(), blk.theta.tolist()
    w, f = blk.omega_p.tolist(), blk.f_p.tolist()
    for k, t in enumerate(stamps):
        stream.add_joint(t, ["turntable"], [theta[k]])
        stream.add_imu(t, w[k], f[k], "imu_link")
        if k % 1000 == 999:
            stream.process()
    return stream.finish()


def one_run(motion: dict[str, Any], seed: int) -> dict[str, Any]:
    """Errors and validity of one run (arcsec)."""
    sc = load_scenario(SCENARIO, {"motion": motion} if motion else None)
    sim = Simulator(sc, seed=seed)
    res = align(sim, alignment_config_for(sim))
    tr = sim.truth
    out: dict[str, Any] = {"seed": seed, "valid": bool(res.valid), "attitude_valid": bool(res.attitude_valid),
                           "base_model": res.base_model, "reasons": list(res.invalid_reasons),
                           "published": res.dov_primary, "bumps": len(res.base_motion.get("bumps", []))}
    for name in ESTIMATORS:
        est = res.dov.get(name)
        if est is None:
            continue
        out[name] = {"eta_arcsec": (est.eta_rad - tr.eta_rad) / ARCSEC,
                     "xi_arcsec": (est.xi_rad - tr.xi_rad) / ARCSEC,
                     "eta_sigma_arcsec": est.eta_sigma_rad / ARCSEC,
                     "xi_sigma_arcsec": est.xi_sigma_rad / ARCSEC,
                     "sound": name not in res.estimator_reasons}
    if res.q_bn_xyzw is not None:
        mis = misalignment(quat_to_dcm(res.q_bn_xyzw), tr.C_b_n) / ARCSEC
        out["heading_arcsec"] = float(mis[2])
        out["heading_sigma_arcsec"] = float(res.attitude_sigma_rad[2] / ARCSEC)
    return out


def summarize(runs: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {"valid": sum(r["valid"] for r in runs),
                           "attitude_valid": sum(r["attitude_valid"] for r in runs), "runs": len(runs),
                           "base_model": runs[0]["base_model"],
                           "published": sorted({str(r["published"]) for r in runs}),
                           "reasons": sorted({x for r in runs for x in r["reasons"]})}
    for name in ESTIMATORS:
        rs = [r[name] for r in runs if name in r]
        if not rs:
            continue
        e = np.array([[r["eta_arcsec"], r["xi_arcsec"]] for r in rs])
        s = np.array([[r["eta_sigma_arcsec"], r["xi_sigma_arcsec"]] for r in rs])
        z = e / s
        valid_z = [float(np.abs(z[i]).max()) for i, r in enumerate(rs)
                   if r["sound"] and runs[i]["valid"]]
        out[name] = {"rmse_eta_arcsec": rms(e[:, 0]), "rmse_xi_arcsec": rms(e[:, 1]),
                     "sigma_eta_arcsec": float(s[:, 0].mean()), "sigma_xi_arcsec": float(s[:, 1].mean()),
                     "normalised_rms": rms(z.ravel()), "max_abs_z_valid": max(valid_z) if valid_z else None,
                     "sound": sum(r["sound"] for r in rs)}
    h = [r["heading_arcsec"] for r in runs if "heading_arcsec" in r]
    if h:
        out["heading_rms_arcsec"] = rms(h)
    return out


def run(runs: int, seed: int, progress) -> dict[str, Any]:
    out: dict[str, Any] = {"runs": runs, "seed": seed, "classes": {}}
    for label, motion in CLASSES.items():
        per = []
        for k in range(runs):
            per.append(one_run(motion, seed + k))
            progress()
        out["classes"][label] = summarize(per) | {"per_run": per}
    still = out["classes"]["still"]
    for c in out["classes"].values():
        for name in ESTIMATORS:
            if name in c and name in still:
                c[name]["ratio_to_still"] = [c[name]["rmse_eta_arcsec"] / still[name]["rmse_eta_arcsec"],
                                             c[name]["rmse_xi_arcsec"] / still[name]["rmse_xi_arcsec"]]
        if "heading_rms_arcsec" in c and "heading_rms_arcsec" in still:
            c["heading_ratio_to_still"] = c["heading_rms_arcsec"] / still["heading_rms_arcsec"]
    sc = load_scenario(SCENARIO)
    vrw = float(np.mean(sc.imu.accel_vrw_ug_rthz)) * UG
    arw = float(np.mean(sc.imu.gyro_arw_dpsh)) * DPSH
    g = 9.79
    out["limits_arcsec"] = {
        "dov_accelerometer_average": theory.accel_average_floor(vrw, g, sc.time.duration_s) / ARCSEC,
        "heading_gyrocompass": theory.heading_floor(arw, math.radians(sc.site.latitude_deg), 300.0) / ARCSEC,
    }
    return out


def steps(runs: int) -> int:
    return runs * len(CLASSES)


def report(res: dict[str, Any]) -> str:
    n = res["runs"]
    lim = res["limits_arcsec"]
    lines = [f"Moving base: Table 1 scenario, shipped configuration, {n} noise draws (seeds "
             f"{res['seed']}..), the same draws for every class; arcsec", "",
             f"{'class':>27} | {'estimator':>6} {'RMSE eta/xi':>13} {'x still':>11} {'1-sigma':>11} "
             f"{'RMS z':>5} {'max z':>5} {'sound':>5} | {'hdg RMS':>7} {'x':>5} | valid att"]
    for label, c in res["classes"].items():
        first = True
        for name in ESTIMATORS:
            e = c.get(name)
            if e is None:
                continue
            ratio = e.get("ratio_to_still", [math.nan, math.nan])
            mz = e["max_abs_z_valid"]
            h_rms, h_ratio = c.get("heading_rms_arcsec", math.nan), c.get("heading_ratio_to_still", math.nan)
            head = f"{h_rms:7.1f} {h_ratio:5.2f}" if first else " " * 13
            tail = f"{c['valid']:>2}/{c['runs']} {c['attitude_valid']:>2}" if first else ""
            rmse = f"{e['rmse_eta_arcsec']:6.3f}/{e['rmse_xi_arcsec']:6.3f}"
            sig = f"{e['sigma_eta_arcsec']:5.3f}/{e['sigma_xi_arcsec']:5.3f}"
            lines.append(f"{(label if first else ''):>27} | {name:>6} {rmse} {ratio[0]:5.2f}/{ratio[1]:5.2f} "
                         f"{sig} {e['normalised_rms']:5.2f} {(mz if mz is not None else math.nan):5.1f} "
                         f"{e['sound']:>2}/{c['runs']} | {head} | {tail}")
            first = False
        if c["reasons"]:
            lines.append(f"{'':>27}   invalid: " + "; ".join(x[:100] for x in c["reasons"][:3]))
    lines += ["", f"  limits: DOV VRW/(g sqrt(360 s)) = {lim['dov_accelerometer_average']:.3f}\", heading "
                  f"ARW/(omega_ie cos L sqrt(300 s)) = {lim['heading_gyrocompass']:.1f}\"; 'max z': the "
                  "largest |error/1-sigma| among results reported valid; 'x still': RMSE over the still "
                  "base's on the same draws"]
    return "\n".join(lines)
