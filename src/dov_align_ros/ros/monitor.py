"""Live monitor of a running ``alignment_node`` (the demo's third process).

``python -m dov_align_ros.ros.monitor [--sim-config FILE] [--timeout S] [--check-arcsec X]``

Subscribes to ``/diagnostics`` (default QoS) and the ``alignment/*`` outputs (transient-local, so it
may start before or after the node), prints the phase as it changes and a progress line every few
seconds, and once the phase is ``done`` prints attitude, misalignment and DOV (both estimators) with
their 1-sigma beside the simulated truth of ``--sim-config``. It reads numbers (:class:`Readings`): the
published estimates from their topics, the rest from the diagnostics key values, never the status
message. Exit status: 0 when ``done`` was
reached (and, with ``--check-arcsec``, every DOV estimate is within X arcsec of the truth), 1 on a
timeout or a failed check, 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ..core import theory
from ..core.rotations import dcm_to_euler, quat_to_dcm
from ..core.units import ARCSEC


def truth_of(sim_config: str | None) -> dict | None:
    """The simulated truth the alignment should find (``None`` without a config)."""
    if not sim_config:
        return None
    from imu_sim_ros.config import load_sim_config
    from imu_sim_ros.simulator import Simulator

    tr = Simulator(load_sim_config(sim_config)).truth
    lat = math.radians(tr.lat_deg)
    # The alignment levels to the plumb line and finds north from the Earth rate: a DOV alone gives
    # phi = [-xi, eta, eta tan(lat)] (eq. 60; the up term is Laplace's azimuth term) for the Kalman
    # heading; the x/y-gyro lsq heading has its own up term on a tilted base (core.theory).
    phi_u_lsq = theory.lsq_heading_misalignment_from_dov(tr.C_b_n, tr.eta_rad, tr.xi_rad, lat)
    return {
        "pitch_deg": tr.pitch_deg, "roll_deg": tr.roll_deg, "heading_deg": tr.heading_deg,
        "eta_arcsec": tr.eta_rad / ARCSEC, "xi_arcsec": tr.xi_rad / ARCSEC,
        "mis_arcsec": (-tr.xi_rad / ARCSEC, tr.eta_rad / ARCSEC, tr.eta_rad * math.tan(lat) / ARCSEC),
        "phi_u_lsq_heading_arcsec": phi_u_lsq / ARCSEC,
        "q_bn_xyzw": [float(v) for v in tr.q_bn_xyzw],
    }


@dataclass
class Readings:
    """What the monitor shows, as numbers.

    The published estimates come from their topics at full precision (``alignment/attitude``,
    ``alignment/misalignment``, ``alignment/dov``, SI); what only ``/diagnostics`` carries (phase,
    1-sigmas, every estimator's DOV, sample counts) is read from its key values, by key.
    """

    phase: str = "?"
    level: str = ""
    message: str = ""
    q_bn_xyzw: np.ndarray | None = None
    euler_deg: tuple[float, float, float] = (math.nan, math.nan, math.nan)  # pitch, roll, heading
    misalignment_arcsec: np.ndarray = field(default_factory=lambda: np.full(3, math.nan))
    sigma_arcsec: np.ndarray = field(default_factory=lambda: np.full(3, math.nan))  # level E, N, heading
    dov_arcsec: tuple[float, float] = (math.nan, math.nan)  # the published estimator's (eta, xi)
    dov_estimator: str = ""
    heading_estimator: str = ""  # "kalman" or "lsq"
    # every estimator's (eta, xi, eta 1-sigma, xi 1-sigma)
    estimators: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)
    coarse_s: float = math.nan
    fine_s: float = math.nan
    counts: dict[str, str] = field(default_factory=dict)


def _number(values: dict[str, str], key: str) -> float:
    """The number under ``key`` of a diagnostics status (NaN when absent or ``n/a``)."""
    try:
        return float(values[key])
    except (KeyError, ValueError):
        return math.nan


def readings_of(values: dict[str, str], level: str = "", message: str = "", attitude=None,
                misalignment=None, dov=None) -> Readings:
    """Typed readings from the last /diagnostics key values and the last ``alignment/*`` messages."""
    r = Readings(phase=values.get("phase", "?"), level=level, message=message,
                 dov_estimator=values.get("DOV estimator", ""),
                 heading_estimator=values.get("heading estimator", ""),
                 coarse_s=_number(values, "coarse time (s)"), fine_s=_number(values, "fine time (s)"))
    r.sigma_arcsec = np.array([_number(values, f"{k} 1-sigma (arcsec)")
                               for k in ("level E", "level N", "heading")])
    names = sorted({k.split()[1] for k in values if k.startswith("DOV ") and k.endswith(" eta (arcsec)")
                    and len(k.split()) == 4})
    r.estimators = {n: tuple(_number(values, f"DOV {n} {c} (arcsec)")  # type: ignore[misc]
                             for c in ("eta", "xi", "eta 1-sigma", "xi 1-sigma")) for n in names}
    r.counts = {k: values.get(k, "?") for k in ("samples used", "samples rejected", "gaps", "restarts")}
    if attitude is not None:
        q = attitude.quaternion
        r.q_bn_xyzw = np.array([q.x, q.y, q.z, q.w])
        r.euler_deg = tuple(math.degrees(a) for a in dcm_to_euler(quat_to_dcm(r.q_bn_xyzw)))  # type: ignore[assignment]
    else:
        r.euler_deg = (_number(values, "pitch (deg)"), _number(values, "roll (deg)"),
                       _number(values, "heading (deg)"))
    if misalignment is not None:
        v = misalignment.vector
        r.misalignment_arcsec = np.array([v.x, v.y, v.z]) / ARCSEC
    if dov is not None:
        r.dov_arcsec = (dov.vector.x / ARCSEC, dov.vector.y / ARCSEC)
    return r


def progress_line(t: float, r: Readings) -> str:
    parts = [f"[{t:6.1f} s] {r.phase:7s} {r.level:5s}", f"coarse {r.coarse_s:5.1f} s",
             f"fine {r.fine_s:5.1f} s", f"used {r.counts.get('samples used')}",
             f"rejected {r.counts.get('samples rejected')}", f"gaps {r.counts.get('gaps')}"]
    eta, xi = r.dov_arcsec
    if math.isfinite(eta):
        parts.append(f"DOV[{r.dov_estimator}] eta {eta:6.2f}\" xi {xi:6.2f}\"")
    if math.isfinite(r.sigma_arcsec[2]):
        parts.append(f"heading 1-sigma {r.sigma_arcsec[2]:7.1f}\"")
    if r.level == "ERROR":
        parts.append(f"({r.message})")
    return "  ".join(parts)


def final_report(r: Readings, truth: dict | None) -> tuple[str, dict]:
    """The end-of-run table, and {estimator: (d_eta, d_xi)} arcsec errors against the truth."""
    rows = [f"{'':28s} {'estimate':>14s} {'1-sigma':>10s} {'truth':>12s}"]

    def row(name, est, sig, tru, fmt="{:14.4f}"):
        e = fmt.format(est) if est is not None and math.isfinite(est) else f"{'n/a':>14s}"
        s = f"{sig:10.3f}" if sig is not None and math.isfinite(sig) else f"{'':>10s}"
        t = f"{tru:12.4f}" if tru is not None else f"{'':>12s}"
        rows.append(f"{name:28s} {e} {s} {t}")

    tr = truth or {}
    sig_e, sig_n, sig_u = (float(v) for v in r.sigma_arcsec)
    rows.append("attitude of the base b -> ENU (1-sigma in arcsec)")
    for name, value, sig in zip(("pitch", "roll", "heading"), r.euler_deg, (sig_e, sig_n, sig_u)):
        row(f"  {name} (deg)", value, sig, tr.get(f"{name}_deg"), "{:14.6f}")
    if r.q_bn_xyzw is not None:
        rows.append("  quaternion xyzw  " + " ".join(f"{v:+.8f}" for v in r.q_bn_xyzw))
        if truth:
            rows.append("  truth            " + " ".join(f"{v:+.8f}" for v in truth["q_bn_xyzw"]))
    mis_t = list(tr.get("mis_arcsec", (None, None, None)))
    if r.heading_estimator == "lsq" and "phi_u_lsq_heading_arcsec" in tr:
        mis_t[2] = tr["phi_u_lsq_heading_arcsec"]
        rows.append("misalignment against the reference, arcsec (truth: the DOV's share, eq. 60; phi_U of "
                    "the lsq heading)")
    else:
        rows.append("misalignment against the reference, arcsec (truth: the DOV's share, eq. 60)")
    for i, (axis, sig) in enumerate((("E", sig_e), ("N", sig_n), ("U", sig_u))):
        row(f"  phi_{axis}", float(r.misalignment_arcsec[i]), sig, mis_t[i])
    rows.append("deflection of the vertical, arcsec")
    errors: dict[str, tuple[float, float]] = {}
    for name, (eta, xi, s_eta, s_xi) in r.estimators.items():
        if name == r.dov_estimator and math.isfinite(r.dov_arcsec[0]):
            eta, xi = r.dov_arcsec  # the published one, at full precision
        tag = f"{name}{' (published)' if name == r.dov_estimator else ''}"
        row(f"  eta  {tag}", eta, s_eta, tr.get("eta_arcsec"))
        row(f"  xi   {tag}", xi, s_xi, tr.get("xi_arcsec"))
        if truth:
            errors[name] = (eta - truth["eta_arcsec"], xi - truth["xi_arcsec"])
    c = r.counts
    rows.append(f"samples used {c.get('samples used')}, rejected {c.get('samples rejected')}, "
                f"gaps {c.get('gaps')}, restarts {c.get('restarts')}")
    return "\n".join(rows), errors


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dov_align_ros.ros.monitor",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--sim-config", help="simulator YAML whose truth is printed beside the estimates")
    ap.add_argument("--timeout", type=float, default=600.0, help="give up after this many wall seconds")
    ap.add_argument("--check-arcsec", type=float, default=None,
                    help="fail unless every DOV estimate is within this many arcsec of the truth")
    ap.add_argument("--period", type=float, default=5.0, help="seconds between progress lines")
    args = ap.parse_args(argv)
    if args.timeout <= 0 or args.period <= 0:
        print("monitor: error: --timeout and --period must be positive", file=sys.stderr)
        return 2
    try:
        truth = truth_of(args.sim_config)
    except Exception as exc:  # ConfigError, OSError
        print(f"monitor: error: {exc}", file=sys.stderr)
        return 2

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from .diagnostics import STATUS_NAME, level_name, status_values

    rclpy.init(args=None)
    node = rclpy.create_node("dov_align_monitor")
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    state: dict = {"values": None, "level": "", "message": "", "att": None, "mis": None, "dov": None}

    def readings(st: dict) -> Readings:
        return readings_of(st["values"], st["level"], st["message"], st["att"], st["mis"], st["dov"])

    def on_diag(arr) -> None:
        for st in arr.status:
            if st.name == STATUS_NAME:
                state["values"], state["level"], state["message"] = status_values(st), level_name(st.level), \
                    st.message

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, QoSProfile(depth=10))
    node.create_subscription(QuaternionStamped, "alignment/attitude", lambda m: state.__setitem__("att", m),
                             latched)
    node.create_subscription(Vector3Stamped, "alignment/misalignment",
                             lambda m: state.__setitem__("mis", m), latched)
    node.create_subscription(Vector3Stamped, "alignment/dov", lambda m: state.__setitem__("dov", m), latched)
    t0 = time.monotonic()
    last_print, phase = -1e9, None
    status = 1
    try:
        print("monitor: waiting for alignment_node on /diagnostics", flush=True)
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.1)
            now = time.monotonic() - t0
            if state["values"] is not None:
                r = readings(state)
                if r.phase != phase or now - last_print >= args.period:
                    if r.phase != phase and phase is not None:
                        print(f"monitor: phase {phase} -> {r.phase}", flush=True)
                    phase = r.phase
                    last_print = now
                    print(progress_line(now, r), flush=True)
                if phase == "done":
                    end = time.monotonic() + 1.0  # the final values on the latched topics
                    while time.monotonic() < end:
                        rclpy.spin_once(node, timeout_sec=0.05)
                    table, errors = final_report(readings(state), truth)
                    status = 0  # before the print: a Ctrl-C once the report is out is not a failure
                    print("\nfinal alignment\n" + table, flush=True)
                    if args.check_arcsec is not None and truth is not None:
                        bad = {n: e for n, e in errors.items()
                               if not (abs(e[0]) <= args.check_arcsec and abs(e[1]) <= args.check_arcsec)}
                        if bad or not errors:
                            print(f"monitor: DOV check failed (tolerance {args.check_arcsec}\"): "
                                  f"{bad or 'none'}", flush=True)
                            status = 1
                        else:
                            print(f"monitor: every DOV estimate within {args.check_arcsec}\" of the truth",
                                  flush=True)
                    break
            if now > args.timeout:
                print(f"monitor: error: no final alignment within {args.timeout:.0f} s "
                      f"(last phase {phase})", flush=True)
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # status stays 1 unless the final report was out (then 0: Ctrl-C after the job is done)
    finally:
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not break the clean-up
        node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == "__main__":
    sys.exit(main())
