"""``dov-align survey``: a synthetic campaign (test/campaign.py: 54 bags over a 6 x 8 grid of stations with
known DOVs, four stations measured twice, one three times, two repeats corrupted by a z accelerometer
bias no run can see in itself, plus one unreadable bag) replayed into one table and one map; the same
table through a local Dask cluster; an interrupted survey resumed.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from campaign import make_campaign, write_params
from dov_align_ros.core.survey_stats import RunPoint, chi2_survival, combine, distance_m, group_stations
from dov_align_ros.core.units import ARCSEC
from support import cli_env, run_cli, run_cli_process

N_STATIONS = 48


# ------------------------------------------------------------------------------------------------
# the combination, on numbers
def test_chi2_survival_closed_form():
    assert chi2_survival(0.0, 2) == 1.0
    assert chi2_survival(4.0, 2) == pytest.approx(math.exp(-2.0))
    assert chi2_survival(9.487729, 4) == pytest.approx(0.05, abs=1e-6)  # tables: 95 % point of chi2(4)
    assert chi2_survival(23.209251, 10) == pytest.approx(0.01, abs=1e-6)


def _pt(rid, t, eta, xi, s=0.3, lat=34.0, lon=108.0):
    return RunPoint(rid, (t,), lat, lon, np.array([eta, xi]) * ARCSEC, np.diag([s, s]) ** 2 * ARCSEC**2)


def test_weighted_mean_test_and_flagging():
    # consistent repeats: averaged, p well above alpha, the mean weighted by 1/sigma^2
    st = combine("S", [_pt("a", 1, 5.0, 18.0, 0.2), _pt("b", 2, 5.3, 17.9, 0.4)], 0.01)
    assert st.flagged == [] and st.combined == ["a", "b"] and st.p > 0.1
    assert st.mean[0] / ARCSEC == pytest.approx((5.0 / 0.04 + 5.3 / 0.16) / (1 / 0.04 + 1 / 0.16))
    assert math.sqrt(st.cov[0, 0]) / ARCSEC == pytest.approx(1 / math.sqrt(1 / 0.04 + 1 / 0.16))
    # two disagreeing runs: the later one (the repeat) is flagged, never averaged in
    st = combine("S", [_pt("late", 2, 12.0, 18.0), _pt("first", 1, 5.0, 18.0)], 0.01)
    assert st.flagged == ["late"] and st.combined == ["first"] and st.p_all < 1e-6
    assert st.mean[0] / ARCSEC == pytest.approx(5.0)
    # three runs, the middle one wrong: the one far from the others' mean goes, whatever its time
    st = combine("S", [_pt("a", 1, 5.0, 18.0), _pt("bad", 2, 5.0, 25.0), _pt("c", 3, 5.2, 18.1)], 0.01)
    assert st.flagged == ["bad"] and st.combined == ["a", "c"] and st.p > 0.01
    # a run with no DOV (invalid) is at the station but not combined
    st = combine("S", [_pt("a", 1, 5.0, 18.0), RunPoint("x", (2,), 34.0, 108.0)], 0.01)
    assert st.runs == ["a", "x"] and st.combined == ["a"] and st.dof == 0


def test_stations_by_distance():
    d = distance_m(34.0, 108.0, 34.0 + 1e-4, 108.0)
    assert d == pytest.approx(11.12, abs=0.01)  # 1e-4 deg of latitude
    pts = [RunPoint("a", (1,), 34.0, 108.0), RunPoint("b", (2,), 34.00005, 108.0),  # 5.6 m: the same
           RunPoint("c", (3,), 34.001, 108.0), RunPoint("d", (4,), math.nan, math.nan)]
    assert group_stations(pts, 10.0) == {"a": "S001", "b": "S001", "c": "S002"}
    assert group_stations(pts, 1.0) == {"a": "S001", "b": "S002", "c": "S003"}


# ------------------------------------------------------------------------------------------------
# the campaign (about 20 s to make: every test on it is marked slow)
@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("survey")
    runs = make_campaign(tmp / "bags")
    broken = tmp / "bags" / "zz_broken"
    broken.mkdir()
    (broken / "metadata.yaml").write_text("rosbag2_bagfile_information: [not a bag\n")
    params = write_params(tmp / "params.yaml")
    out = tmp / "out"
    t0 = time.monotonic()
    proc = run_cli_process("survey", tmp / "bags", "--out", out, "--params-file", params, "--workers", "2",
                   "--no-progress", timeout=1200)
    wall = time.monotonic() - t0
    return {"tmp": tmp, "runs": runs, "broken": broken, "params": params, "out": out, "proc": proc,
            "wall": wall}


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.slow
def test_campaign_table_flags_the_corrupted_repeats(campaign):
    proc, runs = campaign["proc"], campaign["runs"]
    assert len(runs) >= 50
    assert proc.returncode == 3, proc.stderr  # one bag failed: the tables are written, the status says so
    rows = _rows(campaign["out"] / "survey.csv")
    by_bag = {Path(r["source"]).name: r for r in rows}
    assert len(rows) == len(runs) + 1 and set(by_bag) == {r.bag.name for r in runs} | {"zz_broken"}
    bad = by_bag["zz_broken"]
    assert bad["status"] == bad["consistency"] == "failed" and "cannot read bag" in bad["failure"]
    assert f"failed    {campaign['broken']}" in proc.stdout
    for run in runs:
        row = by_bag[run.bag.name]
        assert row["status"] == "ok", row  # the corruption passes every check of the run itself
        assert row["software_commit"] and len(row["params_hash"]) == 12
        repeated = sum(r.station == run.station and not r.corrupted for r in runs) > 1
        want = "inconsistent" if run.corrupted else ("combined" if repeated else "single")
        assert row["consistency"] == want, (run, row["consistency"], row["station_p"])
    # one station per grid point: the repeats (2 m away) joined their station
    assert len({r["station"] for r in rows if r["station"]}) == N_STATIONS
    assert len({r["params_hash"] for r in rows}) == 1
    stations = _rows(campaign["out"] / "stations.csv")
    assert len(stations) == N_STATIONS
    flagged = [s for s in stations if int(s["flagged"])]
    assert len(flagged) == 2 and all(float(s["p_all_valid"]) < 0.01 for s in flagged)
    assert all(s["p"] == "" or float(s["p"]) >= 0.01 for s in stations)  # what is combined is consistent


@pytest.mark.slow
def test_recovered_dovs_within_their_sigmas(campaign):
    rows = {Path(r["source"]).name: r for r in _rows(campaign["out"] / "survey.csv")}
    z_run, z_station = [], []
    for run in campaign["runs"]:
        row = rows[run.bag.name]
        truth = (float(row["truth_eta_arcsec"]), float(row["truth_xi_arcsec"]))
        assert truth == (run.eta_arcsec, run.xi_arcsec)
        if run.corrupted:
            continue
        for c, truth in (("eta", run.eta_arcsec), ("xi", run.xi_arcsec)):
            z_run.append((float(row[f"{c}_arcsec"]) - truth) / float(row[f"{c}_sigma_arcsec"]))
            z_station.append((float(row[f"station_{c}_arcsec"]) - truth)
                             / float(row[f"station_{c}_sigma_arcsec"]))
        assert abs(float(row["eta_xi_corr"])) < 0.1
    z_run, z_station = np.array(z_run), np.array(z_station)
    # the 1-sigmas are right: errors / sigma have unit RMS (about 100 draws: 1 +- 0.15), none beyond 4
    assert 0.7 < math.sqrt(np.mean(z_run**2)) < 1.4, np.sqrt(np.mean(z_run**2))
    assert np.max(np.abs(z_run)) < 4.0 and np.max(np.abs(z_station)) < 4.0
    assert 0.5 < np.mean(np.abs(z_run) < 1.0) < 0.85  # about 68 % within 1 sigma


@pytest.mark.slow
def test_geojson_and_map_show_every_run_and_station(campaign):
    out = campaign["out"]
    doc = json.loads((out / "survey.geojson").read_text())
    rows = _rows(out / "survey.csv")
    assert doc["type"] == "FeatureCollection" and len(doc["features"]) == len(rows)
    for f, row in zip(doc["features"], rows):
        p = f["properties"]
        assert f["id"] == row["run_id"] == p["run_id"] and p["status"] == row["status"]
        if row["status"] == "failed":
            assert f["geometry"] is None
            continue
        lon, lat, h = f["geometry"]["coordinates"]
        assert (lat, lon) == pytest.approx((float(row["latitude_deg"]), float(row["longitude_deg"])))
        assert p["eta_arcsec"] == pytest.approx(float(row["eta_arcsec"])) and isinstance(p["valid"], bool)
    assert (out / "survey.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from dov_align_ros.core.survey_table import rebuild
    from dov_align_ros.offline.survey_map import write_survey_map

    drawn = write_survey_map(rebuild(out), campaign["tmp"] / "again.png")
    stations = {s["station"] for s in _rows(out / "stations.csv")}
    assert set(drawn.stations) == stations and not drawn.stations_without_dov
    flagged = {r["run_id"] for r in rows if r["consistency"] == "inconsistent"}
    assert set(drawn.flagged_runs) == flagged and len(flagged) == 2
    # arrows to scale: 0.8 of the station spacing for the largest DOV
    biggest = max(math.hypot(float(r["station_eta_arcsec"]), float(r["station_xi_arcsec"]))
                  for r in rows if r["station_eta_arcsec"])
    assert 0.3 < drawn.km_per_arcsec * biggest < 1.5


@pytest.mark.slow
def test_second_survey_replays_only_the_failed_bag(campaign):
    out = campaign["out"]
    before = {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")}
    table = (out / "survey.csv").read_bytes()
    proc = run_cli_process("survey", campaign["tmp"] / "bags", "--out", out, "--params-file",
                           campaign["params"], "--workers", "2", "--no-progress", "--no-map")
    assert proc.returncode == 3, proc.stderr
    assert f"1 replayed now, {len(campaign['runs'])} resumed" in proc.stdout, proc.stdout
    after = {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")}
    changed = [n for n in after if after[n] != before[n]]
    assert len(changed) == 1 and (out / "survey.csv").read_bytes() == table


@pytest.mark.slow
def test_dask_cluster_gives_the_identical_table(campaign, tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    monkeypatch.setenv("PYTHONPATH", cli_env()["PYTHONPATH"])  # the workers import this source tree
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  host="127.0.0.1") as cluster:
        out = tmp_path / "dask"
        proc = run_cli_process("survey", campaign["tmp"] / "bags", "--out", out, "--params-file",
                               campaign["params"], "--scheduler", cluster.scheduler_address, "--no-progress",
                               timeout=1200)
    assert proc.returncode == 3, proc.stderr
    assert "Dask scheduler" in proc.stderr
    for name in ("survey.csv", "stations.csv", "survey.geojson"):
        assert (out / name).read_bytes() == (campaign["out"] / name).read_bytes(), name


@pytest.mark.slow
def test_interrupted_survey_resumes_without_redoing(campaign, tmp_path):
    bags = [str(r.bag) for r in campaign["runs"][:8]]
    out = tmp_path / "resume"
    cmd = [sys.executable, "-m", "dov_align_ros.offline.cli", "survey", *bags, "--out", str(out),
           "--params-file", str(campaign["params"]), "--workers", "1", "--no-progress", "--no-map"]
    proc = subprocess.Popen(cmd, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and len(list((out / "runs").glob("*.json"))) < 3:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    done = {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")}
    assert 3 <= len(done) < 8, done
    partial = _rows(out / "survey.csv")  # the tables hold what was done when it stopped
    assert len(partial) == len(done)
    again = run_cli_process("survey", *bags, "--out", out, "--params-file", campaign["params"],
                            "--workers", "2", "--no-progress", "--no-map")
    assert again.returncode == 0, again.stderr
    assert f"{8 - len(done)} replayed now, {len(done)} resumed" in again.stdout, again.stdout
    assert all((out / "runs" / n).stat().st_mtime_ns == t for n, t in done.items())  # not redone
    full = {r["run_id"]: r for r in _rows(campaign["out"] / "survey.csv")}
    rows = _rows(out / "survey.csv")
    assert len(rows) == 8
    keys = ("source", "eta_arcsec", "xi_arcsec", "eta_sigma_arcsec", "xi_sigma_arcsec", "eta_xi_corr",
            "time_utc")
    for r in rows:
        assert {k: r[k] for k in keys} == {k: full[r["run_id"]][k] for k in keys}


def test_simulate_takes_a_station_site_and_dov(tmp_path):
    bag = tmp_path / "station"
    config = os.fspath(Path(__file__).parents[1] / "config" / "sim_table1.yaml")
    proc = run_cli("simulate", "--config", config, "--out", bag, "--set", "time.duration_s=2",
                   "--set", "site.latitude_deg=47.25", "--set", "dov.eta_arcsec=-7.5",
                   "--set", "dov.xi_arcsec=3")
    assert proc.returncode == 0, proc.stderr
    truth = json.loads((tmp_path / "station.truth.json").read_text())
    assert (truth["lat_deg"], truth["eta_arcsec"], truth["xi_arcsec"]) == (47.25, -7.5, 3.0)
    bad = run_cli("simulate", "--config", config, "--out", tmp_path / "b2", "--set", "dov.eta_arcsec")
    assert bad.returncode == 2 and "KEY=VALUE" in bad.stderr and not (tmp_path / "b2").exists()
