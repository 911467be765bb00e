"""``dov-align experiment NAME``: the paper's experiments, printed beside the paper's own numbers."""

from __future__ import annotations

import argparse
import sys
from importlib import import_module

HELP = ("run an experiment (table2, table3, compensation, convergence, robustness, heading, motion) on the "
        "simulator")
EXPERIMENTS = {
    "table2": "dov_align_ros.offline.experiments.table2",
    "table3": "dov_align_ros.offline.experiments.table3",
    "compensation": "dov_align_ros.offline.experiments.compensation",
    "convergence": "dov_align_ros.offline.experiments.convergence",
    "robustness": "dov_align_ros.offline.experiments.robustness",
    "heading": "dov_align_ros.offline.experiments.heading",
    "motion": "dov_align_ros.offline.experiments.motion",
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=sorted(EXPERIMENTS),
                   help="table2: Monte Carlo DOV (Table 2); table3: dual-position DOV and gravity-anomaly "
                        "cases (Table 3); compensation: Table 5 DOV compensation; convergence: DOV sigma "
                        "and error against time beside the averaging limit, time to a target sigma; "
                        "robustness: error sources beyond Table 1 (encoder offset, quantization, scale "
                        "factors, misalignments, bias instability); heading: both heading estimators on "
                        "the same draws beside the gyrocompass limit; motion: both estimators on a moving "
                        "base (sway, vibration, bumps, a floating base) beside the still base on the same "
                        "draws")
    p.add_argument("--runs", type=int, default=10, metavar="N",
                   help="Monte Carlo runs (table2, convergence, robustness, heading, motion; default 10)")
    p.add_argument("--seed", type=int, default=1, metavar="S", help="first noise seed (default 1)")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON (atomically)")
    p.add_argument("--plot", metavar="DIR", help="also write the experiment's figures (convergence)")


def run_experiment(name: str, runs: int = 10, seed: int = 1, show_progress: bool = False) -> dict:
    mod = import_module(EXPERIMENTS[name])
    from tqdm import tqdm
    bar = tqdm(total=mod.steps(runs), desc=name, unit="run", disable=not show_progress, file=sys.stderr)
    try:
        res = mod.run(runs, seed, bar.update)
    finally:
        bar.close()
    res["experiment"] = name
    return res


def run(args: argparse.Namespace) -> int:
    if args.runs < 1:
        print("dov-align: error: --runs must be at least 1", file=sys.stderr)
        return 2
    res = run_experiment(args.name, args.runs, args.seed, show_progress=sys.stderr.isatty())
    print(import_module(EXPERIMENTS[args.name]).report(res))
    if args.json:
        from ..jsonio import write_json_atomic
        write_json_atomic(args.json, res)
    if args.plot:
        mod = import_module(EXPERIMENTS[args.name])
        if hasattr(mod, "plot"):
            print(f"figure: {mod.plot(res, args.plot)}")
    return 0
