"""core.sway_steps: bumps told from a modelled sway, and what that does to the result.

Before it, a 30" bump under a 36" sway at 8 s went unnoticed (detection limit 177") and the lsq DOV was
5.4"/10.1" off with a 1-sigma of 0.27", reported valid.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dov_align_ros.core.sway_steps import SwayStep, find_sway_steps, sway_frequencies
from dov_align_ros.core.units import ARCSEC
from dov_align_ros.offline.experiments.runner import alignment_config_for
from imu_sim_ros.config import load_sim_config
from imu_sim_ros.simulator import Simulator
from support import short_sim_dict, stream_result

MIN = 2.0 * ARCSEC


def trace(m: int, step_at: float | None, step_arcsec: float, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Per-second rotation vectors: 36" at 8 s about x, 22" at 6 s about y, white noise 0.05", a gyro
    random walk 0.06"/sqrt(s), and a step about x."""
    rng = np.random.default_rng(seed)
    t = np.arange(m) + 0.5
    y = np.zeros((m, 3))
    y[:, 0] = 36.0 * np.sin(2 * math.pi * t / 8.0)
    y[:, 1] = 22.0 * np.sin(2 * math.pi * t / 6.0 + 0.9)
    if step_at is not None:
        y[:, 0] += step_arcsec * (t > step_at)
    y += rng.normal(0, 0.05, y.shape) + np.cumsum(rng.normal(0, 0.06, y.shape), axis=0)
    return t, y * ARCSEC


@pytest.mark.parametrize("m, at, size", [(60, 35.0, 30.0), (60, 8.0, 30.0), (360, 200.0, 5.0),
                                         (360, 300.0, 60.0)])
def test_a_step_under_sway_is_found_with_its_size(m, at, size):
    t, y = trace(m, at, size)
    steps, limit, freqs = find_sway_steps(t, y, MIN, 10.0)
    assert {6.0, 8.0} <= set(np.round(1.0 / freqs, 1).tolist())  # (a step may add long periods)
    assert len(steps) == 1 and limit < 0.5 * size * ARCSEC
    s = steps[0]
    assert t[s.c - 1] < at < t[s.c]
    assert np.linalg.norm(s.step / ARCSEC - [size, 0.0, 0.0]) < 1.0
    assert s.sigma < 0.5 * ARCSEC


@pytest.mark.parametrize("m", [60, 360])
def test_sway_alone_has_no_step(m):
    t, y = trace(m, None, 0.0, seed=3)
    steps, limit, freqs = find_sway_steps(t, y, MIN, 10.0)
    assert len(freqs) >= 2 and steps == [] and limit < 10 * ARCSEC


def kinked_trace(m: int, seed: int, step_arcsec: float = 0.0):
    """:func:`trace` plus a gyro bias of 0.06"/s in the IMU's x/y: at rest for 60 s it drifts the trace
    by 3.6", then the table turns at 12 deg/s and the drift averages out (a bend, no step), and its drift
    columns ``int cos(theta) dt``, ``int sin(theta) dt``. ``step_arcsec``: a bump about y at 200 s."""
    t, y = trace(m, None, 0.0, seed)
    theta = np.where(t > 60.0, math.radians(12.0) * (t - 60.0), 0.0)
    D = np.column_stack([np.cumsum(np.cos(theta)) - 0.5 * np.cos(theta),
                         np.cumsum(np.sin(theta)) - 0.5 * np.sin(theta)])
    bias = 0.06 * ARCSEC * np.array([1.0, -0.6]) / math.hypot(1.0, 0.6)
    y[:, 0] += D[:, 0] * bias[0] - D[:, 1] * bias[1]
    y[:, 1] += D[:, 1] * bias[0] + D[:, 0] * bias[1]
    y[:, 1] += step_arcsec * ARCSEC * (t > 200.0)
    return t, y, D


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_a_gyro_bias_bend_where_the_table_starts_is_no_bump(seed):
    """Seen on gentle sway (seed 16 of experiment motion): the bend was fitted as a 2.2" bump, which the
    reference then took out of the later data: the lsq DOV 2.27" off at 19 of its sigmas, valid."""
    t, y, D = kinked_trace(360, seed)
    bare, _, _ = find_sway_steps(t, y, MIN, 10.0)
    steps, limit, _ = find_sway_steps(t, y, MIN, 10.0, drift=D)
    assert steps == [] and limit == pytest.approx(MIN)
    assert len(bare) == 1  # without the drift columns the bend is a "bump" (16 of seeds 1-20)


def test_a_bump_beside_the_bend_is_found_with_its_size():
    t, y, D = kinked_trace(360, 1, step_arcsec=5.0)
    steps, _, _ = find_sway_steps(t, y, MIN, 10.0, drift=D)
    assert len(steps) == 1 and t[steps[0].c - 1] < 200.0 < t[steps[0].c]
    assert np.linalg.norm(steps[0].step / ARCSEC - [0.0, 5.0, 0.0]) < 0.5
    base = steps[0].baseline_at(t)  # the model before the step, drift included, follows the trace
    assert np.abs((y - base)[t < 190.0] / ARCSEC).max() < 1.5


def test_no_sway_leaves_the_local_detector_to_it():
    rng = np.random.default_rng(2)
    t = np.arange(120) + 0.5
    y = np.cumsum(rng.normal(0, 0.06, (120, 3)), axis=0) * ARCSEC + 1e-6 * t[:, None]  # drift, Earth
    assert len(sway_frequencies(t, y)) == 0
    steps, limit, freqs = find_sway_steps(t, y, MIN, 10.0)
    assert steps == [] and math.isnan(limit) and len(freqs) == 0


def test_the_sway_mean_over_an_interval_is_the_integral_of_the_model():
    s = SwayStep(5, np.zeros(3), 0.0, np.array([1 / 8.0, 1 / 6.0]),
                 np.array([[0, 0, 0], [0, 0, 0], [1.0, 0, 0], [0.5, 0, 0], [0, 2.0, 0], [0, -1.0, 0]]), 30.0)
    tt = np.linspace(3.0, 17.5, 200001)
    ref = s.baseline_at(tt).mean(axis=0)
    assert np.allclose(s.mean_over(3.0, 17.5), ref, atol=1e-4)


def test_a_bump_hidden_in_sway_is_found_and_the_dov_holds():
    """60-s run (rest 10 s, then 600 deg in 50 s), 36" pitch sway at 8 s, a 30" pitch bump at 35 s: the
    bump is found within a second of its time with its size, the detection limit is a few arcseconds,
    and the published DOV is within 3 of its 1-sigmas of the truth (the reference: the mean before the
    bump)."""
    data = short_sim_dict(duration_s=60.0, rest_s=10.0, move_deg=600.0, move_s=50.0)
    data["motion"] = {"sway": [{"axis": "pitch", "amplitude_deg": 0.01, "period_s": 8.0}],
                      "bumps": [{"time_s": 35.0, "duration_s": 0.5, "rotation_arcsec": [30.0, 0.0, 0.0]}]}
    sim = Simulator(load_sim_config(data), seed=1)
    cfg = dataclasses.replace(alignment_config_for(sim), coarse_s=20.0, fine_s=40.0, reuse_s=0.0)
    res = stream_result(sim, cfg)
    bumps = res.base_motion["bumps"]
    assert len(bumps) == 1 and abs(bumps[0]["time_s"] - 35.0) < 1.0
    assert abs(bumps[0]["size_arcsec"] - 30.0) < 2.0
    assert res.base_motion["bump_detection_limit_arcsec"] < 10.0
    tr = sim.truth
    est = res.dov[res.dov_primary]
    assert res.valid
    assert abs(est.eta_rad - tr.eta_rad) < 3 * est.eta_sigma_rad
    assert abs(est.xi_rad - tr.xi_rad) < 3 * est.xi_sigma_rad


@pytest.mark.slow
def test_gentle_sway_draw_16_finds_no_bump_and_its_dov_holds():
    """experiment motion, gentle sway, seed 16: the x/y gyro biases' bend where the table starts was a
    2.2" "bump" (limit 2.0"), and the lsq DOV 2.27" off with a 1-sigma of 0.12", reported valid."""
    from dov_align_ros.offline.experiments.motion import CLASSES, one_run

    r = one_run(CLASSES["gentle sway"], seed=16)
    assert r["valid"] and r["bumps"] == 0
    for key in ("eta", "xi"):
        assert abs(r["lsq"][f"{key}_arcsec"]) < 3.0 * r["lsq"][f"{key}_sigma_arcsec"]
