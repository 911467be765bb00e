"""The x/y-gyro least-squares heading (core.heading_lsq) against the simulator's truth: exact without
noise, immune to the z-gyro drift on a tilted base, the encoder offset compensated, non-orthogonality
separated by the rate changes, and its 1-sigma right over many noise draws."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dov_align_ros.core import theory
from dov_align_ros.core.earth import omega_ie_n
from dov_align_ros.core.heading_lsq import GyroLsq, heading_correction
from dov_align_ros.core.rotations import quat_to_dcm, rot_z
from dov_align_ros.core.units import ARCSEC, DPSH
from imu_sim_ros.config import load_sim_config
from imu_sim_ros.simulator import Simulator
from support import TABLE1

SAMPLE_SIGMA = 0.001 * DPSH / math.sqrt(0.01)  # Table 1 ARW at 100 Hz


def heading_error_arcsec(over: dict, seed: int = 1, offset_s: float = 0.0, start_deg: float = 0.3):
    """(error of the fitted heading against the truth, its 1-sigma), arcsec: the level is the truth's,
    the starting heading ``start_deg`` off."""
    sim = Simulator(load_sim_config(TABLE1, over), seed=seed)
    blk = sim.all_samples()
    lsq = GyroLsq()
    lsq.add(blk.theta, blk.omega_p)
    sol = lsq.solve(SAMPLE_SIGMA, offset_s)
    C = quat_to_dcm(np.asarray(sim.truth.q_bn_xyzw))
    start = math.radians(start_deg)
    delta, sigma = heading_correction(sol, rot_z(start) @ C, omega_ie_n(math.radians(sim.truth.lat_deg)))
    return (delta + start) / ARCSEC, sigma / ARCSEC


QUIET = {"imu.noise": False}


def test_noise_free_heading_is_exact_from_a_degree_off():
    err, _ = heading_error_arcsec(QUIET, start_deg=2.0)
    assert abs(err) < 0.01


def test_z_gyro_drift_does_not_leak_on_the_tilted_base():
    # The Kalman heading's leak would be eps_z sin(10 deg) / (w_ie cos L): 0.1 deg/h -> 0.1 * 0.174 / 12.5 rad
    over = {**QUIET, "imu.gyro_drift_dph": [0.01, 0.01, 0.1]}
    leak = 0.1 * math.sin(math.radians(10.0)) / (15.041 * math.cos(math.radians(34.03))) / ARCSEC
    assert leak > 250.0
    err, _ = heading_error_arcsec(over)
    assert abs(err) < 0.05


def test_encoder_offset_compensated_to_first_order():
    over = {**QUIET, "imu.encoder_time_offset_ms": 5.0}
    raw, _ = heading_error_arcsec(over)
    fixed, _ = heading_error_arcsec(over, offset_s=0.005)
    assert abs(raw) > 100.0  # 12 deg/s x 5 ms = 216" of table angle while turning
    assert abs(fixed) < 1.0


def test_x_y_axes_leaning_to_z_and_mounting_tilt_are_separated():
    # xz, yz (the x/y gyros seeing the table rate) and the IMU tilted on the table: the m terms, which the
    # rest-to-rotation rate change separates from the biases. (xy/yx turn the triad about z: a heading
    # offset of the gyros against the encoder zero, inseparable, as for any gyrocompass.)
    over = {**QUIET, "imu.gyro_misalignment_arcsec": [0.0, -20.0, 0.0, -10.0, 20.0, -30.0],
            "imu.mounting_misalignment_arcsec": [30.0, -20.0, 0.0]}
    err, _ = heading_error_arcsec(over)
    assert abs(err) < 1.0
    over["imu.gyro_misalignment_arcsec"] = [10.0, 0.0, 10.0, 0.0, 0.0, 0.0]  # a symmetric xy/yx pair
    err, _ = heading_error_arcsec(over)
    assert abs(err) < 1.0


def test_static_run_does_not_separate_the_earth_rate_from_the_biases():
    over = {**QUIET, "turntable.sequence": [{"rest_s": 360.0}]}
    sim = Simulator(load_sim_config(TABLE1, over))
    blk = sim.all_samples()
    lsq = GyroLsq()
    lsq.add(blk.theta, blk.omega_p)
    assert lsq.solve(SAMPLE_SIGMA) is None


def test_sums_over_any_grouping_give_the_same_solution():
    sim = Simulator(load_sim_config(TABLE1, {"time.duration_s": 120.0,
                                                            "turntable.sequence": [{"rest_s": 5.0}, {
                                                                "move_deg": 720.0, "duration_s": 110.0}]}))
    blk = sim.all_samples()
    whole, parts = GyroLsq(), GyroLsq()
    whole.add(blk.theta, blk.omega_p)
    for k in range(0, len(blk.theta), 777):
        parts.add(blk.theta[k:k + 777], blk.omega_p[k:k + 777])
    a, b = whole.solve(SAMPLE_SIGMA), parts.solve(SAMPLE_SIGMA)
    np.testing.assert_allclose(a.w_b_xy, b.w_b_xy, rtol=1e-9, atol=0)


@pytest.mark.slow
def test_one_sigma_is_right_over_noise_draws():
    """40 draws of Table 1's noise: the normalised heading errors have RMS ~1 (40 draws: +-11 %), and the
    1-sigma is the gyrocompass limit over the 300 s of rotation."""
    z, sig = [], 0.0
    for seed in range(40):
        err, sig = heading_error_arcsec({}, seed=seed + 500)
        z.append(err / sig)
    z = np.array(z)
    assert 0.75 < math.sqrt(float(np.mean(z**2))) < 1.3
    assert abs(float(np.mean(z))) < 0.5
    limit = theory.heading_floor(0.001 * DPSH, math.radians(34.03), 300.0) / ARCSEC
    assert sig == pytest.approx(limit, rel=0.03)
