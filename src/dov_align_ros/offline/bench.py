"""``dov-align bench``: throughput of the full alignment pipeline (a benchmark, not a test).

Generates the 6-minute, 100 Hz Table 1 run once, then times the pipeline alone over it (input
checks, strapdown, coarse alignment, Kalman filter, DOV estimators), pushed in blocks as replay does,
and prints samples per second. Run it on an idle machine; numpy's BLAS threads are irrelevant here
(3x3 and 15x15 matrices), so it measures one core.
"""

from __future__ import annotations

import argparse
import sys
import time

HELP = "measure the alignment pipeline's throughput (samples/s) on the 6-minute 100 Hz Table 1 run"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--repeat", type=int, default=3, metavar="N",
                   help="timed runs; the best is kept (default 3)")
    p.add_argument("--block", type=int, default=1000, metavar="N", help="samples per push (default 1000)")
    p.add_argument("--json", metavar="FILE", help='write {"samples_per_s": x, ...} (atomically)')


def measure(repeat: int = 3, block: int = 1000) -> dict:
    from imu_sim_ros.simulator import Simulator

    from ..core.pipeline import AlignmentPipeline
    from .experiments.runner import alignment_config_for, load_scenario

    sim = Simulator(load_scenario("sim_table1.yaml"), seed=1)
    blk = sim.all_samples()
    n = len(blk.stamp_ns)
    best = float("inf")
    for _ in range(max(1, repeat)):
        pipe = AlignmentPipeline(alignment_config_for(sim))
        pipe.set_reference(sim.truth.q_bn_xyzw)
        t0 = time.perf_counter()
        for k in range(0, n, block):
            sl = slice(k, k + block)
            pipe.push(blk.stamp_ns[sl], blk.omega_p[sl], blk.f_p[sl], blk.theta[sl])
        res = pipe.finish()
        best = min(best, time.perf_counter() - t0)
    return {"samples_per_s": n / best, "samples": n, "seconds": best, "block": block,
            "phase": res.phase}


def run(args: argparse.Namespace) -> int:
    if args.repeat < 1 or args.block < 1:
        print("dov-align: error: --repeat and --block must be at least 1", file=sys.stderr)
        return 2
    res = measure(args.repeat, args.block)
    print(f"pipeline: {res['samples']} samples in {res['seconds']:.3f} s = "
          f"{res['samples_per_s']:,.0f} samples/s (blocks of {res['block']}, best of {args.repeat})")
    if args.json:
        from .jsonio import write_json_atomic
        write_json_atomic(args.json, res)
    return 0
