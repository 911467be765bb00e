"""Error sources beyond Table 1: bias instability, mounting, encoder time offset and quantization."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dov_align_ros.core.units import ARCSEC
from imu_sim_ros.config import ConfigError, SimConfig, load_sim_config
from imu_sim_ros.sensors import GaussMarkov, small_rotation
from imu_sim_ros.simulator import Simulator
from support import ERROR_FREE, TABLE1

DPH = ARCSEC  # deg/h -> rad/s is arcsec -> rad


def sim_with(imu: dict, **overrides) -> Simulator:
    return Simulator(load_sim_config(TABLE1, {"imu": {**ERROR_FREE, **imu}, **overrides}))


def test_defaults_are_zero_and_round_trip():
    cfg = load_sim_config(TABLE1)
    imu = cfg.imu
    assert imu.encoder_time_offset_ms == 0.0 and imu.encoder_resolution_arcsec == 0.0
    assert not any(imu.gyro_bias_instability_dph) and not any(imu.accel_bias_instability_ug)
    assert not any(imu.mounting_misalignment_arcsec)
    changed = cfg.replace(**{"imu.encoder_time_offset_ms": 3.5,
                             "imu.mounting_misalignment_arcsec": [1, 2, 3]})
    back = SimConfig.from_dict(changed.to_dict())
    assert back.imu == changed.imu


@pytest.mark.parametrize("key, value", [("encoder_resolution_arcsec", -1.0),
                                        ("gyro_bias_corr_time_s", 0.0),
                                        ("accel_bias_instability_ug", [1.0, -1.0, 0.0])])
def test_bad_values_name_their_key(key, value):
    with pytest.raises(ConfigError, match=f"imu.{key}"):
        load_sim_config(TABLE1, {"imu": {key: value}})


def test_encoder_time_offset_reports_the_earlier_angle():
    sim = sim_with({"encoder_time_offset_ms": 4.0})
    blk = sim.generate(5900, 6300)  # across the start of the rotation at 60 s
    np.testing.assert_allclose(blk.theta, sim.truth_theta(blk.t_s - 4e-3), rtol=0, atol=1e-12)
    np.testing.assert_allclose(blk.theta_dot, sim.truth_theta_dot(blk.t_s - 4e-3), rtol=0, atol=1e-12)
    ref = sim_with({}).generate(5900, 6300)
    np.testing.assert_array_equal(blk.omega_p, ref.omega_p)  # the physics stays at the stamp
    assert np.max(np.abs(blk.theta - ref.theta)) > 3e-3 * 0.2  # ~ offset * rate


def test_encoder_quantization():
    q = 20.0
    blk = sim_with({"encoder_resolution_arcsec": q}).generate(6000, 7000)
    steps = blk.theta / (q * ARCSEC)
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    truth = sim_with({}).generate(6000, 7000).theta
    assert np.max(np.abs(blk.theta - truth)) <= 0.5 * q * ARCSEC + 1e-12


def test_mounting_rotates_every_sensor_reading():
    m = np.array([30.0, -20.0, 10.0])
    blk = sim_with({"mounting_misalignment_arcsec": list(m)}).generate(7000, 7100)
    ref = sim_with({}).generate(7000, 7100)
    C = small_rotation(-m * ARCSEC)
    np.testing.assert_allclose(blk.omega_p, ref.omega_p @ C.T, rtol=0, atol=1e-15)
    np.testing.assert_allclose(blk.f_p, ref.f_p @ C.T, rtol=0, atol=1e-12)
    assert np.max(np.abs(blk.f_p - ref.f_p)) > 9.0 * 20 * ARCSEC  # g times the tilt


def test_bias_instability_is_block_invariant_and_has_its_statistics():
    sigma, tau, rate = np.array([1.0, 2.0, 3.0]), 0.5, 100.0
    gm = GaussMarkov(7, 3, sigma, tau, rate)
    whole = gm.draw(0, 20000)
    again = GaussMarkov(7, 3, sigma, tau, rate)
    parts = np.concatenate([again.draw(a, b) for a, b in [(0, 1), (1, 5000), (5000, 9000), (9000, 20000)]])
    np.testing.assert_allclose(parts, whole, rtol=0, atol=1e-12)
    late = GaussMarkov(7, 3, sigma, tau, rate).draw(15000, 20000)  # random access
    np.testing.assert_allclose(late, whole[15000:], rtol=0, atol=1e-12)
    # 20000 samples / (tau rate = 50) ~ 400 correlation times: std within ~10 %
    np.testing.assert_allclose(whole.std(axis=0), sigma, rtol=0.15)
    a = math.exp(-1.0 / (tau * rate))
    lag1 = [np.corrcoef(whole[:-1, i], whole[1:, i])[0, 1] for i in range(3)]
    np.testing.assert_allclose(lag1, a, atol=0.01)


def test_bias_instability_enters_the_gyro():
    sim = sim_with({"gyro_bias_instability_dph": [0.0, 0.0, 0.05], "gyro_bias_corr_time_s": 10.0})
    blk = sim.generate(0, 30000)
    ref = sim_with({}).generate(0, 30000)
    d = blk.omega_p - ref.omega_p
    assert np.all(d[:, :2] == 0.0)
    assert 0.02 * DPH < d[:, 2].std() < 0.08 * DPH
