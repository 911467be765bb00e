#!/usr/bin/env python3
"""Benchmark (not a test): this project's alignment beside PSINS aligni0 + alignvn on a moving base.

For each motion class and seed, simulates config/sim_table1.yaml (Table 1 sensors, 100 Hz, the table
still for 60 s then turning at 12 deg/s) with the class's ``motion:`` section, runs this project's full
streaming path (core.stream.AlignmentStream fed message by message, joint k then IMU k, as
``dov-align replay`` feeds a bag; config/alignment.yaml; site and reference attitude from the truth),
and exports the same samples to PSINS, aligned under Octave by bench/psins_align.m:
PSINS ``aligni0`` (inertial-frame coarse) over t <= --psins-coarse-s, then ``alignvn`` (12-state
Kalman filter, zero-velocity measurement) over the rest, both unmodified.

Conversions (our samples -> PSINS ``imu = [wm vm t]``):
- PSINS's body frame is our IMU frame p (right-front-up at theta = 0, turning with the table); its
  navigation frame is ENU like ours, so no axis is permuted or negated. PSINS gets no encoder angle.
- Our samples are instantaneous rates omega_ip^p (rad/s) and specific forces f^p (m/s^2) at t_k; the
  increments over (t_{k-1}, t_k] are the trapezoid wm_k = (omega_{k-1} + omega_k) dt / 2,
  vm_k = (f_{k-1} + f_k) dt / 2, stamped t_k (N samples give N-1 increments; PSINS's own cnscl adds
  its two-subsample coning and sculling terms).
- PSINS's Earth rate is set to the simulator's (glvf's wie argument) and, unless --psins-gravity own,
  glv.g0 is scaled so that PSINS's earth(pos) gives the simulator's gravity at the site (paper eq. 2;
  PSINS's own normal gravity is 15 ug smaller at 34 N, a z-accelerometer error that leaks into the
  level by about tan(10 deg) x 15 ug = 0.5").
- PSINS's attitude [pitch roll yaw] has Cnb = Rz(yaw) Rx(pitch) Ry(roll), yaw counter-clockwise:
  our C_p^n (heading = -yaw). Its final C_p^n' (at the last alignvn step t_end) is compared with the
  true C_p^n(t_end) = C_b^n(t_end) Rz(theta(t_end)): C_p^n' = (I - [phi x]) C_p^n gives the misalignment
  phi, and eq. 60 its DOV: eta = phi_N, xi = -phi_E (../shared/spec/interfaces.md). Its heading error is
  the Euler heading of C_b^n' = C_p^n' C_b^p(t_end) (true table angle) minus the true base heading at
  t_end. Ours: the published DOV of each estimator (res.dov) minus the truth, and the published heading
  minus the reference attitude's (the base's mean attitude, before a bump if there is one).

Run: ``PYTHONPATH=src .venv/bin/python bench/psins_compare.py --psins /path/to/PSINS [--seeds 10]``
(Octave on PATH or --octave; a PSINS checkout with base/align/alignvn.m).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from dov_align_ros.core.config import AlignmentConfig  # noqa: E402
from dov_align_ros.core.stream import AlignmentStream  # noqa: E402
from dov_align_ros.offline.jsonio import write_json_atomic  # noqa: E402
from dov_align_ros.offline.replay import load_params_file  # noqa: E402
from imu_sim_ros.config import load_sim_config  # noqa: E402
from imu_sim_ros.simulator import SampleBlock, Simulator  # noqa: E402

ARCSEC = math.pi / 180.0 / 3600.0
ESTIMATORS = ("lsq", "kalman")


def _motion_of(config_name: str, drop: tuple[str, ...] = ()) -> dict[str, Any]:
    motion = dict(yaml.safe_load((ROOT / "config" / config_name).read_text())["motion"])
    for key in drop:
        motion.pop(key, None)
    return motion


PSINS_DEMO_SWAY = [  # as config/sim_sway.yaml
    {"axis": "pitch", "amplitude_deg": 5.0, "period_s": 15.0},
    {"axis": "roll", "amplitude_deg": 3.0, "period_s": 12.0},
    {"axis": "yaw", "amplitude_deg": 2.0, "period_s": 30.0},
]


def motion_classes() -> dict[str, dict[str, Any]]:
    """The ``motion:`` section of each class (over config/sim_table1.yaml)."""
    return {
        "static": {},
        "gentle_sway": {"sway": [{"axis": "pitch", "amplitude_deg": 30.0 / 3600.0, "period_s": 8.0},
                                 {"axis": "roll", "amplitude_deg": 20.0 / 3600.0, "period_s": 6.0}]},
        "psins_sway": {"sway": PSINS_DEMO_SWAY},
        "psins_sway_lever": {"sway": PSINS_DEMO_SWAY, "lever_arm_m": [0.0, 0.0, 1.0]},
        "boat_angular": _motion_of("sim_boat.yaml", drop=("translation",)),
        "vibration": _motion_of("sim_vibration.yaml"),
        "bump": _motion_of("sim_bump.yaml"),
    }


# --- this project ------------------------------------------------------------------------------
def run_ours(sim: Simulator, blk: SampleBlock, cfg: AlignmentConfig, process_every: int = 1000):
    """core.stream fed one message at a time, joint k then IMU k (as replay feeds a bag); (result, s)."""
    tr = sim.truth
    t0 = time.perf_counter()
    stream = AlignmentStream(cfg)
    stream.set_site(tr.lat_deg, tr.lon_deg, tr.h_m)
    stream.set_reference(tr.q_bn_xyzw)
    omega, force, theta = blk.omega_p.tolist(), blk.f_p.tolist(), blk.theta.tolist()
    names = ["turntable"]
    for k, stamp in enumerate(blk.stamp_ns.tolist()):
        stream.add_joint(stamp, names, [theta[k]])
        stream.add_imu(stamp, omega[k], force[k], "imu_link")
        if k % process_every == 0:
            stream.process()
    res = stream.finish()
    return res, time.perf_counter() - t0


def wrap_arcsec(d_deg: float) -> float:
    return ((d_deg + 180.0) % 360.0 - 180.0) * 3600.0


def ours_errors(sim: Simulator, res) -> dict[str, Any]:
    tr = sim.truth
    out: dict[str, Any] = {"valid": bool(res.valid), "attitude_valid": bool(res.attitude_valid),
                           "invalid_reasons": list(res.invalid_reasons),
                           "heading_estimator": res.heading_estimator,
                           "heading_err_arcsec": wrap_arcsec(res.heading_deg - tr.heading_deg),
                           "phi_up_arcsec": (float(res.misalignment_rad[2]) / ARCSEC
                                             if res.misalignment_rad is not None else math.nan)}
    for name in ESTIMATORS:
        d = res.dov.get(name)
        if d is None:
            out[name] = None
            continue
        out[name] = {"eta_err_arcsec": (d.eta_rad - tr.eta_rad) / ARCSEC,
                     "xi_err_arcsec": (d.xi_rad - tr.xi_rad) / ARCSEC,
                     "eta_sigma_arcsec": d.eta_sigma_rad / ARCSEC, "xi_sigma_arcsec": d.xi_sigma_rad / ARCSEC,
                     "valid": name not in res.estimator_reasons}
    return out


# --- PSINS -------------------------------------------------------------------------------------
def psins_increments(blk: SampleBlock) -> np.ndarray:
    """PSINS imu rows [wm vm t]: trapezoid increments of the instantaneous samples over (t_{k-1}, t_k]."""
    dt = np.diff(blk.t_s)[:, None]
    wm = 0.5 * (blk.omega_p[:-1] + blk.omega_p[1:]) * dt
    vm = 0.5 * (blk.f_p[:-1] + blk.f_p[1:]) * dt
    return np.column_stack([wm, vm, blk.t_s[1:]])


def check_psins(psins: Path, octave: str) -> str | None:
    """None when PSINS and Octave are usable, else the reason."""
    need = [psins / "base" / "align" / "alignvn.m", psins / "base" / "align" / "aligni0.m",
            psins / "base" / "glvf.m"]
    missing = [str(p) for p in need if not p.is_file()]
    if missing:
        return f"--psins {psins} is not a PSINS checkout (missing {', '.join(missing)})"
    if shutil.which(octave) is None:
        return f"Octave not found ({octave!r}; install it, e.g. apt-get install octave, or give --octave)"
    return None


def octave_struct(settings: dict[str, Any]) -> str:
    def val(v: Any) -> str:
        if isinstance(v, (list, tuple, np.ndarray)):
            return "[" + "; ".join(f"{float(x):.17g}" for x in v) + "]"
        return f"{float(v):.17g}" if math.isfinite(float(v)) else "NaN"
    return "struct(" + ", ".join(f"'{k}', {val(v)}" for k, v in settings.items()) + ")"


class PsinsJob:
    """One class's PSINS runs: Octave on bench/psins_align.m over a manifest, in the background."""

    def __init__(self, octave: str, psins: Path, manifest: Path, settings: dict[str, Any]) -> None:
        expr = (f"addpath('{ROOT / 'bench'}'); "
                f"psins_align('{psins}', '{manifest}', {octave_struct(settings)});")
        self.log = manifest.with_suffix(".log")
        self._log_fh = self.log.open("w")
        self.t0 = time.perf_counter()
        self.proc = subprocess.Popen([octave, "--no-gui", "--no-window-system", "--quiet", "--norc",
                                      "--eval", expr], stdout=self._log_fh, stderr=subprocess.STDOUT)

    def wait(self) -> float:
        """Waits for Octave; its wall time (s). RuntimeError with its output when it failed."""
        code = self.proc.wait()
        wall = time.perf_counter() - self.t0
        self._log_fh.close()
        if code != 0:
            raise RuntimeError(f"octave failed ({code}):\n{self.log.read_text()[-4000:]}")
        return wall


def read_psins_output(path: Path) -> dict[str, np.ndarray]:
    out = {}
    for line in path.read_text().splitlines():
        key, *vals = line.split()
        out[key] = np.array([float(v) for v in vals])
    return out


def psins_errors(sim: Simulator, out: dict[str, np.ndarray]) -> dict[str, Any]:
    """Eq. 60 DOV and heading error of PSINS's final C_p^n' against the truth at its instant."""
    tr = sim.truth
    t_end = float(out["t_end"][0])
    C_pn_est = out["Cnb"].reshape(3, 3)
    C_pn = sim.truth_C_p_n(t_end)[0]
    C_bn = sim.base_C_b_n(t_end)[0]
    # C_p^n' = (I - [phi x]) C_p^n: C_p^n C_p^n'^T = exp([phi x])
    phi = Rotation.from_matrix(C_pn @ C_pn_est.T).as_rotvec()
    C_bn_est = C_pn_est @ (C_bn.T @ C_pn).T
    heading = math.degrees(math.atan2(C_bn_est[0, 1], C_bn_est[1, 1]))
    heading_true = math.degrees(math.atan2(C_bn[0, 1], C_bn[1, 1]))
    C_pn_c = Rotation.from_euler("ZXY", [out["att_coarse"][2], out["att_coarse"][0],
                                         out["att_coarse"][1]]).as_matrix()
    phi_c = Rotation.from_matrix(sim.truth_C_p_n(float(out["t_coarse"][0]))[0] @ C_pn_c.T).as_rotvec()
    return {"eta_err_arcsec": phi[1] / ARCSEC - tr.eta_rad / ARCSEC,
            "xi_err_arcsec": -phi[0] / ARCSEC - tr.xi_rad / ARCSEC,
            "heading_err_arcsec": wrap_arcsec(heading - heading_true),
            "phi_arcsec": [float(v) / ARCSEC for v in phi],
            "coarse_phi_arcsec": [float(v) / ARCSEC for v in phi_c],
            "t_end_s": t_end, "wall_s": float(out["wall_coarse_s"][0] + out["wall_fine_s"][0]),
            "gravity_mps2": float(out["gravity_mps2"][0])}


# --- statistics and the table --------------------------------------------------------------------
def _rms(x: list[float]) -> float:
    a = np.asarray([v for v in x if v is not None and math.isfinite(v)], dtype=float)
    return float(np.sqrt(np.mean(a * a))) if a.size else math.nan


def _mean(x: list[float]) -> float:
    a = np.asarray([v for v in x if v is not None and math.isfinite(v)], dtype=float)
    return float(np.mean(a)) if a.size else math.nan


def summarize(runs: list[dict[str, Any]]) -> dict[str, Any]:
    s: dict[str, Any] = {"n": len(runs)}
    for name in ESTIMATORS:
        rows = [r["ours"][name] for r in runs if r["ours"][name] is not None]
        s[name] = {"eta_rmse_arcsec": _rms([r["eta_err_arcsec"] for r in rows]),
                   "xi_rmse_arcsec": _rms([r["xi_err_arcsec"] for r in rows]),
                   "eta_mean_arcsec": _mean([r["eta_err_arcsec"] for r in rows]),
                   "xi_mean_arcsec": _mean([r["xi_err_arcsec"] for r in rows]),
                   "n": len(rows), "valid": sum(bool(r["valid"]) for r in rows)}
    hd = [r["ours"]["heading_err_arcsec"] for r in runs]
    s["ours_heading"] = {"rms_arcsec": _rms(hd), "mean_arcsec": _mean(hd),
                         "valid": sum(r["ours"]["valid"] for r in runs),
                         "attitude_valid": sum(r["ours"]["attitude_valid"] for r in runs),
                         "estimators": sorted({str(r["ours"]["heading_estimator"]) for r in runs})}
    s["ours_wall_s"] = _mean([r["ours_wall_s"] for r in runs])
    ps = [r["psins"] for r in runs]
    s["psins"] = {"eta_rmse_arcsec": _rms([p["eta_err_arcsec"] for p in ps]),
                  "xi_rmse_arcsec": _rms([p["xi_err_arcsec"] for p in ps]),
                  "eta_mean_arcsec": _mean([p["eta_err_arcsec"] for p in ps]),
                  "xi_mean_arcsec": _mean([p["xi_err_arcsec"] for p in ps]),
                  "heading_rms_arcsec": _rms([p["heading_err_arcsec"] for p in ps]),
                  "heading_mean_arcsec": _mean([p["heading_err_arcsec"] for p in ps]),
                  "wall_s": _mean([p["wall_s"] for p in ps])}
    return s


def print_class(name: str, s: dict[str, Any]) -> None:
    print(f"\n{name}  (N={s['n']})")
    print(f"  {'':14} {'eta RMSE':>9} {'xi RMSE':>9} {'eta mean':>9} {'xi mean':>9} "
          f"{'head RMS':>9} {'head mean':>9} {'wall/run':>9}  valid")
    oh = s["ours_heading"]
    for est in ESTIMATORS:
        e = s[est]
        print(f"  {'ours ' + est:14} {e['eta_rmse_arcsec']:8.3f}\" {e['xi_rmse_arcsec']:8.3f}\" "
              f"{e['eta_mean_arcsec']:8.3f}\" {e['xi_mean_arcsec']:8.3f}\" {'':9} {'':9} {'':9}  "
              f"{e['valid']}/{e['n']}")
    print(f"  {'ours heading':14} {'':9} {'':9} {'':9} {'':9} {oh['rms_arcsec']:8.2f}\" "
          f"{oh['mean_arcsec']:8.2f}\" {s['ours_wall_s']:8.1f}s  result {oh['valid']}/{s['n']}, "
          f"attitude {oh['attitude_valid']}/{s['n']} ({'/'.join(oh['estimators'])})")
    p = s["psins"]
    print(f"  {'PSINS':14} {p['eta_rmse_arcsec']:8.3f}\" {p['xi_rmse_arcsec']:8.3f}\" "
          f"{p['eta_mean_arcsec']:8.3f}\" {p['xi_mean_arcsec']:8.3f}\" {p['heading_rms_arcsec']:8.2f}\" "
          f"{p['heading_mean_arcsec']:8.2f}\" {p['wall_s']:8.1f}s")


def print_summary(summaries: dict[str, dict[str, Any]]) -> None:
    print("\nsummary: DOV RMSE eta/xi (arcsec), heading RMS (arcsec), wall s per run")
    print(f"  {'class':17} {'ours lsq':>13} {'ours kalman':>13} {'PSINS':>13} {'head ours':>9} "
          f"{'head PSINS':>10} {'wall ours':>9} {'wall PSINS':>10}")
    for name, s in summaries.items():
        lsq, kal, p = s["lsq"], s["kalman"], s["psins"]
        print(f"  {name:17} {lsq['eta_rmse_arcsec']:6.3f}/{lsq['xi_rmse_arcsec']:<6.3f} "
              f"{kal['eta_rmse_arcsec']:6.3f}/{kal['xi_rmse_arcsec']:<6.3f} "
              f"{p['eta_rmse_arcsec']:6.3f}/{p['xi_rmse_arcsec']:<6.3f} "
              f"{s['ours_heading']['rms_arcsec']:9.2f} {p['heading_rms_arcsec']:10.2f} "
              f"{s['ours_wall_s']:9.1f} {p['wall_s']:10.1f}")


def ours_class(name: str, sim_cfg, seeds: int, cfg_align: AlignmentConfig,
               work: Path) -> tuple[list[dict[str, Any]], list[tuple[Simulator, Path]]]:
    """Our alignment of seeds 1..N of one class, each run's samples exported to <work>/<name>_<seed>.bin."""
    runs, sims = [], []
    for seed in range(1, seeds + 1):
        sim = Simulator(sim_cfg, seed=seed)
        blk = sim.all_samples()
        res, wall = run_ours(sim, blk, cfg_align)
        psins_increments(blk).astype("<f8").tofile(work / f"{name}_{seed}.bin")
        runs.append({"seed": seed, "ours": ours_errors(sim, res), "ours_wall_s": wall})
        sims.append((sim, work / f"{name}_{seed}.txt"))
        o = runs[-1]["ours"]
        print(f"[{name} seed {seed}] ours {wall:.1f} s: lsq {_fmt_dov(o['lsq'])} kalman "
              f"{_fmt_dov(o['kalman'])} heading {o['heading_err_arcsec']:+.2f}\" valid {o['valid']}",
              flush=True)
    return runs, sims


def _fmt_dov(e: dict[str, Any] | None) -> str:
    return f"{e['eta_err_arcsec']:+.3f}/{e['xi_err_arcsec']:+.3f}\"" if e else "none"


def psins_settings(sim: Simulator, args: argparse.Namespace) -> dict[str, Any]:
    """The settings struct of bench/psins_align.m: site, Earth rate, gravity, windows, sensor model."""
    tr, imu = sim.truth, sim.cfg.imu
    return {"pos": [math.radians(tr.lat_deg), math.radians(tr.lon_deg), tr.h_m],
            "wie": float(np.linalg.norm(tr.omega_ie_n)),
            "g": tr.g_mps2 if args.psins_gravity == "sim" else math.nan,
            "coarse_s": args.psins_coarse_s,
            "imuerr": [imu.gyro_drift_dph[0], imu.accel_bias_ug[0], imu.gyro_arw_dpsh[0],
                       imu.accel_vrw_ug_rthz[0]],
            "wvn": args.psins_wvn, "phi0_arcsec": list(args.psins_phi0_arcsec)}


@contextlib.contextmanager
def _stop_on_exit(pending: list):
    """Terminates the Octave processes still running when the benchmark stops early."""
    try:
        yield
    finally:
        for entry in pending:
            if entry[1].proc.poll() is None:
                entry[1].proc.terminate()
                entry[1].proc.wait()


# --- main --------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--psins", required=True, type=Path, help="a PSINS toolbox checkout (with base/)")
    ap.add_argument("--octave", default="octave", help="Octave executable (default: octave on PATH)")
    ap.add_argument("--seeds", type=int, default=10, help="noise draws per class, seeds 1..N (default 10)")
    classes = motion_classes()
    ap.add_argument("--classes", nargs="+", choices=list(classes), default=list(classes),
                    help="motion classes (default: all)")
    ap.add_argument("--params-file", type=Path, default=ROOT / "config" / "alignment.yaml",
                    help="this project's alignment parameters (default config/alignment.yaml)")
    ap.add_argument("--psins-coarse-s", type=float, default=60.0,
                    help="aligni0 over t <= this, alignvn over the rest (default 60: the table's rest; "
                         "alignvn then covers this project's fine window, 60-360 s)")
    ap.add_argument("--psins-wvn", type=float, default=0.01,
                    help="alignvn velocity measurement noise, m/s (default 0.01, as PSINS's sway demo)")
    ap.add_argument("--psins-phi0-arcsec", type=float, nargs=3, default=(600.0, 600.0, 3600.0),
                    metavar=("E", "N", "U"),
                    help="alignvn initial misalignment 1-sigma (default 600 600 3600)")
    ap.add_argument("--psins-gravity", choices=("sim", "own"), default="sim",
                    help="sim: PSINS's gravity scaled to the simulator's at the site (default); own: PSINS's")
    ap.add_argument("--jobs", type=int, default=1,
                    help="Octave processes at a time (default 1; each overlaps our next class anyway)")
    ap.add_argument("--no-noise", action="store_true",
                    help="sensor noise off (biases and drifts stay): a check of the conversions")
    ap.add_argument("--json", type=Path, help="write every run and the summaries as JSON")
    ap.add_argument("--keep", type=Path, help="keep the exported PSINS files in this folder")
    args = ap.parse_args(argv)
    psins = args.psins.expanduser().resolve()
    why = check_psins(psins, args.octave)
    if why:
        print(f"psins_compare: error: {why}", file=sys.stderr)
        return 2
    if args.seeds < 1 or args.jobs < 1:
        print("psins_compare: error: --seeds and --jobs must be at least 1", file=sys.stderr)
        return 2
    cfg_align = AlignmentConfig.from_params(load_params_file(args.params_file).alignment)
    table1 = ROOT / "config" / "sim_table1.yaml"
    summaries: dict[str, dict[str, Any]] = {}
    all_runs: dict[str, list[dict[str, Any]]] = {}
    pending: list[tuple[str, PsinsJob, list[dict[str, Any]], list[tuple[Simulator, Path]]]] = []

    def collect(name: str, job: PsinsJob, runs: list[dict[str, Any]],
                sims: list[tuple[Simulator, Path]]) -> None:
        octave_wall = job.wait()
        for run, (sim, outp) in zip(runs, sims):
            run["psins"] = psins_errors(sim, read_psins_output(outp))
            p = run["psins"]
            print(f"[{name} seed {run['seed']}] PSINS {p['wall_s']:.1f} s: "
                  f"{p['eta_err_arcsec']:+.3f}/{p['xi_err_arcsec']:+.3f}\" heading "
                  f"{p['heading_err_arcsec']:+.2f}\" (coarse phi "
                  + " ".join(f"{v:.0f}" for v in p["coarse_phi_arcsec"]) + "\")", flush=True)
        summaries[name] = summarize(runs)
        summaries[name]["octave_process_wall_s"] = octave_wall
        all_runs[name] = runs
        print_class(name, summaries[name])

    with tempfile.TemporaryDirectory(prefix="psins_cmp_") as tmp, _stop_on_exit(pending):
        work = args.keep if args.keep else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        for name in args.classes:
            sim_cfg = load_sim_config(table1, {"motion": classes[name], "imu": {"noise": not args.no_noise}})
            runs, sims = ours_class(name, sim_cfg, args.seeds, cfg_align, work)
            manifest = work / f"{name}_manifest.txt"
            manifest.write_text("".join(f"{outp.with_suffix('.bin')} {outp}\n" for _, outp in sims))
            while len(pending) >= args.jobs:
                collect(*pending.pop(0))
            settings = psins_settings(sims[0][0], args)
            pending.append((name, PsinsJob(args.octave, psins, manifest, settings), runs, sims))
        while pending:
            collect(*pending.pop(0))
    print_summary(summaries)
    if args.json:
        write_json_atomic(args.json, {
            "settings": {"seeds": args.seeds, "params_file": str(args.params_file),
                         "psins": str(psins), "psins_coarse_s": args.psins_coarse_s,
                         "psins_wvn_mps": args.psins_wvn, "psins_phi0_arcsec": list(args.psins_phi0_arcsec),
                         "psins_gravity": args.psins_gravity, "noise": not args.no_noise,
                         "motion": {n: classes[n] for n in args.classes}},
            "summary": summaries, "runs": all_runs})
    return 0


if __name__ == "__main__":
    sys.exit(main())
