"""The survey's tables from its run records (ROS-free: the node's ``survey_log`` and ``dov-align survey``
write the same files the same way).

* ``survey.csv``: one row per run (:data:`TABLE_COLUMNS`: the record's fields, then its station's),
  sorted by time and source; numbers in fixed formats, empty where there is none.
* ``survey.geojson``: a FeatureCollection, one Point feature (lon, lat, height) per run with the same
  properties as the CSV row (JSON numbers); a run without a site has ``"geometry": null``.
* ``stations.csv``: one row per station (:data:`STATION_COLUMNS`): the combined DOV with its 1-sigma and
  correlation, the runs combined and flagged, chi-square, degrees of freedom and p-value.

``consistency`` of a run: ``combined`` (averaged into its station's mean), ``single`` (the only valid run
there), ``inconsistent`` (flagged by the chi-square test, left out), ``invalid`` (the run failed its own
checks), ``failed`` (no result). :func:`rebuild` reads the records, combines (:mod:`.survey_stats`) and
writes all three atomically under a lock (several live nodes may append to one folder).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .atomic_file import write_text_atomic
from .survey_record import RUN_FIELDS, Record, RunStore
from .survey_stats import RunPoint, StationResult, combine, group_stations
from .units import ARCSEC

__all__ = [
    "DEFAULT_ALPHA", "DEFAULT_RADIUS_M", "STATION_COLUMNS", "SurveyTables", "TABLE_COLUMNS", "append_run",
    "build_tables", "rebuild", "survey_lock",
]

DEFAULT_ALPHA = 0.01
DEFAULT_RADIUS_M = 10.0
STATION_FIELDS = ("station", "station_runs", "station_eta_arcsec", "station_xi_arcsec",
                  "station_eta_sigma_arcsec", "station_xi_sigma_arcsec", "station_eta_xi_corr",
                  "station_chi2", "station_dof", "station_p", "consistency")
TABLE_COLUMNS = RUN_FIELDS + STATION_FIELDS
STATION_COLUMNS = ("station", "latitude_deg", "longitude_deg", "height_m", "runs", "combined", "flagged",
                   "eta_arcsec", "xi_arcsec", "eta_sigma_arcsec", "xi_sigma_arcsec", "eta_xi_corr", "chi2",
                   "dof", "p", "chi2_all_valid", "p_all_valid", "combined_runs", "flagged_runs")
_DIGITS = (("_deg", 9), ("_arcsec", 4), ("_corr", 4), ("chi2", 3), ("chi2_all_valid", 3), ("_p", 5),
           ("p", 5), ("p_all_valid", 5), ("_s", 2), ("_m", 3))


@dataclass
class SurveyTables:
    runs: list[Record]  # rows of survey.csv (TABLE_COLUMNS), in table order
    stations: list[Record]  # rows of stations.csv (STATION_COLUMNS)
    results: dict[str, StationResult]


def _point(rec: Record) -> RunPoint:
    lat = rec.get("latitude_deg")
    lon = rec.get("longitude_deg")
    x: NDArray[np.float64] | None = None
    cov: NDArray[np.float64] | None = None
    if rec.get("status") == "ok" and rec.get("eta_arcsec") is not None and rec.get("eta_sigma_arcsec"):
        se, sx = rec["eta_sigma_arcsec"] * ARCSEC, rec["xi_sigma_arcsec"] * ARCSEC
        c = (rec.get("eta_xi_corr") or 0.0) * se * sx
        x = np.array([rec["eta_arcsec"], rec["xi_arcsec"]]) * ARCSEC
        cov = np.array([[se * se, c], [c, sx * sx]])
    return RunPoint(rec["run_id"], _order(rec), math.nan if lat is None else float(lat),
                    math.nan if lon is None else float(lon), x, cov)


def _order(rec: Record) -> tuple[bool, int, str, str]:
    return (rec.get("stamp_ns") is None, rec.get("stamp_ns") or 0, rec.get("source") or "", rec["run_id"])


def _arcsec(v: float | None) -> float | None:
    return None if v is None else float(v) / ARCSEC


def build_tables(records: list[Record], radius_m: float = DEFAULT_RADIUS_M,
                 alpha: float = DEFAULT_ALPHA) -> SurveyTables:
    """Stations, combination and consistency of ``records`` (pure: no files)."""
    records = sorted(records, key=_order)
    points = {r["run_id"]: _point(r) for r in records}
    station_of = group_stations(list(points.values()), radius_m)
    by_station: dict[str, list[RunPoint]] = {}
    for rid, station in station_of.items():
        by_station.setdefault(station, []).append(points[rid])
    results = {sid: combine(sid, pts, alpha) for sid, pts in sorted(by_station.items())}
    rows: list[Record] = []
    for rec in records:
        row = {k: rec.get(k) for k in RUN_FIELDS}
        sid = station_of.get(rec["run_id"])
        st = results.get(sid) if sid else None
        row.update(dict.fromkeys(STATION_FIELDS))
        row["station"] = sid
        if rec.get("status") == "failed":
            row["consistency"] = "failed"
        elif rec.get("status") != "ok" or points[rec["run_id"]].x is None:
            row["consistency"] = "invalid"
        elif st is None:  # a DOV without a finite site: no station (group_stations)
            raise ValueError(f"survey: run {rec['run_id']} has a DOV but no site")
        elif rec["run_id"] in st.flagged:
            row["consistency"] = "inconsistent"
        else:
            row["consistency"] = "combined" if len(st.combined) > 1 else "single"
        if st is not None and st.mean is not None and st.cov is not None:  # set together
            sig = np.sqrt(np.diag(st.cov))
            row.update(station_runs=len(st.combined), station_eta_arcsec=_arcsec(st.mean[0]),
                       station_xi_arcsec=_arcsec(st.mean[1]), station_eta_sigma_arcsec=_arcsec(sig[0]),
                       station_xi_sigma_arcsec=_arcsec(sig[1]),
                       station_eta_xi_corr=float(st.cov[0, 1] / (sig[0] * sig[1])),
                       station_chi2=st.chi2 if st.dof else None, station_dof=st.dof,
                       station_p=st.p if st.dof else None)
        rows.append(row)
    stations: list[Record] = []
    first_of: dict[str, Record] = {}
    for rec in records:
        sid = station_of.get(rec["run_id"])
        if sid and sid not in first_of:
            first_of[sid] = rec
    for sid, st in results.items():
        rec = first_of[sid]
        row = dict.fromkeys(STATION_COLUMNS)
        row.update(station=sid, latitude_deg=rec.get("latitude_deg"), longitude_deg=rec.get("longitude_deg"),
                   height_m=rec.get("height_m"), runs=len(st.runs), combined=len(st.combined),
                   flagged=len(st.flagged), combined_runs=" ".join(st.combined),
                   flagged_runs=" ".join(st.flagged))
        if st.mean is not None and st.cov is not None:  # set together
            sig = np.sqrt(np.diag(st.cov))
            row.update(eta_arcsec=_arcsec(st.mean[0]), xi_arcsec=_arcsec(st.mean[1]),
                       eta_sigma_arcsec=_arcsec(sig[0]), xi_sigma_arcsec=_arcsec(sig[1]),
                       eta_xi_corr=float(st.cov[0, 1] / (sig[0] * sig[1])), dof=st.dof,
                       chi2=st.chi2 if st.dof else None, p=st.p if st.dof else None,
                       chi2_all_valid=st.chi2_all if len(st.combined) + len(st.flagged) > 1 else None,
                       p_all_valid=st.p_all if len(st.combined) + len(st.flagged) > 1 else None)
        stations.append(row)
    return SurveyTables(rows, stations, results)


def _digits(col: str) -> int:
    """Decimals of a float column, by the unit its name ends in."""
    for suffix, d in _DIGITS:
        if col == suffix or col.endswith(suffix):
            return d
    return 6


def _cell(col: str, v: object) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.{_digits(col)}f}"
    return str(v)


def _csv(rows: list[Record], columns: tuple[str, ...]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([_cell(c, row.get(c)) for c in columns])
    return buf.getvalue()


def _json_value(col: str, v: object) -> object:
    if isinstance(v, float):
        return float(_cell(col, v)) if math.isfinite(v) else None
    return v


def _geojson(rows: list[Record]) -> str:
    features: list[dict[str, object]] = []
    for row in rows:
        lat, lon, h = row.get("latitude_deg"), row.get("longitude_deg"), row.get("height_m")
        coords = [_json_value("longitude_deg", lon), _json_value("latitude_deg", lat),
                  _json_value("height_m", h or 0.0)]
        geom = None if lat is None or lon is None else {"type": "Point", "coordinates": coords}
        features.append({"type": "Feature", "id": row["run_id"], "geometry": geom,
                         "properties": {c: _json_value(c, row.get(c)) for c in TABLE_COLUMNS}})
    return json.dumps({"type": "FeatureCollection", "features": features}, indent=1, allow_nan=False) + "\n"


@contextmanager
def survey_lock(directory: Path) -> Iterator[None]:
    """An exclusive lock on ``<dir>/.survey.lock`` (POSIX advisory; a no-op where fcntl is missing)."""
    directory.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    with open(directory / ".survey.lock", "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def rebuild(directory: str | Path, radius_m: float = DEFAULT_RADIUS_M, alpha: float = DEFAULT_ALPHA
            ) -> SurveyTables:
    """Read every record of ``directory``, write ``survey.csv``, ``survey.geojson`` and ``stations.csv``."""
    directory = Path(directory)
    with survey_lock(directory):
        tables = build_tables(RunStore(directory).records(), radius_m, alpha)
        write_text_atomic(directory / "survey.csv", _csv(tables.runs, TABLE_COLUMNS))
        write_text_atomic(directory / "survey.geojson", _geojson(tables.runs))
        write_text_atomic(directory / "stations.csv", _csv(tables.stations, STATION_COLUMNS))
    return tables


def append_run(directory: str | Path, record: Record, detail: dict[str, Any] | None = None) -> SurveyTables:
    """Store one run (the node's ``survey_log``: a final result) and rebuild the tables."""
    RunStore(directory).put(record, detail)
    return rebuild(directory)
