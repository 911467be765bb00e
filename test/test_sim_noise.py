"""Sensor errors: white noise level (std and Allan deviation), reproducibility, biases, scale factor,
misalignment, lever arm and encoder noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dov_align_ros.core.units import ARCSEC
from imu_sim_ros.config import load_sim_config
from imu_sim_ros.simulator import Simulator
from support import ERROR_FREE, TABLE1

DEG = math.pi / 180.0
UG = 9.80665e-6


def cfg_with(imu: dict | None = None, **overrides):
    """Table 1 (rotation running) with all sensor errors off except those in `imu`."""
    return load_sim_config(TABLE1, {"imu": {**ERROR_FREE, **(imu or {})}, **overrides})


def residual(imu: dict, **overrides):
    """(measured block, measured - error-free) for the same stamps."""
    sim = Simulator(cfg_with(imu, **overrides))
    ref = Simulator(cfg_with(None, **overrides))
    m, r = sim.all_samples(), ref.all_samples()
    np.testing.assert_array_equal(m.stamp_ns, r.stamp_ns)
    return sim, m, r


def allan_dev(x: np.ndarray, rate_hz: float, tau_s: float) -> float:
    """Overlapping Allan deviation of a rate signal x sampled at rate_hz."""
    m = int(round(tau_s * rate_hz))
    c = np.concatenate([[0.0], np.cumsum(x)])  # integral in samples
    d = c[2 * m :] - 2 * c[m:-m] + c[: -2 * m]
    return float(np.sqrt(0.5 * np.mean(d**2)) / m)


# ---------------------------------------------------------------------------------------------- white noise


@pytest.mark.parametrize("rate_hz", [100.0, pytest.param(400.0, marks=pytest.mark.slow)])
def test_white_noise_std_and_allan_deviation(rate_hz):
    arw_dpsh = [0.001, 0.003, 0.0005]
    vrw_ug = [10.0, 4.0, 25.0]
    imu = {"gyro_arw_dpsh": arw_dpsh, "accel_vrw_ug_rthz": vrw_ug, "noise": True}
    over = {"time.duration_s": 2500.0, "time.rate_hz": rate_hz}
    sim, m, r = residual(imu, **over)
    n = sim.n_samples
    cases = [
        ("gyro", m.omega_p - r.omega_p, np.array(arw_dpsh) * DEG / 60.0),
        ("accel", m.f_p - r.f_p, np.array(vrw_ug) * UG),
    ]
    for name, res, density in cases:
        for ax in range(3):
            x = res[:, ax]
            sigma = density[ax] * math.sqrt(rate_hz)
            assert np.std(x) == pytest.approx(sigma, rel=0.05), (name, ax)
            assert abs(np.mean(x)) < 5 * sigma / math.sqrt(n), (name, ax)
            assert allan_dev(x, rate_hz, 1.0) == pytest.approx(density[ax], rel=0.05), (name, ax)
            assert allan_dev(x, rate_hz, 10.0) == pytest.approx(density[ax] / math.sqrt(10.0), rel=0.15), (
                name,
                ax,
            )
            # white: no correlation between successive samples
            r1 = np.corrcoef(x[1:], x[:-1])[0, 1]
            assert abs(r1) < 5 / math.sqrt(n), (name, ax, r1)
    # axes and sensors are independent
    allres = np.hstack([cases[0][1] / cases[0][2], cases[1][1] / cases[1][2]])
    corr = np.corrcoef(allres.T)
    assert np.max(np.abs(corr - np.eye(6))) < 5 / math.sqrt(n)


def test_noise_chunks_do_not_repeat():
    sim, m, r = residual({"gyro_arw_dpsh": [0.001] * 3, "noise": True}, **{"time.duration_s": 200.0})
    x = (m.omega_p - r.omega_p)[:, 0]
    assert len(x) > 3 * 4096
    for lag in (4096, 8192, 1000, 5000):
        c = np.corrcoef(x[lag:], x[:-lag])[0, 1]
        assert abs(c) < 5 / math.sqrt(len(x) - lag), lag


def test_noise_switch_off_keeps_biases_and_removes_randomness():
    imu = {
        "gyro_arw_dpsh": [0.001] * 3,
        "accel_vrw_ug_rthz": [10.0] * 3,
        "encoder_noise_arcsec": 2.0,
        "gyro_drift_dph": [0.01, 0.02, 0.03],
        "accel_bias_ug": [100.0, -50.0, 20.0],
        "noise": False,
    }
    a = Simulator(cfg_with(imu, **{"time.duration_s": 30.0}), seed=1).all_samples()
    b = Simulator(cfg_with(imu, **{"time.duration_s": 30.0}), seed=2).all_samples()
    np.testing.assert_array_equal(a.omega_p, b.omega_p)
    np.testing.assert_array_equal(a.f_p, b.f_p)
    np.testing.assert_array_equal(a.theta, b.theta)
    r = Simulator(cfg_with(None, **{"time.duration_s": 30.0})).all_samples()
    np.testing.assert_allclose(
        a.omega_p - r.omega_p,
        np.broadcast_to([0.01, 0.02, 0.03], a.omega_p.shape) * DEG / 3600,
        rtol=1e-9,
        atol=1e-20,
    )
    np.testing.assert_allclose(
        a.f_p - r.f_p, np.broadcast_to([100.0, -50.0, 20.0], a.f_p.shape) * UG, rtol=0, atol=1e-13
    )
    np.testing.assert_array_equal(a.theta, r.theta)


# ---------------------------------------------------------------------------------------------- seeds


def _concat(sim: Simulator, size: int):
    blks = list(sim.blocks(size))
    return (
        np.concatenate([b.stamp_ns for b in blks]),
        np.concatenate([b.omega_p for b in blks]),
        np.concatenate([b.f_p for b in blks]),
        np.concatenate([b.theta for b in blks]),
        np.concatenate([b.theta_dot for b in blks]),
    )


@pytest.mark.slow
def test_same_seed_same_output_whatever_the_block_size():
    cfg = load_sim_config(TABLE1, {"time.duration_s": 100.0, "imu.encoder_noise_arcsec": 1.0})
    ref = _concat(Simulator(cfg), 10_000_000)
    for size in (1, 7, 1000, 4096, 4097, 10000):
        got = _concat(Simulator(cfg), size)
        for a, b in zip(ref, got, strict=True):
            np.testing.assert_array_equal(a, b)
    # the same simulator iterated twice, and random access
    sim = Simulator(cfg)
    first = _concat(sim, 3000)
    again = _concat(sim, 5000)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    mid = sim.generate(5000, 5100)
    np.testing.assert_array_equal(mid.omega_p, ref[1][5000:5100])


def test_seed_argument_and_config_seed():
    cfg = load_sim_config(TABLE1, {"time.duration_s": 20.0})
    a = Simulator(cfg).all_samples()
    b = Simulator(cfg, seed=2).all_samples()
    c = Simulator(cfg.replace(seed=2)).all_samples()
    d = Simulator(cfg, seed=1).all_samples()
    assert not np.array_equal(a.omega_p, b.omega_p) and not np.array_equal(a.f_p, b.f_p)
    np.testing.assert_array_equal(b.omega_p, c.omega_p)
    np.testing.assert_array_equal(b.f_p, c.f_p)
    np.testing.assert_array_equal(a.f_p, d.f_p)  # cfg.seed is 1
    # different seeds give uncorrelated noise, not shifted copies
    ref = Simulator(cfg_with(None, **{"time.duration_s": 20.0})).all_samples()
    na, nb = (a.omega_p - ref.omega_p)[:, 0], (b.omega_p - ref.omega_p)[:, 0]
    assert abs(np.corrcoef(na, nb)[0, 1]) < 5 / math.sqrt(len(na))


# ------------------------------------------------------------------------------------- deterministic errors


def test_constant_gyro_drift_and_accel_bias():
    sim, m, r = residual({"gyro_drift_dph": [0.01, -0.02, 0.5], "accel_bias_ug": [100.0, 100.0, -30.0]})
    np.testing.assert_allclose(
        m.omega_p - r.omega_p,
        np.tile(np.array([0.01, -0.02, 0.5]) * DEG / 3600, (len(m), 1)),
        rtol=1e-8,
        atol=1e-19,
    )
    np.testing.assert_allclose(
        m.f_p - r.f_p, np.tile(np.array([100.0, 100.0, -30.0]) * UG, (len(m), 1)), rtol=0, atol=1e-12
    )
    assert (m.f_p - r.f_p)[0, 0] == pytest.approx(9.80665e-4, rel=1e-9)  # 100 ug in m/s^2


def test_scale_factors():
    sim, m, r = residual({"gyro_scale_ppm": [1000.0, 0.0, -500.0], "accel_scale_ppm": [0.0, 200.0, 300.0]})
    np.testing.assert_allclose(
        m.omega_p - r.omega_p, r.omega_p * np.array([1e-3, 0.0, -5e-4]), rtol=1e-6, atol=1e-18
    )
    np.testing.assert_allclose(m.f_p - r.f_p, r.f_p * np.array([0.0, 2e-4, 3e-4]), rtol=1e-6, atol=1e-14)
    # z accel sees ~ g cos(10 deg): 300 ppm of it
    assert np.mean((m.f_p - r.f_p)[:, 2]) == pytest.approx(3e-4 * 9.7967 * math.cos(10 * DEG), rel=1e-3)


@pytest.mark.parametrize("index,i,j", [(0, 0, 1), (1, 0, 2), (2, 1, 0), (3, 1, 2), (4, 2, 0), (5, 2, 1)])
def test_misalignment_order(index, i, j):
    mis = [0.0] * 6
    mis[index] = 100.0
    sim, m, r = residual({"gyro_misalignment_arcsec": mis, "accel_misalignment_arcsec": mis})
    for meas, true in ((m.omega_p, r.omega_p), (m.f_p, r.f_p)):
        diff = meas - true
        expect = np.zeros_like(diff)
        expect[:, i] = 100.0 * ARCSEC * true[:, j]
        scale = np.max(np.abs(true))
        np.testing.assert_allclose(diff, expect, rtol=0, atol=1e-12 * scale)
        assert np.max(np.abs(expect[:, i])) > 1e-4 * np.max(np.abs(true[:, j]))


def test_lever_arm_size_effect():
    arm = [[0.1, 0.02, 0.0], [0.05, 0.0, 0.7], [0.3, 0.3, 0.0]]
    sim, m, r = residual({"accel_lever_arm_m": arm})
    w = sim.truth_theta_dot(m.t_s)
    al = sim.truth_theta_ddot(m.t_s)
    diff = m.f_p - r.f_p
    # x axis at (0.1, 0.02): centripetal -w^2 * 0.1, tangential -alpha * 0.02
    np.testing.assert_allclose(diff[:, 0], -(w**2) * 0.1 - al * 0.02, rtol=0, atol=1e-14)
    # y axis at (0.05, 0, 0.7): tangential alpha * 0.05 only; the offset along the spin axis does nothing
    np.testing.assert_allclose(diff[:, 1], al * 0.05, rtol=0, atol=1e-14)
    # z axis (along the spin axis) is not affected
    np.testing.assert_allclose(diff[:, 2], 0.0, atol=1e-14)
    # sizes: 12.04 deg/s cruise and 12 deg/s^2 ramps of Table 1
    cruise = (m.t_s > 100) & (m.t_s < 300)
    assert np.mean(diff[cruise, 0]) == pytest.approx(-((12.04 * DEG) ** 2) * 0.1, rel=2e-3)
    ramp = (m.t_s > 60.1) & (m.t_s < 60.9)
    np.testing.assert_allclose(diff[ramp, 1], 12.0 * DEG * 0.05, rtol=1e-12)
    static = m.t_s < 60.0
    assert np.all(diff[static] == 0.0)


def test_lever_arm_and_misalignment_combine():
    arm = [[0.1, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    mis = [0.0, 0.0, 1000.0, 0.0, 0.0, 0.0]  # yx: the y accel leans towards x
    sim, m, r = residual({"accel_lever_arm_m": arm, "accel_misalignment_arcsec": mis})
    w = sim.truth_theta_dot(m.t_s)
    # the y axis sits at the origin: it sees 1000" of the true x specific force there (no lever arm)
    np.testing.assert_allclose((m.f_p - r.f_p)[:, 1], 1000 * ARCSEC * r.f_p[:, 0], atol=1e-13)
    np.testing.assert_allclose((m.f_p - r.f_p)[:, 0], -(w**2) * 0.1, atol=1e-13)


def test_encoder_noise_on_theta_only():
    sim, m, r = residual({"encoder_noise_arcsec": 3.0, "noise": True}, **{"time.duration_s": 600.0})
    d = m.theta - r.theta
    assert np.std(d) / ARCSEC == pytest.approx(3.0, rel=0.05)
    assert abs(np.mean(d)) / ARCSEC < 5 * 3.0 / math.sqrt(len(d))
    np.testing.assert_array_equal(m.theta_dot, r.theta_dot)
    np.testing.assert_array_equal(m.omega_p, r.omega_p)  # the IMU sees the true angle
    np.testing.assert_array_equal(m.f_p, r.f_p)
