"""``survey.png``: the stations of a survey on a map, with DOV arrows to scale and 1-sigma ellipses.

Projection: local equirectangular about the campaign's centre (``x = R cos(lat_0) dlon``,
``y = R dlat``, km): true to scale over the few tens of km a DOV campaign spans, no map library needed.
The DOV ``(eta, xi)`` is a horizontal vector (east, north) in arcseconds; one scale for every arrow and
every ellipse (their tips carry the ellipse), drawn in the legend as a reference arrow. Stations with a
combined result: black arrow from the station's combined mean; a flagged (inconsistent) run: orange
dashed arrow of its own value; a station without a valid run: red cross; a run without a site (a failed
bag) is listed in the title count only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.survey_stats import EARTH_RADIUS_M
from ..core.survey_table import SurveyTables

__all__ = ["SurveyMap", "ellipse_points", "project", "write_survey_map"]


@dataclass
class SurveyMap:
    """What :func:`write_survey_map` drew: the file, the stations with an arrow and ellipse, those marked
    without a valid run, the flagged runs' own arrows and the invalid or failed runs' crosses."""

    path: Path
    stations: list[str] = field(default_factory=list)
    stations_without_dov: list[str] = field(default_factory=list)
    flagged_runs: list[str] = field(default_factory=list)
    invalid_runs: list[str] = field(default_factory=list)
    km_per_arcsec: float = math.nan


def project(lat_deg, lon_deg, lat0: float, lon0: float) -> tuple[np.ndarray, np.ndarray]:
    """Local equirectangular projection, km east and north of (lat0, lon0)."""
    lat, lon = np.asarray(lat_deg, dtype=float), np.asarray(lon_deg, dtype=float)
    x = np.radians(lon - lon0) * math.cos(math.radians(lat0)) * EARTH_RADIUS_M / 1000.0
    y = np.radians(lat - lat0) * EARTH_RADIUS_M / 1000.0
    return x, y


def ellipse_points(cov: np.ndarray, n: int = 48) -> np.ndarray:
    """(n, 2) points of the 1-sigma ellipse of a 2x2 covariance, about the origin."""
    w, v = np.linalg.eigh(np.asarray(cov, dtype=float))
    t = np.linspace(0.0, 2.0 * math.pi, n)
    circle = np.column_stack([np.cos(t), np.sin(t)])
    return circle * np.sqrt(np.clip(w, 0.0, None)) @ v.T


def _cov_arcsec(row: dict, prefix: str = "") -> np.ndarray:
    se, sx = row[f"{prefix}eta_sigma_arcsec"], row[f"{prefix}xi_sigma_arcsec"]
    c = (row.get(f"{prefix}eta_xi_corr") or 0.0) * se * sx
    return np.array([[se * se, c], [c, sx * sx]])


def write_survey_map(tables: SurveyTables, path: str | Path, title: str = "DOV survey") -> SurveyMap:
    """Draw the survey map into ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    drawn = SurveyMap(path)
    sited = [r for r in tables.runs
             if r.get("latitude_deg") is not None and r.get("longitude_deg") is not None]
    fig, ax = plt.subplots(figsize=(9, 8))
    if not sited:
        ax.text(0.5, 0.5, "no run with a site", ha="center", va="center", transform=ax.transAxes)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return drawn
    lats = np.array([r["latitude_deg"] for r in sited])
    lons = np.array([r["longitude_deg"] for r in sited])
    lat0, lon0 = float(np.mean(lats)), float(np.mean(lons))
    x, y = project(lats, lons, lat0, lon0)
    extent = max(float(np.ptp(x)), float(np.ptp(y)), 1e-3)
    stations = [s for s in tables.stations if s.get("latitude_deg") is not None]
    dovs = [math.hypot(s["eta_arcsec"], s["xi_arcsec"]) for s in stations if s.get("eta_arcsec") is not None]
    dovs += [math.hypot(r["eta_arcsec"], r["xi_arcsec"]) for r in sited
             if r["consistency"] == "inconsistent" and r.get("eta_arcsec") is not None]
    biggest = max(dovs) if dovs else 1.0
    spacing = extent / max(1.0, math.sqrt(len(stations)))  # typical distance between stations
    km_per_arcsec = drawn.km_per_arcsec = 0.8 * spacing / max(biggest, 1e-9)
    ref = _nice(biggest)

    def arrow(x0, y0, eta, xi, **kw):
        ax.annotate("", xy=(x0 + eta * km_per_arcsec, y0 + xi * km_per_arcsec), xytext=(x0, y0),
                    arrowprops=dict(arrowstyle="-|>", shrinkA=0, shrinkB=0, mutation_scale=9, **kw))

    ax.scatter(x, y, s=10, c="0.5", zorder=2, label="run site")
    for s in stations:
        sx, sy = project(s["latitude_deg"], s["longitude_deg"], lat0, lon0)
        sx, sy = float(sx), float(sy)
        if s.get("eta_arcsec") is None:
            ax.plot(sx, sy, "x", color="red", ms=9, mew=2, zorder=4)
            drawn.stations_without_dov.append(s["station"])
            continue
        drawn.stations.append(s["station"])
        eta, xi = s["eta_arcsec"], s["xi_arcsec"]
        arrow(sx, sy, eta, xi, color="black", lw=1.3)
        e = ellipse_points(_cov_arcsec(s)) * km_per_arcsec
        ax.plot(sx + eta * km_per_arcsec + e[:, 0], sy + xi * km_per_arcsec + e[:, 1], color="tab:blue",
                lw=1.0, zorder=3)
        label = s["station"] + (f" x{s['combined']}" if s["combined"] > 1 else "")
        ax.annotate(label, (sx, sy), xytext=(3, -9), textcoords="offset points", fontsize=7, color="0.3")
    flagged = [r for r in sited if r["consistency"] == "inconsistent"]
    for r in flagged:
        rx, ry = project(r["latitude_deg"], r["longitude_deg"], lat0, lon0)
        arrow(float(rx), float(ry), r["eta_arcsec"], r["xi_arcsec"], color="tab:orange", lw=1.2, ls="--")
        drawn.flagged_runs.append(r["run_id"])
    invalid_runs = [r for r in sited if r["consistency"] in ("invalid", "failed")]
    for r in invalid_runs:
        rx, ry = project(r["latitude_deg"], r["longitude_deg"], lat0, lon0)
        ax.plot(float(rx), float(ry), "x", color="red", ms=6, mew=1.2, zorder=4)
        drawn.invalid_runs.append(r["run_id"])
    # legend: the reference arrow and the markers
    lx, ly = float(np.min(x)), float(np.max(y)) + 0.12 * extent
    arrow(lx, ly, ref, 0.0, color="black", lw=1.3)
    ax.annotate(f'{ref:g}" DOV (ellipses: 1-sigma, same scale)', (lx + ref * km_per_arcsec, ly),
                xytext=(5, -3), textcoords="offset points", fontsize=8)
    handles = [plt.Line2D([], [], color="black", lw=1.3, label="station DOV (weighted mean)"),
               plt.Line2D([], [], color="tab:blue", lw=1.0, label="1-sigma ellipse"),
               plt.Line2D([], [], color="tab:orange", ls="--", lw=1.2, label="repeat flagged inconsistent"),
               plt.Line2D([], [], color="red", marker="x", ls="", label="invalid or failed run")]
    ax.legend(handles=handles, loc="lower right", fontsize=8)
    failed_nosite = sum(1 for r in tables.runs if r not in sited)
    ax.set_title(f"{title}: {len(tables.runs)} runs, {len(stations)} stations "
                 f"({len(drawn.stations)} with a DOV), "
                 f"{len(flagged)} flagged, {len(invalid_runs) + failed_nosite} invalid/failed\n"
                 f"local projection about {lat0:.5f} N {lon0:.5f} E", fontsize=10)
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    ax.set_aspect("equal", adjustable="box")
    pad = 0.15 * extent + spacing
    ax.set_xlim(float(np.min(x)) - pad, float(np.max(x)) + pad)
    ax.set_ylim(float(np.min(y)) - pad, float(np.max(y)) + pad + 0.1 * extent)
    ax.grid(True, color="0.9")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return drawn


def _nice(v: float) -> float:
    """A round reference length near ``v`` (1, 2, 5 x 10^k)."""
    if not v > 0.0 or not math.isfinite(v):
        return 1.0
    k = math.floor(math.log10(v))
    for m in (5.0, 2.0, 1.0):
        if m * 10**k <= v:
            return m * 10**k
    return 10**k
