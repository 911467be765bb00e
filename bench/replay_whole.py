#!/usr/bin/env python3
"""Benchmark (not a test): whole-process wall and CPU time of ``dov-align replay BAG --json OUT`` of two
trees, side by side, and whether their results JSON are identical.

Each tree is a checkout with its own venv (``scripts/env.sh``): its installed ``.venv/bin/dov-align`` is
run from process start to the JSON written (exit status 0 or 3), ``--runs`` times, alternating the trees
so that a change in the machine's load hits both. Prints each tree's median and the ratio
(reference / candidate), the median of the ratios of the pairs run back to back and that of the total
times, the same for the processes' CPU time (user + system, from ``wait4``: what a slower or shared core
does to a run without the time the process waited for one), and compares every JSON written (every
number and count) between the trees.
Run: ``python bench/replay_whole.py --ref /tmp/wt-ref --new . --bag /tmp/table1 [--runs 7]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run_once(tree: Path, bag: str, out: Path, extra: list[str]) -> tuple[float, float]:
    """(wall s, CPU s) of one run."""
    exe = tree / ".venv" / "bin" / "dov-align"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{tree / '.venv' / 'bin'}:{env.get('PATH', '')}"
    cmd = [str(exe), "replay", bag, "--json", str(out), "--quiet", *extra]
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode not in (0, 3) or not out.exists():
            err.seek(0)
            raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {err.read().decode().strip()}")
    return wall, usage.ru_utime + usage.ru_stime


def _ratios(times: dict[str, list[float]]) -> tuple[float, list[float], float, float]:
    """(ratio of the medians, the pairs' ratios, their median, ratio of the totals), reference / new."""
    pairs = [r / n for r, n in zip(times["ref"], times["new"])]
    medians = statistics.median(times["ref"]) / statistics.median(times["new"])
    return medians, pairs, statistics.median(pairs), sum(times["ref"]) / sum(times["new"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", required=True, help="reference tree (with .venv)")
    ap.add_argument("--new", required=True, help="candidate tree (with .venv)")
    ap.add_argument("--bag", required=True, action="append", help="bag (repeatable; the first is timed)")
    ap.add_argument("--runs", type=int, default=7, help="runs per tree, alternating (default 7)")
    ap.add_argument("--json", help="write the timings as JSON")
    ap.add_argument("extra", nargs="*", help="more replay arguments (after --)")
    args = ap.parse_args(argv)
    trees = {"ref": Path(args.ref).resolve(), "new": Path(args.new).resolve()}
    times: dict[str, list[float]] = {"ref": [], "new": []}
    cpu: dict[str, list[float]] = {"ref": [], "new": []}
    same = {}
    with tempfile.TemporaryDirectory(prefix="dov_whole_") as tmp:
        for b, bag in enumerate(args.bag):
            outs = {}
            runs = args.runs if b == 0 else 1
            for k in range(runs):
                order = ("ref", "new") if k % 2 == 0 else ("new", "ref")
                for name in order:
                    out = Path(tmp) / f"{name}_{b}_{k}.json"
                    wall, used = run_once(trees[name], bag, out, args.extra)
                    if b == 0:
                        times[name].append(wall)
                        cpu[name].append(used)
                    outs.setdefault(name, []).append(json.loads(out.read_text()))
            docs = outs["ref"] + outs["new"]
            same[bag] = all(d == docs[0] for d in docs)
            print(f"{bag}: results JSON identical across trees and runs: {same[bag]}")
    # Each pair ran back to back, so its ratio shares the machine's speed of the moment (on a shared host
    # that moves by up to 1.6x from run to run); the median over the pairs and the total time are the
    # steadier figures.
    figures = {}
    for what, tt in (("wall", times), ("CPU", cpu)):
        med = {name: statistics.median(v) for name, v in tt.items()}
        ratio, pairs, pair_ratio, total_ratio = _ratios(tt)
        for name in ("ref", "new"):
            print(f"{what:4} {name:4} {trees[name]}: median {med[name]:.3f} s of {len(tt[name])} "
                  f"({', '.join(f'{t:.2f}' for t in tt[name])})")
        print(f"{what:4} ratio ref/new {ratio:.2f}x on {args.bag[0]} (medians); per pair: median "
              f"{pair_ratio:.2f}x, range {min(pairs):.2f}-{max(pairs):.2f}x; total time: {total_ratio:.2f}x")
        figures[what] = {"times_s": tt, "median_s": med, "ratio": ratio, "pair_ratios": pairs,
                         "pair_ratio_median": pair_ratio, "total_ratio": total_ratio}
    if args.json:
        Path(args.json).write_text(json.dumps({**figures, "identical": same}, indent=2))
    return 0 if all(same.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
