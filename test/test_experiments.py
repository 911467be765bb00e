"""The paper's experiments reproduce (and, with the encoder least squares, beat) the paper's figures."""

from __future__ import annotations

import json

import pytest

from dov_align_ros.offline.cli import main
from dov_align_ros.offline.experiments.cli import run_experiment

pytestmark = pytest.mark.slow  # the paper's Monte Carlo experiments (~100 s of CPU)


@pytest.fixture(scope="module")
def table2():
    return run_experiment("table2", runs=10, seed=1)


def test_table2_kalman_matches_paper_accuracy(table2):
    k = table2["estimators"]["kalman"]
    assert len(k["runs"]) == 10
    assert k["rmse_eta_arcsec"] <= 0.5 and k["rmse_xi_arcsec"] <= 0.5  # paper: 0.349", 0.479"


def test_table2_best_estimator_near_the_accelerometer_limit(table2):
    best = table2["estimators"]["lsq"]
    assert best["rmse_eta_arcsec"] <= 0.2 and best["rmse_xi_arcsec"] <= 0.2
    # and it does beat the Kalman filter, as the noise floors say it should
    k = table2["estimators"]["kalman"]
    assert best["rmse_eta_arcsec"] ** 2 + best["rmse_xi_arcsec"] ** 2 < \
        k["rmse_eta_arcsec"] ** 2 + k["rmse_xi_arcsec"] ** 2


def test_table2_z_bias_leaks_as_predicted(table2):
    """A 100 ug z bias moves every estimator by nabla_z sin(tilt)/g (3.6"), which nothing separates."""
    z = table2["with_z_bias"]
    assert z["z_bias_leak_arcsec"] == pytest.approx(3.59, abs=0.02)
    for name in ("kalman", "lsq"):
        base, moved = table2["estimators"][name], z["estimators"][name]
        shift = ((moved["mean_eta_arcsec"] - base["mean_eta_arcsec"]) ** 2
                 + (moved["mean_xi_arcsec"] - base["mean_xi_arcsec"]) ** 2) ** 0.5
        assert shift == pytest.approx(z["z_bias_leak_arcsec"], abs=0.25)


@pytest.fixture(scope="module")
def table3():
    return run_experiment("table3", seed=1)


def test_table3_errors_follow_the_dov_term_of_eq60(table3):
    for name, c in table3["cases"].items():
        # the heading's noise (~30") swamps its absolute value; the DOV's effect on it is the change
        assert c["change_from_case5_arcsec"]["heading"] == pytest.approx(
            c["predicted_dov_term_arcsec"]["heading"], abs=1.0), name
        for axis in ("pitch", "roll"):
            predicted = c["predicted_dov_term_arcsec"][axis]
            assert c["measured_arcsec"][axis] == pytest.approx(predicted, abs=1.0), (name, axis)
            # with the same noise draw, the DOV's own effect matches eq. 60 much closer
            assert c["change_from_case5_arcsec"][axis] == pytest.approx(predicted, abs=0.1), (name, axis)


def test_table3_gravity_anomaly_has_no_effect(table3):
    c1, c4 = table3["cases"]["case1"], table3["cases"]["case4"]
    for axis in ("pitch", "roll", "heading"):
        assert c4["measured_arcsec"][axis] == pytest.approx(c1["measured_arcsec"][axis], abs=0.2), axis


def test_compensation_heading_change_is_eta_tan_l(tmp_path):
    out = tmp_path / "comp.json"
    assert main(["experiment", "compensation", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    for name, p in res["profiles"].items():
        predicted = p["predicted_heading_change_arcsec"]
        # eq. 60 is the inertial-frame (coarse) alignment's error equation
        assert p["coarse"]["heading_change_arcsec"] == pytest.approx(predicted, abs=1.0), name
        # the full 15-state filter (dg^n states on) follows eq. 60 too
        assert p["fine_dg"]["heading_change_arcsec"] == pytest.approx(predicted, abs=1.0), name
        # without them its drift states take part of the DOV tilt: within 2" (see the report)
        assert p["fine"]["heading_change_arcsec"] == pytest.approx(predicted, abs=2.0), name
    for name in ("dual_position", "continuous_rotation"):
        for stage in ("fine", "fine_dg"):
            w = res["profiles"][name][stage]["with"]["attitude_errors_arcsec"]
            assert abs(w["pitch"]) < 1.0 and abs(w["roll"]) < 1.0, name  # Figs. 16-17: "about zero"


def test_experiment_cli_rejects_bad_runs(capsys):
    assert main(["experiment", "table2", "--runs", "0"]) == 2
    assert "--runs" in capsys.readouterr().err


def test_bench_writes_samples_per_second(tmp_path):
    out = tmp_path / "bench.json"
    assert main(["bench", "--repeat", "1", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["samples"] == 36000 and res["phase"] == "done" and res["samples_per_s"] > 0


def test_heading_experiment_both_estimators_on_the_same_draws(tmp_path):
    out = tmp_path / "heading.json"
    assert main(["experiment", "heading", "--runs", "3", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    lsq, kalman = res["estimators"]["lsq"], res["estimators"]["kalman"]
    # the lsq 1-sigma is the gyrocompass limit over the 300 s of rotation; the filter's is above it
    assert lsq["sigma_arcsec"] == pytest.approx(res["limit_arcsec"], rel=0.03)
    assert kalman["sigma_arcsec"] > lsq["sigma_arcsec"]
    # noise-free: no leak of the 0.01 deg/h z drift on the 10 deg tilt (it alone would be 29"); the lsq
    # keeps only its DOV term (theory.lsq_heading_misalignment_from_dov: 1.67" for 5"/18")
    assert abs(lsq["noise_free_arcsec"]) < 3.0 and abs(kalman["noise_free_arcsec"]) < 5.0
    assert len(lsq["errors_arcsec"]) == len(kalman["errors_arcsec"]) == 3
