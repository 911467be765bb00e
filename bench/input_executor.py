"""Benchmark (not a test): the node's CPU per input mode at 1 kHz under load, side by side in one run.

    PYTHONPATH=src .venv/bin/python bench/input_executor.py [--rounds 4] [--duration 20] [--busy 2]
        [--modes waitset,events,executor] [--rate 1000] [--json FILE]

For each round, for each input mode (``DOV_ALIGN_INPUT``, see ros/input_pump.py; the order rotates
from round to round so that no mode always runs first or last), this process starts alignment_node
in its own process (LOCALHOST discovery, a private domain), waits until it listens, lets it settle
2 s, then publishes simulator samples (config/sim_table1.yaml) at ``--rate`` on imu/data_raw and
turntable/joint_states for ``--duration`` s of real time, each stamped with the wall clock when sent,
and stops the node (SIGINT). ``--busy N`` ``python3 -c 'while True: pass'`` processes (started here,
ended here by their own handles) compete for the cores during the whole run.

It prints, per run, the node's CPU (utime + stime from /proc/<pid>/stat over the feeding window,
CPU seconds per second of wall time) and what it counted (``imu messages`` on /diagnostics against
the messages sent); then per mode the mean over the rounds and its ratio to the first mode's, and the
per-round ratios (each run against the first mode's run of the same round).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))
sys.path.insert(0, str(REPO / "test"))  # the node-test harness (test scaffolding, not shipped)

from node_latency import cpu_seconds  # noqa: E402  (bench/, beside this file: the node's CPU from /proc)

from harness import (  # noqa: E402
    Feeder,
    NodeProcess,
    RosSession,
    alignment_status,
    module_command,
    pick_domain,
    ros_env,
    wait_until,
)

DRAIN_TIMEOUT_S = 120.0
SETTLE_S = 2.0  # after the node listens, before the measured window (its start-up is not counted)


def one_run(session: RosSession, feeder: Feeder, diags: list, mode: str, domain: int, samples, rate: float,
            n: int, log: Path) -> dict:
    """alignment_node in ``mode`` fed ``n`` samples at ``rate`` in real time: its CPU over the feed."""
    omega, force, theta = samples
    cmd = module_command("dov_align_ros.ros.alignment_node:main",
                         ["--params-file", str(REPO / "config" / "alignment.yaml")])
    node = NodeProcess(cmd, ros_env(domain, {"DOV_ALIGN_INPUT": mode}), log, "alignment_node")
    with session.lock:
        diags.clear()
    try:
        if not wait_until(feeder.matched, 60.0):
            raise RuntimeError(f"alignment_node ({mode}) did not connect:\n{node.output()}")
        time.sleep(SETTLE_S)
        names = ["turntable"]
        period = 1.0 / rate
        cpu0, wall0 = cpu_seconds(node.pid), time.monotonic()
        late = 0
        for k in range(n):
            dt = wall0 + k * period - time.monotonic()
            if dt > 0:
                time.sleep(dt)
            elif dt < -0.05:
                late += 1
            s = time.time_ns()
            feeder.imu(s, omega[k], force[k])
            feeder.joint(s, names, (theta[k],), (0.0,))
        wall = time.monotonic() - wall0
        cpu = cpu_seconds(node.pid) - cpu0

        def counted() -> int:
            with session.lock:
                status = alignment_status(diags)
            return int(status[2].get("imu messages", -1)) if status else -1

        at_end = counted()
        # the backlog: until the node has counted every message (its CPU to then is the cost of all n)
        wait_until(lambda: counted() >= n, DRAIN_TIMEOUT_S, period=0.01)
        drain = time.monotonic() - wall0 - wall
        cpu_all = cpu_seconds(node.pid) - cpu0
        with session.lock:
            status = alignment_status(diags)
        values = status[2] if status else {}
    finally:
        rc = node.stop()
    received = int(values.get("imu messages", -1))
    return {"mode": mode, "cpu_per_s": cpu / wall, "cpu_s": cpu, "wall_s": wall, "sent": n,
            "counted_at_feed_end": at_end, "drain_s": drain, "cpu_to_drained_s": cpu_all,
            "cpu_ms_per_msg": 1e3 * cpu_all / max(received, 1),
            "node_received": received, "input": values.get("input", "?"),
            "feeder_late_50ms": late, "node_exit": rc}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rate", type=float, default=1000.0, help="IMU (and turntable) rate, Hz (default 1000)")
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of feeding per run (default 20)")
    ap.add_argument("--rounds", type=int, default=4, help="rounds of every mode (default 4)")
    ap.add_argument("--busy", type=int, default=2, help="busy-loop processes during the run (default 2)")
    ap.add_argument("--modes", default="waitset,events,executor",
                    help="input modes, comma separated; ratios are to the first (default waitset,events,"
                         "executor)")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args(argv)
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]

    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile

    from imu_sim_ros.config import load_sim_config
    from imu_sim_ros.simulator import Simulator

    domain = pick_domain("bench.input_executor")
    sim = Simulator(load_sim_config(REPO / "config" / "sim_table1.yaml",
                                    {"time.rate_hz": args.rate, "time.duration_s": args.duration + 1.0}))
    blk = sim.all_samples()
    n = min(len(blk.stamp_ns), int(round(args.rate * args.duration)))
    samples = (blk.omega_p.tolist(), blk.f_p.tolist(), blk.theta.tolist())
    truth = sim.truth

    session = RosSession(domain, "input_executor_bench")
    feeder = Feeder(session, "input_executor", (truth.lat_deg, truth.lon_deg, truth.h_m), truth.q_bn_xyzw,
                    depth=1000)
    diags = session.collect(DiagnosticArray, "/diagnostics", QoSProfile(depth=100))
    logdir = Path(os.environ.get("TMPDIR", "/tmp"))
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]
    runs: list[dict] = []
    try:
        for r in range(args.rounds):
            order = modes[r % len(modes):] + modes[:r % len(modes)]
            for mode in order:
                run = one_run(session, feeder, diags, mode, domain, samples, args.rate, n,
                              logdir / f"input_executor_{os.getpid()}_{r}_{mode}.log")
                run["round"] = r
                runs.append(run)
                print(f"round {r} {mode:9s}: node {run['cpu_per_s']:.3f} CPU s/s over the "
                      f"{run['wall_s']:.1f} s feed ({run['counted_at_feed_end']} counted by its end); all "
                      f"{run['node_received']} of {run['sent']} after {run['drain_s']:.1f} s more: "
                      f"{run['cpu_ms_per_msg']:.3f} CPU ms per message (input {run['input']}, "
                      f"exit {run['node_exit']})", flush=True)
    finally:
        for p in busy:  # only the processes started here, by their own handles
            p.kill()
            p.wait()
        feeder.close(wait_acked=False)
        session.close()

    base = modes[0]
    summary = {}
    for mode in modes:
        mine = [x for x in runs if x["mode"] == mode]
        summary[mode] = {}
        for key in ("cpu_per_s", "cpu_ms_per_msg"):
            paired = []
            for x in mine:
                ref = next(y for y in runs if y["mode"] == base and y["round"] == x["round"])
                paired.append(x[key] / ref[key])
            summary[mode][key] = {"mean": statistics.fmean(x[key] for x in mine),
                                  "runs": [x[key] for x in mine], "round_ratios": paired}
    print(f"\n{args.rounds} rounds x {args.duration:g} s at {args.rate:g} Hz, {args.busy} busy loop(s); "
          f"ratios to {base}:")
    for key, label in (("cpu_per_s", "CPU s/s over the feed"), ("cpu_ms_per_msg", "CPU ms per message")):
        print(f" {label}:")
        for mode in modes:
            s = summary[mode][key]
            s["ratio_of_means"] = s["mean"] / summary[base][key]["mean"]
            print(f"  {mode:9s} mean {s['mean']:.3f}  ratio {s['ratio_of_means']:.2f}  "
                  f"(runs {', '.join(f'{v:.3f}' for v in s['runs'])}; per round "
                  f"{', '.join(f'{v:.2f}' for v in s['round_ratios'])})")
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), "runs": runs, "summary": summary},
                                              indent=2) + "\n", encoding="utf-8")
    return 0 if all(x["node_exit"] == 0 for x in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
