"""Declared accelerometer errors that no rotation about z separates from the DOV (horizontal-minus-vertical
scale, a turn of the triad about z) widen both estimators' DOV 1-sigma, so a result stays right within
its sigma on a tilted base; on a level base they cost nothing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dov_align_ros.core.dov_lsq import systematic_dov_sigma
from dov_align_ros.core.rotations import euler_to_dcm
from dov_align_ros.core.units import ARCSEC
from dov_align_ros.offline.experiments.runner import load_scenario, run_alignment

G = 9.79


def test_systematic_sigma_is_scale_times_tilt_and_vanishes_level():
    level = euler_to_dcm(0.0, 0.0, math.radians(30.0))
    assert max(systematic_dov_sigma(level, G, 100e-6, 30 * ARCSEC)) < 1e-12
    pitched = euler_to_dcm(math.radians(10.0), 0.0, math.radians(30.0))
    s_eta, s_xi = systematic_dov_sigma(pitched, G, 30e-6, 0.0)
    along_tilt = math.hypot(s_eta, s_xi)
    # tan(tilt') = (1 + k) tan(tilt): d tilt = k sin(tilt) cos(tilt)
    tilt = math.radians(10.0)
    assert along_tilt == pytest.approx(30e-6 * math.sin(tilt) * math.cos(tilt), rel=1e-3)
    s_eta, s_xi = systematic_dov_sigma(pitched, G, 0.0, 10 * ARCSEC)
    assert math.hypot(s_eta, s_xi) == pytest.approx(10 * ARCSEC * math.sin(tilt), rel=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize("declared", [False, True])
def test_scale_error_on_the_tilted_base_is_inside_the_declared_sigma(declared):
    # 50/30/10 ppm: horizontal minus vertical 30 ppm, about 1.08" of DOV on the 10 deg tilt
    sc = load_scenario("sim_table1.yaml", {"imu": {"accel_scale_ppm": [50.0, 30.0, 10.0]}})
    extra = {"accel_scale_diff_sigma_ppm": 30.0} if declared else {}
    worst = 0.0
    for seed in (1, 2, 3):
        run = run_alignment(sc, seed, **extra)
        for name in ("lsq", "kalman"):
            d = run.result.dov[name]
            err = np.array([d.eta_rad, d.xi_rad]) / ARCSEC - [run.truth_eta_arcsec, run.truth_xi_arcsec]
            z = np.abs(err) / (np.array([d.eta_sigma_rad, d.xi_sigma_rad]) / ARCSEC)
            worst = max(worst, float(z.max()))
    if declared:
        assert worst < 3.0
    else:
        assert worst > 4.0  # undeclared, the error is many times the noise-only sigma
