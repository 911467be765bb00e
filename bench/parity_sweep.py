"""Benchmark (not a test): every case of issue 15 through alignment_node and through ``dov-align replay``,
under many feeds, several times, compared on every number, count and validity reason (test/parity.py).

    PYTHONPATH=src .venv/bin/python bench/parity_sweep.py [--cases NAME ...] [--rates 400 1000 2000 4000]
        [--busy 0 2] [--random N] [--repeats R] [--seed S] [--json FILE]

For each case: its default feed, then each rate x busy-loop count, then ``--random`` feeds drawn with
``--seed`` (a start offset of either stream up to 10 s, up to three publisher pauses of up to 4 s, a SIGSTOP
of the node up to 5 s, a rate from ``--rates``), each ``--repeats`` times. Prints one line per run: the
replay's verdict and counts, the node's differences from it (0 is parity) and the wall time; at the end
the number of runs with differences. LOCALHOST discovery, a private domain (DOV_ALIGN_TEST_DOMAIN_BASE).
"""

from __future__ import annotations

import argparse
import json
import random
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))
sys.path.insert(0, str(REPO / "test"))  # the harness (test scaffolding, not shipped)

import parity  # noqa: E402
from harness import RosSession, pick_domain  # noqa: E402


def feeds_for(case: parity.Case, rates: list[float], busy: list[int], n_random: int, rng: random.Random):
    out = [case.feed]
    for r in rates:
        for b in busy:
            f = replace(case.feed, rate=r, busy=b)
            if f != case.feed:
                out.append(f)
    for _ in range(n_random):
        f = replace(case.feed, rate=rng.choice(rates), busy=rng.choice(busy))
        lag = rng.uniform(0.0, 10.0)
        f = replace(f, joint_delay_s=lag) if rng.random() < 0.5 else replace(f, imu_delay_s=lag)
        f = replace(f, pauses=tuple(sorted((rng.uniform(0.05, 0.95), rng.uniform(0.2, 4.0))
                                           for _ in range(rng.randint(0, 3)))))
        if rng.random() < 0.5:
            f = replace(f, node_stall=(rng.uniform(0.1, 0.9), rng.uniform(0.5, 5.0)))
        out.append(f)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="*", default=list(parity.CASES), help="case names (default: all)")
    ap.add_argument("--rates", nargs="*", type=float, default=[400.0, 1000.0, 2000.0, 4000.0],
                    help="messages per stream and second")
    ap.add_argument("--busy", nargs="*", type=int, default=[0, 2], help="busy-loop counts")
    ap.add_argument("--random", type=int, default=2, help="random feeds per case")
    ap.add_argument("--repeats", type=int, default=1, help="runs of each feed")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", help="also write every run to this file")
    args = ap.parse_args(argv)
    unknown = [c for c in args.cases if c not in parity.CASES]
    if unknown:
        ap.error(f"unknown case(s) {unknown}; known: {list(parity.CASES)}")

    rng = random.Random(args.seed)
    sim = parity.scenario_sim()
    domain = pick_domain("bench.parity_sweep")
    session = RosSession(domain, "parity_sweep")
    tmp = Path(tempfile.mkdtemp(prefix="parity_sweep_"))
    rows, bad = [], 0
    try:
        for name in args.cases:
            case = parity.CASES[name]
            msgs = case.messages(sim)
            want = parity.replay_of(msgs, sim.truth, tmp / "bag").result
            shutil.rmtree(tmp / "bag", ignore_errors=True)
            try:
                case.check(want, msgs, sim)
                expected = "as expected"
            except AssertionError as exc:
                expected = f"NOT AS EXPECTED: {exc}"
            c = want.stats
            print(f"{name}: replay {'valid' if want.valid else 'INVALID'}, used {c.used}, lost {c.lost}, "
                  f"without angle {c.uncovered}, rejected {c.rejected_by_reason or 0}, turntable rejected "
                  f"{c.joint_rejected_by_reason or 0}, restarts {c.restarts}, epochs {c.epochs} ({expected})",
                  flush=True)
            for feed in feeds_for(case, args.rates, args.busy, args.random, rng):
                for rep in range(args.repeats):
                    t0 = time.monotonic()
                    try:
                        out = parity.run_node(session, domain, msgs, sim.truth, feed, tmp / "node.log",
                                              with_imu_data=case.imu_data)
                        diffs = parity.compare(out, want)
                        if case.imu_data:
                            diffs += parity.imu_data_errors(out.imu_data, msgs)
                    except AssertionError as exc:
                        diffs = [f"run failed: {str(exc).splitlines()[0]}"]
                    secs = time.monotonic() - t0
                    bad += bool(diffs)
                    print(f"  {feed.describe():60s} run {rep + 1}: {len(diffs)} difference(s), {secs:.1f} s"
                          + "".join(f"\n      {d}" for d in diffs[:6]), flush=True)
                    rows.append({"case": name, "feed": feed.describe(), "run": rep + 1, "differences": diffs,
                                 "seconds": secs, "replay_valid": want.valid, "counts": c.as_dict()})
    finally:
        session.close()
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"{len(rows)} runs, {bad} with differences between the node and replay")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
