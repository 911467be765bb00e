"""A synthetic DOV campaign for the survey test and benchmark: a grid of stations with known, different
DOVs and sites, some measured twice (one of them three times), and repeats corrupted by an error no run
can see in itself: a z accelerometer bias, which leaks into the DOV as ``nabla_z sin(tilt) / g``
(pitfall 3: 200 ug on the 10 deg tilt move it by 7.2", some 20 of its sigmas) while every integrity
check of the run passes.

Short runs keep it fast: 20 Hz, 40 s (2 s still, then 480 deg of rotation), the lsq DOV over all of it
(``PARAMS``: coarse 10 s, fine 30 s): 1-sigma about 0.3".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from dov_align_ros.offline.writer import write_simulation
from imu_sim_ros.config import load_sim_config
from imu_sim_ros.simulator import Simulator

ROOT = Path(__file__).resolve().parents[1]
PARAMS = {"coarse_s": 10.0, "fine_s": 30.0, "reuse_s": 0.0, "dov_estimator": "lsq"}
LAT0, LON0, DLAT, DLON = 34.0, 108.7, 0.01, 0.012
DAY_S = 86400.0


@dataclass(frozen=True)
class CampaignRun:
    bag: Path
    station: int  # grid index
    lat_deg: float
    lon_deg: float
    eta_arcsec: float  # truth
    xi_arcsec: float
    repeat: int  # 0: first visit
    corrupted: bool


def dov_field(row: int, col: int) -> tuple[float, float]:
    """The known DOV (arcsec) of grid station (row, col): smooth, different everywhere."""
    return (round(4.0 + 6.0 * math.sin(0.5 * col) - 0.8 * row, 3),
            round(-3.0 + 1.5 * row + 2.0 * math.cos(0.7 * col), 3))


def base_config():
    cfg = load_sim_config(ROOT / "config" / "sim_table1.yaml")
    return cfg.replace(**{"time.rate_hz": 20.0, "time.duration_s": 40.0,
                          "turntable.sequence": [{"rest_s": 2.0}, {"move_deg": 480.0, "duration_s": 38.0}]})


def plan(rows: int = 6, cols: int = 8, repeats: tuple[int, ...] = (5, 17, 30),
         corrupted_repeat: int = 40, triple: int = 22) -> list[tuple[int, int, int, float]]:
    """(station, repeat, row/col index packed as station, z bias ug) of every run, in visit order."""
    n = rows * cols
    runs = [(s, 0, 0.0) for s in range(n)]
    runs += [(s, 1, 0.0) for s in repeats]
    runs += [(corrupted_repeat, 1, 200.0)]
    runs += [(triple, 1, -150.0), (triple, 2, 0.0)]  # the middle visit of three is the corrupted one
    return [(s, rep, cols, bias) for s, rep, bias in runs]


def make_campaign(out: Path, rows: int = 6, cols: int = 8, storage: str = "mcap", **kw) -> list[CampaignRun]:
    """Write the campaign's bags (and their truth sidecars) into ``out``; the runs, in visit order."""
    out.mkdir(parents=True, exist_ok=True)
    base = base_config()
    runs = []
    for k, (s, rep, ncol, bias) in enumerate(plan(rows, cols, **kw)):
        row, col = divmod(s, ncol)
        eta, xi = dov_field(row, col)
        lat = LAT0 + row * DLAT + rep * 2e-5  # a repeat is set up again about 2 m away
        lon = LON0 + col * DLON
        cfg = base.replace(**{
            "site.latitude_deg": lat, "site.longitude_deg": lon, "site.height_m": 400.0 + 10.0 * row,
            "dov.eta_arcsec": eta, "dov.xi_arcsec": xi, "attitude.heading_deg": (30.0 + 37.0 * k) % 360.0,
            "time.start_time_s": 1.7e9 + rep * DAY_S + 600.0 * s,
            "imu.accel_bias_ug": [100.0, 100.0, bias]}, seed=1000 + k)
        bag = out / f"st{s:02d}_v{rep}"
        write_simulation(Simulator(cfg), bag, storage, progress=False)
        runs.append(CampaignRun(bag, s, lat, lon, eta, xi, rep, bias != 0.0))
    return runs


def write_params(path: Path) -> Path:
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": PARAMS}}))
    return path
