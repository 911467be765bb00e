"""Live monitor of a running ``alignment_node`` (the demo's third process).

``python -m dov_align_ros.ros.monitor [--sim-config FILE] [--timeout S] [--check-arcsec X]``

Subscribes to ``/diagnostics`` (default QoS) and the ``alignment/*`` outputs (transient-local, so it
may start before or after the node), prints the phase as it changes and a progress line every few
seconds, and once the phase is ``done`` prints attitude, misalignment and DOV (both estimators) with
their 1-sigma beside the simulated truth of ``--sim-config``. Exit status: 0 when ``done`` was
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

ARCSEC = math.pi / 180.0 / 3600.0


def truth_of(sim_config: str | None) -> dict | None:
    """The simulated truth the alignment should find (``None`` without a config)."""
    if not sim_config:
        return None
    from imu_sim_ros.config import load_sim_config
    from imu_sim_ros.simulator import Simulator

    tr = Simulator(load_sim_config(sim_config)).truth
    lat = math.radians(tr.lat_deg)
    # The alignment levels to the plumb line and finds north from the Earth rate: a DOV alone gives
    # phi = [-xi, eta, eta tan(lat)] (eq. 60; the up term is Laplace's azimuth term).
    return {
        "pitch_deg": tr.pitch_deg, "roll_deg": tr.roll_deg, "heading_deg": tr.heading_deg,
        "eta_arcsec": tr.eta_rad / ARCSEC, "xi_arcsec": tr.xi_rad / ARCSEC,
        "mis_arcsec": (-tr.xi_rad / ARCSEC, tr.eta_rad / ARCSEC, tr.eta_rad * math.tan(lat) / ARCSEC),
        "q_bn_xyzw": [float(v) for v in tr.q_bn_xyzw],
    }


def _f(values: dict, key: str) -> float:
    try:
        return float(values.get(key, "nan"))
    except ValueError:
        return math.nan


def progress_line(t: float, values: dict, level: str, message: str) -> str:
    parts = [f"[{t:6.1f} s] {values.get('phase', '?'):7s} {level:5s}",
             f"coarse {_f(values, 'coarse time (s)'):5.1f} s", f"fine {_f(values, 'fine time (s)'):5.1f} s",
             f"used {values.get('samples used', '?')}", f"rejected {values.get('samples rejected', '?')}",
             f"gaps {values.get('gaps', '?')}"]
    eta, xi = _f(values, "DOV eta (arcsec)"), _f(values, "DOV xi (arcsec)")
    if math.isfinite(eta):
        parts.append(f"DOV[{values.get('DOV estimator')}] eta {eta:6.2f}\" xi {xi:6.2f}\"")
    hs = _f(values, "heading 1-sigma (arcsec)")
    if math.isfinite(hs):
        parts.append(f"heading 1-sigma {hs:7.1f}\"")
    if level == "ERROR":
        parts.append(f"({message})")
    return "  ".join(parts)


def final_report(values: dict, truth: dict | None, attitude=None, misalignment=None) -> tuple[str, dict]:
    """The end-of-run table, and {estimator: (d_eta, d_xi)} arcsec errors against the truth."""
    rows = [f"{'':28s} {'estimate':>14s} {'1-sigma':>10s} {'truth':>12s}"]

    def row(name, est, sig, tru, fmt="{:14.4f}"):
        e = fmt.format(est) if est is not None and math.isfinite(est) else f"{'n/a':>14s}"
        s = f"{sig:10.3f}" if sig is not None and math.isfinite(sig) else f"{'':>10s}"
        t = f"{tru:12.4f}" if tru is not None else f"{'':>12s}"
        rows.append(f"{name:28s} {e} {s} {t}")

    tr = truth or {}
    lvl_e, lvl_n = _f(values, "level E 1-sigma (arcsec)"), _f(values, "level N 1-sigma (arcsec)")
    hdg_s = _f(values, "heading 1-sigma (arcsec)")
    rows.append("attitude of the base b -> ENU (1-sigma in arcsec)")
    row("  pitch (deg)", _f(values, "pitch (deg)"), lvl_e, tr.get("pitch_deg"), "{:14.6f}")
    row("  roll (deg)", _f(values, "roll (deg)"), lvl_n, tr.get("roll_deg"), "{:14.6f}")
    row("  heading (deg)", _f(values, "heading (deg)"), hdg_s, tr.get("heading_deg"), "{:14.6f}")
    if attitude is not None:
        q = attitude.quaternion
        rows.append(f"  quaternion xyzw  {q.x:+.8f} {q.y:+.8f} {q.z:+.8f} {q.w:+.8f}")
        if truth:
            qt = truth["q_bn_xyzw"]
            rows.append(f"  truth            {qt[0]:+.8f} {qt[1]:+.8f} {qt[2]:+.8f} {qt[3]:+.8f}")
    rows.append("misalignment against the reference, arcsec (truth: the DOV's share, eq. 60)")
    mis_t = tr.get("mis_arcsec", (None, None, None))
    for i, (axis, sig) in enumerate((("E", lvl_e), ("N", lvl_n), ("U", hdg_s))):
        row(f"  phi_{axis}", _f(values, f"misalignment {axis} (arcsec)"), sig, mis_t[i])
    rows.append("deflection of the vertical, arcsec")
    errors: dict[str, tuple[float, float]] = {}
    names = sorted({k.split()[1] for k in values if k.startswith("DOV ") and k.endswith("eta (arcsec)")
                    and len(k.split()) == 4})
    primary = values.get("DOV estimator", "")
    for name in names:
        eta, xi = _f(values, f"DOV {name} eta (arcsec)"), _f(values, f"DOV {name} xi (arcsec)")
        tag = f"{name}{' (published)' if name == primary else ''}"
        row(f"  eta  {tag}", eta, _f(values, f"DOV {name} eta 1-sigma (arcsec)"), tr.get("eta_arcsec"))
        row(f"  xi   {tag}", xi, _f(values, f"DOV {name} xi 1-sigma (arcsec)"), tr.get("xi_arcsec"))
        if truth:
            errors[name] = (eta - truth["eta_arcsec"], xi - truth["xi_arcsec"])
    rows.append(f"samples used {values.get('samples used')}, rejected {values.get('samples rejected')}, "
                f"gaps {values.get('gaps')}, restarts {values.get('restarts')}")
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
            v = state["values"]
            if v is not None:
                if v.get("phase") != phase or now - last_print >= args.period:
                    if v.get("phase") != phase and phase is not None:
                        print(f"monitor: phase {phase} -> {v.get('phase')}", flush=True)
                    phase = v.get("phase")
                    last_print = now
                    print(progress_line(now, v, state["level"], state["message"]), flush=True)
                if phase == "done":
                    end = time.monotonic() + 1.0  # the final values on the latched topics
                    while time.monotonic() < end:
                        rclpy.spin_once(node, timeout_sec=0.05)
                    table, errors = final_report(state["values"], truth, state["att"], state["mis"])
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
