"""Stations of a DOV survey: runs at the same place grouped, combined by weighted mean, and tested for
consistency (numpy only).

* Grouping (:func:`group_stations`): runs in time order; a run joins the nearest station whose first run
  lies within ``radius_m`` (horizontal distance on a sphere of radius 6371 km, exact enough for metres),
  else opens a new one. Stations are numbered ``S001, S002, ...`` in order of their first run.
* Combination (:func:`combine`): the valid runs of a station, each ``x_i = (eta, xi)`` with its 2x2
  covariance ``C_i``, give the weighted mean ``m = C sum C_i^-1 x_i``, ``C = (sum C_i^-1)^-1`` (the
  minimum-variance unbiased combination of independent measurements), and
  ``chi2 = sum (x_i - m)^T C_i^-1 (x_i - m)`` with ``2 (n - 1)`` degrees of freedom.
* Consistency: ``p = Q(chi2 | dof)`` below ``alpha`` means the runs disagree beyond their sigmas. Then
  the run farthest from the mean of the others (``d_i = (x_i - m_-i)^T (C_i + C_-i)^-1 (x_i - m_-i)``)
  is flagged, left out, and the rest tested again, while two or more remain. With two runs ``d_1 = d_2``:
  the data cannot say which one is wrong; the later run (the repeat) is flagged and the station keeps
  the first. A flagged run is never averaged in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "EARTH_RADIUS_M", "RunPoint", "StationResult", "chi2_survival", "combine", "distance_m", "group_stations",
]

EARTH_RADIUS_M = 6_371_000.0


@dataclass(frozen=True)
class RunPoint:
    """One run as the combination sees it: id, order key (time), site, DOV (rad) and covariance (rad^2);
    ``x``/``cov`` None for a run that gave no usable DOV (failed or invalid)."""

    run_id: str
    order: tuple[bool | int | str, ...]  # compared as a tuple
    lat_deg: float
    lon_deg: float
    x: NDArray[np.float64] | None = None
    cov: NDArray[np.float64] | None = None


@dataclass
class StationResult:
    station: str
    runs: list[str] = field(default_factory=list)  # every run at the station, in order
    combined: list[str] = field(default_factory=list)  # the runs averaged
    flagged: list[str] = field(default_factory=list)  # valid runs left out as inconsistent
    mean: NDArray[np.float64] | None = None  # (eta, xi), rad
    cov: NDArray[np.float64] | None = None  # 2x2, rad^2
    chi2: float = math.nan  # of the combined runs
    dof: int = 0
    p: float = math.nan
    chi2_all: float = math.nan  # of every valid run, before any was flagged
    p_all: float = math.nan


def distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Great-circle distance on the mean sphere, m (haversine)."""
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2.0 * EARTH_RADIUS_M * math.asin(min(1.0, math.sqrt(a)))


def group_stations(runs: list[RunPoint], radius_m: float) -> dict[str, str]:
    """{run_id: station id}; runs without a finite site get no station."""
    centres: list[tuple[str, float, float]] = []
    out: dict[str, str] = {}
    for r in sorted(runs, key=lambda r: r.order):
        if not (math.isfinite(r.lat_deg) and math.isfinite(r.lon_deg)):
            continue
        best: tuple[float, str] | None = None
        for sid, lat, lon in centres:
            d = distance_m(lat, lon, r.lat_deg, r.lon_deg)
            if d <= radius_m and (best is None or d < best[0]):
                best = (d, sid)
        if best is None:
            sid = f"S{len(centres) + 1:03d}"
            centres.append((sid, r.lat_deg, r.lon_deg))
        else:
            sid = best[1]
        out[r.run_id] = sid
    return out


def chi2_survival(chi2: float, dof: int) -> float:
    """``P(X >= chi2)`` for a chi-square variable with an even number of degrees of freedom (closed form:
    ``exp(-x/2) sum_{j<dof/2} (x/2)^j / j!``)."""
    if dof <= 0 or not math.isfinite(chi2):
        return math.nan
    if dof % 2:
        raise ValueError("chi2_survival: even degrees of freedom only (2 per run here)")
    h = chi2 / 2.0
    term, total = 1.0, 1.0
    for j in range(1, dof // 2):
        term *= h / j
        total += term
    return math.exp(-h) * total


def _mean(xs: list[NDArray[np.float64]], covs: list[NDArray[np.float64]]
          ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    ws = [np.linalg.inv(c) for c in covs]
    C = np.linalg.inv(sum(ws))
    m = C @ sum(w @ x for w, x in zip(ws, xs))
    chi2 = float(sum((x - m) @ w @ (x - m) for w, x in zip(ws, xs)))
    return m, C, chi2


def combine(station: str, runs: list[RunPoint], alpha: float) -> StationResult:
    """Weighted mean and consistency test of a station's runs (see the module docstring)."""
    runs = sorted(runs, key=lambda r: r.order)
    res = StationResult(station, runs=[r.run_id for r in runs])
    good = [(r.run_id, r.x, r.cov) for r in runs if r.x is not None and r.cov is not None]
    if not good:
        return res
    first = True
    while True:
        m, C, chi2 = _mean([x for _, x, _ in good], [cov for _, _, cov in good])
        dof = 2 * (len(good) - 1)
        p = chi2_survival(chi2, dof) if dof else math.nan
        if first:
            res.chi2_all, res.p_all, first = chi2, p, False
        if len(good) < 2 or not (p < alpha):
            break
        worst: int | None = None
        worst_d = -1.0
        for i, (_, x, cov) in enumerate(good):
            others = good[:i] + good[i + 1:]
            m_o, C_o, _ = _mean([o[1] for o in others], [o[2] for o in others])
            e = x - m_o
            d = float(e @ np.linalg.solve(cov + C_o, e))
            if d >= worst_d * (1.0 - 1e-9):  # a tie goes to the later run
                worst, worst_d = i, d
        # the first run's d >= 0 > -1 picks one; only NaN distances leave none (a TypeError before)
        assert worst is not None, "combine: no distance to flag a run by"
        res.flagged.append(good.pop(worst)[0])
    res.combined = [run_id for run_id, _, _ in good]
    res.mean, res.cov, res.chi2, res.dof, res.p = m, C, chi2, dof, p
    return res
