#!/usr/bin/env python3
"""Benchmark (not a test): ``dov-align survey`` throughput with N workers against one worker.

Builds the synthetic campaign of test/campaign.py (``--rows`` x ``--cols`` stations plus the repeats,
40 s bags at 20 Hz; ``--duration`` makes each bag longer, keeping the same rotation rate) once, then
surveys it into a fresh folder per setting: one worker (in process), ``--workers`` local processes, and
with ``--dask`` a local Dask cluster of as many workers. Prints bags/s, speed-up and whether every
table is identical to the one-worker table. Run:
``PYTHONPATH=src .venv/bin/python bench/survey_throughput.py [--workers 2] [--dask]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "test"))

import campaign  # noqa: E402
from dov_align_ros.offline.survey import expand_bags, run_survey  # noqa: E402


def _time_survey(bags, out: Path, params: Path, **kw) -> tuple[float, bytes]:
    t0 = time.perf_counter()
    run_survey(bags, out, str(params), progress=False, map_png=False, **kw)
    return time.perf_counter() - t0, (out / "survey.csv").read_bytes()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--rows", type=int, default=6)
    ap.add_argument("--cols", type=int, default=8)
    ap.add_argument("--duration", type=float, default=40.0, help="seconds of data per bag")
    ap.add_argument("--dask", action="store_true", help="also through a local Dask cluster")
    args = ap.parse_args(argv)
    if args.duration != 40.0:  # same rate of turn (12.6 deg/s) over a longer run
        base, turn_s = campaign.base_config(), args.duration - 2.0
        seq = [{"rest_s": 2.0}, {"move_deg": 12.63 * turn_s, "duration_s": turn_s}]
        campaign.base_config = lambda: base.replace(**{"time.duration_s": args.duration,
                                                       "turntable.sequence": seq})
        campaign.PARAMS["fine_s"] = args.duration - campaign.PARAMS["coarse_s"]
    with tempfile.TemporaryDirectory(prefix="dov_survey_bench_") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        runs = campaign.make_campaign(tmp / "bags", args.rows, args.cols)
        t_make = time.perf_counter() - t0
        params = campaign.write_params(tmp / "params.yaml")
        bags = expand_bags([tmp / "bags"])
        print(f"campaign: {len(runs)} bags of {args.duration:g} s at 20 Hz written in {t_make:.1f} s; "
              f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
        one, table = _time_survey(bags, tmp / "one", params, workers=1)
        rows = [("1 worker (in process)", one, True)]
        t, tab = _time_survey(bags, tmp / "pool", params, workers=args.workers)
        rows.append((f"{args.workers} local processes", t, tab == table))
        if args.dask:
            from distributed import LocalCluster

            os.environ["PYTHONPATH"] = str(ROOT / "src")
            with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                              dashboard_address=None, host="127.0.0.1") as cluster:
                t, tab = _time_survey(bags, tmp / "dask", params, scheduler=cluster.scheduler_address)
            rows.append((f"Dask LocalCluster, {args.workers} workers", t, tab == table))
    print(f"{'setting':36} {'wall':>8} {'bags/s':>8} {'speed-up':>9} {'same table':>11}")
    for name, t, same in rows:
        print(f"{name:36} {t:7.1f}s {len(bags) / t:8.2f} {one / t:8.2f}x {str(same):>11}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
