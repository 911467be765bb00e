"""One alignment as a row of a survey: the record that ``dov-align survey`` (per bag) and the node's
``survey_log`` (per final result) write, so that a campaign of live nodes and the replay of its bags give
the same table (ROS-free: stdlib and numpy).

A record is a flat dict of :data:`RUN_FIELDS` (JSON types; ``None`` where there is no value). The
records of a survey live as one JSON file each in ``<DIR>/runs/`` (:class:`RunStore`, written
atomically, so an interrupted survey loses at most the runs in flight); the tables are rebuilt from all
of them (:mod:`.survey_table`).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
from pathlib import Path
from typing import Any

from .atomic_file import write_text_atomic
from .result import AlignmentResult
from .units import ARCSEC

__all__ = [
    "RUN_FIELDS", "STATUSES", "Record", "RunStore", "failed_record", "record_from_result", "record_key",
    "time_utc",
]

STATUSES = ("ok", "invalid", "failed")
RUN_FIELDS: tuple[str, ...] = (
    "run_id", "kind", "source", "status", "failure", "time_utc", "stamp_ns",
    "latitude_deg", "longitude_deg", "height_m", "site_source",
    "eta_arcsec", "xi_arcsec", "eta_sigma_arcsec", "xi_sigma_arcsec", "eta_xi_corr", "dov_estimator",
    "valid", "attitude_valid", "invalid_reasons",
    "heading_deg", "heading_sigma_arcsec", "heading_estimator", "pitch_deg", "roll_deg",
    "samples_used", "fine_time_s", "truth_eta_arcsec", "truth_xi_arcsec",
    "software_commit", "params_hash", "input_fingerprint",
)
Record = dict[str, Any]
"""A run record (or a table row): field name to its JSON value (str, number, bool or None), as
``json.loads`` gives it back."""


def _num(v: float | None) -> float | None:
    if v is None:
        return None
    x = float(v)
    return x if math.isfinite(x) else None


def time_utc(stamp_ns: int | None) -> str | None:
    """ISO 8601 UTC of a stamp, microseconds, ``Z``."""
    if stamp_ns is None:
        return None
    t = _dt.datetime.fromtimestamp(int(stamp_ns) // 1000 / 1e6, tz=_dt.timezone.utc)
    return t.strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def record_key(kind: str, source: str, stamp_ns: int | None = None) -> str:
    """The run id: 16 hex digits of SHA-256 over kind and source (a bag: its absolute path; a node: its
    name and the final stamp, one record per alignment)."""
    text = f"{kind}\n{source}" + ("" if stamp_ns is None else f"\n{int(stamp_ns)}")
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _base(kind: str, source: str, run_id: str, params_hash: str, commit: str) -> Record:
    rec: Record = dict.fromkeys(RUN_FIELDS)
    rec.update(run_id=run_id, kind=kind, source=source, software_commit=commit, params_hash=params_hash,
               failure="", invalid_reasons="")
    return rec


def record_from_result(res: AlignmentResult, *, kind: str, source: str, run_id: str,
                       site: tuple[float, float, float] | None, site_source: str, params_hash: str,
                       commit: str, truth: tuple[float, float] | None = None,
                       fingerprint: str | None = None) -> Record:
    """The record of a finished alignment (``status`` ``ok`` or ``invalid`` from ``res.valid``)."""
    rec = _base(kind, source, run_id, params_hash, commit)
    prim = res.primary_dov
    rec.update(status="ok" if res.valid else "invalid", stamp_ns=res.stamp_ns,
               time_utc=time_utc(res.stamp_ns),
               site_source=site_source, valid=bool(res.valid), attitude_valid=bool(res.attitude_valid),
               invalid_reasons="; ".join(res.invalid_reasons), dov_estimator=res.dov_primary,
               heading_estimator=res.heading_estimator, samples_used=int(res.stats.used),
               fine_time_s=_num(res.fine_time_s), input_fingerprint=fingerprint)
    if site is not None:
        rec.update(latitude_deg=_num(site[0]), longitude_deg=_num(site[1]), height_m=_num(site[2]))
    if prim is not None:
        rec.update(eta_arcsec=_num(prim.eta_rad / ARCSEC), xi_arcsec=_num(prim.xi_rad / ARCSEC),
                   eta_sigma_arcsec=_num(prim.eta_sigma_rad / ARCSEC),
                   xi_sigma_arcsec=_num(prim.xi_sigma_rad / ARCSEC), eta_xi_corr=_num(prim.eta_xi_corr))
    if res.q_bn_xyzw is not None:
        rec.update(heading_deg=_num(res.heading_deg), pitch_deg=_num(res.pitch_deg),
                   roll_deg=_num(res.roll_deg),
                   heading_sigma_arcsec=_num(res.attitude_sigma_rad[2] / ARCSEC))
    if truth is not None:
        rec.update(truth_eta_arcsec=_num(truth[0]), truth_xi_arcsec=_num(truth[1]))
    return rec


def failed_record(*, kind: str, source: str, run_id: str, reason: str, params_hash: str, commit: str,
                  fingerprint: str | None = None) -> Record:
    """The record of a run that gave no result (an unreadable bag, a crash), with its reason."""
    rec = _base(kind, source, run_id, params_hash, commit)
    rec.update(status="failed", failure=" ".join(str(reason).split()) or "failed", valid=False,
               attitude_valid=False, input_fingerprint=fingerprint)
    return rec


class RunStore:
    """``<dir>/runs/<run_id>.json``: one record per run (the record, and any extra detail beside it)."""

    def __init__(self, directory: str | Path):
        self.dir = Path(directory)
        self.runs = self.dir / "runs"

    def create(self) -> None:
        self.runs.mkdir(parents=True, exist_ok=True)

    def path(self, run_id: str) -> Path:
        return self.runs / f"{run_id}.json"

    def get(self, run_id: str) -> Record | None:
        """The record of ``run_id``, None when there is none (or it is unreadable)."""
        try:
            rec: Record = json.loads(self.path(run_id).read_text(encoding="utf-8"))["record"]
            return rec
        except (OSError, ValueError, KeyError, TypeError):
            return None

    def put(self, record: Record, detail: dict[str, Any] | None = None) -> None:
        self.create()
        doc = {"record": {k: record.get(k) for k in RUN_FIELDS}, "detail": detail or {}}
        write_text_atomic(self.path(record["run_id"]), json.dumps(doc, indent=1, allow_nan=False) + "\n")

    def records(self) -> list[Record]:
        """Every readable record, in file-name order."""
        out: list[Record] = []
        if not self.runs.is_dir():
            return out
        for p in sorted(self.runs.glob("*.json")):
            rec = self.get(p.stem)
            if rec is not None:
                out.append(rec)
        return out
