"""Benchmark (not a test): alignment_node fed 1 kHz in real time from another process.

    PYTHONPATH=src .venv/bin/python bench/node_latency.py [--rate 1000] [--duration 60] [--busy N]
        [--input auto|waitset|events|executor|callbacks] [--json FILE]

This process starts alignment_node (its own process, LOCALHOST discovery, a private domain), then
publishes simulator samples (config/sim_table1.yaml at --rate) on imu/data_raw and
turntable/joint_states, each stamped with the wall clock at the moment it is sent, and listens to
imu/data. It prints:
* samples lost: the publisher's count against what the node received and used (from /diagnostics) and
  against the imu/data messages that came back;
* node CPU: utime + stime from /proc/<pid>/stat over the run, as a fraction of one core;
* the node's input transport (``DOV_ALIGN_INPUT``, see ros/input_pump.py) and, with ``--busy N``, the
  N ``python3 -c 'while True: pass'`` processes competing for the cores during the run;
* the node's resident memory (VmRSS) every 10 s of the run, and its growth over the second half (a
  five-minute soak: ``--duration 300 --busy 2``);
* latency from the IMU stamp (wall clock at send, or with ``--grid-stamps`` the sample's due time on a
  sensor-clock grid: a starved feeder's send times are no stamps a sensor would give) to the reception
  of its imu/data in this process (which includes the node -> subscriber hop): p50, p99, max.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))
sys.path.insert(0, str(REPO / "test"))  # the node-test harness (test scaffolding, not shipped)

from harness import (  # noqa: E402
    FastStampCollector,
    Feeder,
    NodeProcess,
    RosSession,
    module_command,
    pick_domain,
    ros_env,
    wait_until,
)


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process, s (fields 14 and 15 of /proc/<pid>/stat)."""
    with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_mb(pid: int) -> float:
    """Resident set size of a process, MB (VmRSS of /proc/<pid>/status)."""
    with open(f"/proc/{pid}/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return math.nan


def _input_line(log: str) -> str:
    """The node's own line on its input transport ("input: ..."), from its log."""
    found = re.search(r"input: ([^\n]*)", log)
    return found.group(1).strip() if found else "input transport not logged"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rate", type=float, default=1000.0, help="IMU rate, Hz (default 1000)")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of real-time feeding (default 60)")
    ap.add_argument("--busy", type=int, default=0, help="busy-loop processes competing during the run")
    ap.add_argument("--input", default="auto", choices=["auto", "waitset", "events", "executor", "callbacks"],
                    help="the node's input transport (DOV_ALIGN_INPUT; default auto)")
    ap.add_argument("--grid-stamps", action="store_true",
                    help="stamp each sample on the nominal grid from the start (a sensor clock) instead of "
                         "the wall clock at send; latency then counts from the sample's due time")
    ap.add_argument("--json", help="also write the figures to this file")
    ap.add_argument("--profile", metavar="FILE", help="run the node under cProfile, writing FILE")
    args = ap.parse_args(argv)

    import numpy as np
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import Imu

    from dov_align_ros.ros.diagnostics import STATUS_NAME, status_values
    from imu_sim_ros.config import load_sim_config
    from imu_sim_ros.simulator import Simulator

    domain = pick_domain("bench.node_latency")
    sim = Simulator(load_sim_config(REPO / "config" / "sim_table1.yaml",
                                    {"time.rate_hz": args.rate, "time.duration_s": args.duration + 1.0}))
    blk = sim.all_samples()
    n = min(len(blk.stamp_ns), int(round(args.rate * args.duration)))
    omega, force, theta = blk.omega_p.tolist(), blk.f_p.tolist(), blk.theta.tolist()

    session = RosSession(domain, "node_latency_bench")
    log = Path(os.environ.get("TMPDIR", "/tmp")) / f"node_latency_{os.getpid()}.log"
    ros_args = ["--params-file", str(REPO / "config" / "alignment.yaml")]
    cmd = module_command("dov_align_ros.ros.alignment_node:main", ros_args)
    if args.profile:
        cmd = [sys.executable, "-m", "cProfile", "-o", args.profile, "-m",
               "dov_align_ros.ros.alignment_node", "--ros-args", *ros_args]
    node = NodeProcess(cmd, ros_env(domain, {"DOV_ALIGN_INPUT": args.input}), log, "alignment_node")
    busy: list[subprocess.Popen] = []
    try:
        truth = sim.truth
        feeder = Feeder(session, "node_latency", (truth.lat_deg, truth.lon_deg, truth.h_m), truth.q_bn_xyzw,
                        depth=1000)
        diags = session.collect(DiagnosticArray, "/diagnostics", QoSProfile(depth=100))
        back = FastStampCollector(session, Imu, "imu/data", QoSProfile(depth=5000))
        if not wait_until(lambda: feeder.matched() and back.publisher_count() >= 1, 30.0):
            print(f"alignment_node did not connect:\n{node.output()}", file=sys.stderr)
            return 1
        time.sleep(1.0)
        busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]

        names = ["turntable"]
        cpu0, wall0 = cpu_seconds(node.pid), time.monotonic()
        period = 1.0 / args.rate
        t0_ns, period_ns = time.time_ns(), int(round(1e9 / args.rate))
        sent_ns = np.zeros(n, dtype=np.int64)
        rss: list[tuple[float, float]] = []  # (s into the run, MB)
        next_rss = 0.0
        for k in range(n):
            if k * period >= next_rss:
                rss.append((k * period, rss_mb(node.pid)))
                next_rss += 10.0
            due = wall0 + k * period
            dt = due - time.monotonic()
            if dt > 0:
                time.sleep(dt)
            s = t0_ns + k * period_ns if args.grid_stamps else time.time_ns()
            sent_ns[k] = s
            feeder.imu(s, omega[k], force[k])
            feeder.joint(s, names, (theta[k],), (0.0,))
        wall = time.monotonic() - wall0
        time.sleep(1.0)
        cpu = cpu_seconds(node.pid) - cpu0
        rss.append((wall, rss_mb(node.pid)))
        wait_until(lambda: len(back.stamps) >= n, 3.0)
        time.sleep(1.2)  # one more /diagnostics
        values = {}
        with session.lock:
            for arr in reversed(diags):
                st = next((s for s in arr.status if s.name == STATUS_NAME), None)
                if st is not None:
                    values = status_values(st)
                    break
        back.close()
    finally:
        for p in busy:  # only the processes started here, by their own handle
            p.kill()
            p.wait()
        rc = node.stop()
        session.close()

    stamps = np.array(back.stamps, dtype=np.int64)
    recv = np.array(back.recv_ns, dtype=np.int64)
    lat_ms = (recv - stamps) * 1e-6
    received = int(values.get("imu messages", -1))
    used = int(values.get("samples used", -1))
    out = {
        "rate_hz": args.rate, "duration_s": wall, "published": n,
        "node_received": received, "node_used": used,
        "node_rejected": int(values.get("samples rejected", -1)),
        "gaps": int(values.get("gaps", -1)), "lost_in_node": n - received if received >= 0 else None,
        "imu_data_received": len(stamps), "lost_end_to_end": n - len(set(stamps.tolist())),
        "node_cpu_fraction": cpu / wall,
        "latency_ms": {"p50": float(np.percentile(lat_ms, 50)) if len(lat_ms) else math.nan,
                       "p99": float(np.percentile(lat_ms, 99)) if len(lat_ms) else math.nan,
                       "max": float(lat_ms.max()) if len(lat_ms) else math.nan},
        "rejected_by_reason": {k[len("rejected "):]: int(v) for k, v in values.items()
                               if k.startswith("rejected ")},
        "rss_mb": [[round(t, 1), round(m, 1)] for t, m in rss],
        "node_exit": rc, "busy": args.busy, "input": _input_line(node.output()),
    }
    print(f"alignment_node fed {n} samples at {args.rate:g} Hz over {wall:.1f} s (real time), "
          f"{args.busy} busy process(es); {out['input']}")
    print(f"  samples lost: {out['lost_in_node']} in the node (received {received}, used {used}, "
          f"rejected {out['node_rejected']}, gaps {out['gaps']}); {out['lost_end_to_end']} end to end "
          f"(imu/data back: {len(stamps)})")
    if out["rejected_by_reason"]:
        print("  rejected by reason: " + ", ".join(f"{k} {v}" for k, v in out["rejected_by_reason"].items()))
    print(f"  node CPU: {100 * out['node_cpu_fraction']:.1f} % of one core")
    lm = out["latency_ms"]
    print(f"  latency IMU stamp -> imu/data received: p50 {lm['p50']:.2f} ms, p99 {lm['p99']:.2f} ms, "
          f"max {lm['max']:.2f} ms")
    half = [m for t, m in rss if t >= wall / 2.0]
    if len(rss) >= 2:
        print(f"  node RSS: {rss[0][1]:.1f} MB at the start, {rss[-1][1]:.1f} MB at the end; "
              f"{half[-1] - half[0]:+.1f} MB over the second half")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    return 0 if rc == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
