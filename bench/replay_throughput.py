#!/usr/bin/env python3
"""Benchmark (not a test): wall time of ``dov-align replay`` on a 6-minute 100 Hz bag.

Simulates config/sim_table1.yaml (360 s, 100 Hz: 72002 messages) into a temporary bag per storage,
then times the replay through the alignment pipeline, with and without the time history used by
``--plot``. Run: ``PYTHONPATH=src .venv/bin/python bench/replay_throughput.py [--storage mcap]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from dov_align_ros.offline.jsonio import write_json_atomic  # noqa: E402
from dov_align_ros.offline.replay import ReplayOptions, replay_bag  # noqa: E402
from dov_align_ros.offline.writer import write_simulation  # noqa: E402
from imu_sim_ros.config import load_sim_config  # noqa: E402
from imu_sim_ros.simulator import Simulator  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--storage", choices=("sqlite3", "mcap", "both"), default="both")
    ap.add_argument("--config", default=str(ROOT / "config" / "sim_table1.yaml"))
    ap.add_argument("--repeat", type=int, default=1, help="replays per bag (best time reported)")
    ap.add_argument("--json", help="write the timings as JSON")
    args = ap.parse_args(argv)
    storages = ("sqlite3", "mcap") if args.storage == "both" else (args.storage,)
    rows = []
    with tempfile.TemporaryDirectory(prefix="dov_bench_") as tmp:
        for storage in storages:
            sim = Simulator(load_sim_config(args.config))
            bag = Path(tmp) / f"bench_{storage}"
            t0 = time.perf_counter()
            info = write_simulation(sim, bag, storage, progress=False)
            t_write = time.perf_counter() - t0
            for history in (False, True):
                best = float("inf")
                for _ in range(max(1, args.repeat)):
                    t0 = time.perf_counter()
                    out = replay_bag(bag, ReplayOptions(params_file=ROOT / "config" / "alignment.yaml",
                                                        history=history, progress=False))
                    best = min(best, time.perf_counter() - t0)
                rows.append({"storage": storage, "history": history, "data_s": info.duration_s,
                             "imu_samples": out.result.stats.imu_messages, "messages": out.message_count,
                             "write_s": t_write, "replay_s": best,
                             "speedup_vs_real_time": info.duration_s / best,
                             "messages_per_s": out.message_count / best})
    print(f"{'storage':8} {'history':8} {'data':>7} {'msgs':>7} {'write':>8} {'replay':>8} "
          f"{'x real':>8} {'msg/s':>9}")
    for r in rows:
        print(f"{r['storage']:8} {str(r['history']):8} {r['data_s']:6.0f}s {r['messages']:7d} "
              f"{r['write_s']:7.2f}s {r['replay_s']:7.2f}s {r['speedup_vs_real_time']:7.0f}x "
              f"{r['messages_per_s']:9.0f}")
    if args.json:
        write_json_atomic(args.json, {"replay_throughput": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
