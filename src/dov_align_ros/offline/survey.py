"""``dov-align survey BAGS... --out DIR``: a DOV campaign, many bags in one table and one map.

Each bag is replayed exactly as ``dov-align replay`` does (same parameters file, the site from the bag's
fix or the parameters), in parallel: a local process pool (``--workers N``, default one per CPU), or an
existing Dask distributed cluster (``--scheduler ADDRESS``, the optional extra ``dask``; its workers need
this package installed). Each finished run is stored at once as ``DIR/runs/<run_id>.json``
(:class:`~dov_align_ros.core.survey_record.RunStore`), so an interrupted survey resumes: a bag whose
record has the same parameters hash and the same file fingerprint (sizes and modification times) is not
replayed again; a failed one is tried again. An unreadable bag becomes a ``failed`` row with its reason;
the rest of the survey goes on.

Outputs (rebuilt from every record in DIR, those of live nodes' ``survey_log`` included):
``survey.csv``, ``survey.geojson``, ``stations.csv`` (:mod:`~dov_align_ros.core.survey_table`: repeated
stations combined by weighted mean, chi-square consistency test, an inconsistent repeat flagged) and
``survey.png`` (:mod:`.survey_map`). ``dov-align survey --out DIR`` without bags only rebuilds them.

Exit status: 0 every run valid, 3 some run failed or is invalid (the tables are still written), 2 bad
usage, 130 interrupted (the finished runs are kept).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import signal
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from ..core.config import AlignmentConfig
from ..core.errors import CliError, DovAlignError
from ..core.provenance import params_hash, software_commit
from ..core.survey_record import RunStore, failed_record, record_from_result, record_key
from ..core.survey_table import DEFAULT_ALPHA, DEFAULT_RADIUS_M, SurveyTables, rebuild
from .argtypes import fraction, non_negative, positive_int

__all__ = [
    "BagJob", "DESCRIPTION", "HELP", "SurveySummary", "add_arguments", "bag_fingerprint", "expand_bags",
    "run", "run_survey", "survey_job",
]

HELP = "replay many bags in parallel into one survey table (CSV, GeoJSON) and map (PNG)"
DESCRIPTION = (__doc__ or "").split("\n\n", 1)[1].strip() if __doc__ else HELP
EXIT_INCOMPLETE = 3
_BAG_FILES = (".mcap", ".db3")


@dataclass(frozen=True)
class BagJob:
    """What a worker needs for one bag (picklable: it travels to processes and Dask workers)."""

    bag: str
    run_id: str
    params_file: str | None
    params_hash: str
    fingerprint: str
    commit: str


@dataclass
class SurveySummary:
    runs: int
    replayed: int
    resumed: int
    failed: int
    invalid: int
    stations: int
    flagged: int
    tables: SurveyTables


# ------------------------------------------------------------------------------------------------
# bags
def expand_bags(paths: Iterable[str | Path]) -> list[Path]:
    """The bags named: a bag folder (``metadata.yaml``) or file as it is; a folder of bags: the bags in it
    (sorted); ``*.truth.json`` sidecars are skipped. A path that is none of these stays (it fails later,
    as a row of its own)."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.name.endswith(".truth.json"):
            continue
        if p.is_dir() and not (p / "metadata.yaml").exists():
            inner = sorted(q for q in p.iterdir() if (q.is_dir() and (q / "metadata.yaml").exists())
                           or (q.is_file() and q.suffix in _BAG_FILES))
            if inner:
                out.extend(inner)
                continue
        out.append(p)
    seen: set[Path] = set()
    unique = []
    for p in out:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(p)
    return unique


def bag_fingerprint(bag: Path) -> str:
    """16 hex digits over the names, sizes and modification times of the bag's files (a changed bag is
    replayed again on resume); ``missing`` for a path that does not exist."""
    if not bag.exists():
        return "missing"
    files = sorted(p for p in bag.rglob("*") if p.is_file()) if bag.is_dir() else [bag]
    h = hashlib.sha256()
    for f in files:
        st = f.stat()
        name = f.relative_to(bag) if bag.is_dir() else f.name
        h.update(f"{name}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]


# ------------------------------------------------------------------------------------------------
# the job (runs in a worker process or on a Dask worker)
def survey_job(job: BagJob) -> dict:
    """Replay one bag: ``{"record": ..., "detail": ...}``; never raises for a bad bag (a failed record)."""
    from .jsonio import to_jsonable
    from .replay import ReplayOptions, replay_bag
    from .report import json_document, resolve_truth

    common = dict(kind="bag", source=job.bag, run_id=job.run_id, params_hash=job.params_hash,
                  commit=job.commit, fingerprint=job.fingerprint)
    try:
        outcome = replay_bag(job.bag, ReplayOptions(params_file=job.params_file, progress=False))
        try:
            truth = resolve_truth(job.bag, None, None, None)
        except DovAlignError:
            truth = None
    except DovAlignError as exc:
        return {"record": failed_record(reason=str(exc), **common), "detail": {}}
    except Exception as exc:  # noqa: BLE001 - a broken bag must not end the survey
        return {"record": failed_record(reason=f"{type(exc).__name__}: {exc}", **common), "detail": {}}
    res = outcome.result
    rec = record_from_result(res, site=outcome.site, site_source=outcome.site_source,
                             truth=None if truth is None else (truth.eta_arcsec, truth.xi_arcsec), **common)
    detail = to_jsonable(json_document(outcome, truth))
    return {"record": rec, "detail": detail}


# ------------------------------------------------------------------------------------------------
# executors: each yields the results of survey_job as they complete
def _local(jobs: list[BagJob], workers: int):
    if workers <= 1:
        for job in jobs:
            yield survey_job(job)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))
    futures = {}
    try:
        futures = {pool.submit(survey_job, job): job for job in jobs}
        for fut in as_completed(futures):
            yield _result_or_failure(fut, futures[fut])
    finally:
        for fut in futures:
            fut.cancel()
        pool.shutdown(wait=True, cancel_futures=True)


def _dask(jobs: list[BagJob], address: str):
    try:
        from distributed import Client, as_completed
    except ImportError as exc:
        raise CliError("--scheduler needs Dask distributed: pip install 'dov_align_ros[dask]' "
                       f"({exc})") from exc
    try:
        client = Client(address, timeout=30)
    except Exception as exc:  # noqa: BLE001 - OSError, TimeoutError, distributed's own
        raise CliError(f"cannot reach the Dask scheduler {address}: {exc}") from exc
    futures = {}
    try:
        futures = {client.submit(survey_job, job, key=f"dov-survey-{job.run_id}-{job.fingerprint}",
                                 pure=False): job for job in jobs}
        for fut in as_completed(list(futures)):
            yield _result_or_failure(fut, futures[fut])
    finally:
        client.cancel(list(futures))
        client.close()


def _result_or_failure(fut, job: BagJob) -> dict:
    """The job's result, or a failed record when its worker died (the job itself never raises)."""
    try:
        return fut.result()
    except Exception as exc:  # noqa: BLE001 - BrokenProcessPool, a lost Dask worker
        rec = failed_record(kind="bag", source=job.bag, run_id=job.run_id, params_hash=job.params_hash,
                            commit=job.commit, fingerprint=job.fingerprint,
                            reason=f"worker failed: {type(exc).__name__}: {exc}")
        return {"record": rec, "detail": {}}


# ------------------------------------------------------------------------------------------------
def run_survey(bags: list[Path], out: Path, params_file: str | None = None, workers: int | None = None,
               scheduler: str | None = None, radius_m: float = DEFAULT_RADIUS_M, alpha: float = DEFAULT_ALPHA,
               progress: bool | None = None, map_png: bool = True,
               log: Callable[[str], None] | None = None) -> SurveySummary:
    """Replay ``bags`` (those not done already) into ``out`` and rebuild the tables and the map."""
    from tqdm import tqdm

    from .params_file import REPLAY_NODE_PARAMS, load_params_file

    if params_file is not None:
        pf = load_params_file(params_file)
        cfg = AlignmentConfig.from_params(pf.alignment)
        joint = str(pf.node.get("turntable_joint", REPLAY_NODE_PARAMS["turntable_joint"]))
    else:
        cfg, joint = AlignmentConfig(), REPLAY_NODE_PARAMS["turntable_joint"]
    h, commit = params_hash(cfg, joint), software_commit()
    store = RunStore(out)
    store.create()
    jobs, resumed = [], 0
    for bag in bags:
        source = str(bag.resolve())
        run_id = record_key("bag", source)
        fp = bag_fingerprint(bag)
        old = store.get(run_id)
        if old is not None and old.get("params_hash") == h and old.get("input_fingerprint") == fp \
                and old.get("status") != "failed":
            resumed += 1
            continue
        jobs.append(BagJob(source, run_id, None if params_file is None else str(Path(params_file).resolve()),
                           h, fp, commit))
    if log and bags:
        where = f"Dask scheduler {scheduler}" if scheduler else f"{_workers(workers)} local worker(s)"
        log(f"survey: {len(bags)} bag(s), {resumed} done already, {len(jobs)} to replay on {where}")
    show = sys.stderr.isatty() if progress is None else progress
    bar = tqdm(total=len(jobs), unit="bag", desc="survey", file=sys.stderr, disable=not show or not jobs,
               dynamic_ncols=True)
    done = failed = 0
    results = _dask(jobs, scheduler) if scheduler else _local(jobs, _workers(workers))
    try:
        for got in results:
            store.put(got["record"], got["detail"])
            done += 1
            failed += got["record"]["status"] == "failed"
            bar.update(1)
    finally:
        bar.close()
        results.close()
        tables = rebuild(out, radius_m, alpha)  # what is done is in the tables, interrupted or not
    if map_png:
        from .survey_map import write_survey_map

        write_survey_map(tables, out / "survey.png")
    rows = tables.runs
    return SurveySummary(
        runs=len(rows), replayed=done, resumed=resumed,
        failed=sum(r["status"] == "failed" for r in rows),
        invalid=sum(r["status"] == "invalid" for r in rows),
        stations=len(tables.results), flagged=sum(r["consistency"] == "inconsistent" for r in rows),
        tables=tables)


def _workers(workers: int | None) -> int:
    return max(1, workers if workers else (os.cpu_count() or 1))


# ------------------------------------------------------------------------------------------------
# command line
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bags", nargs="*", metavar="BAG",
                   help="bag folders or files, or folders of bags (BAG.truth.json sidecars are skipped)")
    p.add_argument("--out", required=True, metavar="DIR", help="survey folder (created; reused to resume)")
    p.add_argument("--params-file", metavar="FILE", help="ROS 2 parameters YAML, as for dov-align replay")
    p.add_argument("--workers", type=positive_int, metavar="N",
                   help="local worker processes (default: one per CPU; 1: in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on an existing Dask distributed scheduler (e.g. tcp://host:8786) instead of "
                        "local processes; needs the extra 'dask' here and this package on the workers")
    p.add_argument("--station-radius", type=non_negative, default=DEFAULT_RADIUS_M, metavar="M",
                   help="runs within this horizontal distance are one station (default: %(default)s m)")
    p.add_argument("--alpha", type=fraction, default=DEFAULT_ALPHA, metavar="P",
                   help="significance of the chi-square consistency test of repeated stations "
                        "(default: %(default)s)")
    p.add_argument("--no-map", action="store_true", help="do not draw survey.png")
    bar = p.add_mutually_exclusive_group()
    bar.add_argument("--progress", dest="progress", action="store_true", default=None,
                     help="show the progress bar (default: when stderr is a terminal)")
    bar.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")


def _interrupt_on_term():
    """SIGTERM ends the survey like Ctrl-C: the finished runs stay stored and in the tables. Returns the
    handler it replaced (None where no handler can be set: not the main thread)."""
    def handler(signum, frame):
        raise KeyboardInterrupt
    try:
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        return None


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out} exists and is not a folder")
    if not out.parent.is_dir():
        raise CliError(f"folder of --out {out} does not exist")
    if args.params_file and not Path(args.params_file).is_file():
        raise CliError(f"parameters file {args.params_file} does not exist")
    if args.scheduler and args.workers:
        raise CliError("--workers and --scheduler exclude each other (the cluster has its own workers)")
    previous = _interrupt_on_term()
    try:
        summary = run_survey(expand_bags(args.bags), out, args.params_file, args.workers, args.scheduler,
                             args.station_radius, args.alpha, args.progress, not args.no_map,
                             log=lambda text: print(text, file=sys.stderr))
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    print(f"survey    {out}: {summary.runs} run(s) ({summary.replayed} replayed now, {summary.resumed} "
          f"resumed), {summary.failed} failed, {summary.invalid} invalid; {summary.stations} station(s), "
          f"{summary.flagged} run(s) flagged inconsistent")
    files = ["survey.csv", "survey.geojson", "stations.csv"] + ([] if args.no_map else ["survey.png"])
    print("wrote     " + ", ".join(str(out / f) for f in files))
    for row in summary.tables.runs:
        if row["status"] == "failed":
            print(f"failed    {row['source']}: {row['failure']}")
        elif row["consistency"] == "inconsistent":
            print(f"flagged   {row['source']} (station {row['station']}): inconsistent with the other runs "
                  f"there (chi-square test, alpha {args.alpha:g})")
    return EXIT_INCOMPLETE if summary.failed or summary.invalid else 0
