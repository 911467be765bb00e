"""Encoder least-squares DOV estimator (dov_align_ros.core.dov_lsq).

Synthetic accelerometer data: ``f^p_k = Rz(theta_k)^T f^b + nabla^p (+ white noise)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dov_align_ros.core.dov_lsq import EncoderLsq, dov_from_base_force
from dov_align_ros.core.rotations import euler_to_dcm, rot_z_many
from dov_align_ros.core.units import ARCSEC

DEG = math.pi / 180.0
G = 9.7965
UG = 9.80665e-6
ETA, XI = 5.0 * ARCSEC, 18.0 * ARCSEC
C_B_N = euler_to_dcm(10 * DEG, 0.0, 30 * DEG)
NABLA = np.array([100.0, -60.0, 40.0]) * UG


def f_n_truth(eta=ETA, xi=XI, g=G):
    u = np.array([eta, xi, 1.0])
    return g * u / np.linalg.norm(u)


def samples(theta, f_b, nabla, sigma=0.0, rng=None):
    f_p = np.einsum("kji,j->ki", rot_z_many(theta), f_b) + nabla  # Rz(theta)^T f^b + nabla
    if sigma:
        f_p = f_p + sigma * rng.normal(size=f_p.shape)
    return f_p


def one_revolution(n):
    return np.linspace(0.0, 2 * math.pi, n, endpoint=False) + 0.3


def test_full_revolution_recovers_force_and_bias_noise_free():
    f_b = C_B_N.T @ f_n_truth()
    th = one_revolution(3600)
    lsq = EncoderLsq()
    lsq.add(th, samples(th, f_b, NABLA))
    sol = lsq.solve(1e-3)
    assert sol is not None and sol.n_samples == 3600
    np.testing.assert_allclose(sol.f_b[:2], f_b[:2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(sol.nabla_xy, NABLA[:2], rtol=0, atol=1e-12)
    # z is not modulated: the estimator returns f^b_z + nabla_z (pitfall 3).
    assert sol.f_b[2] == pytest.approx(f_b[2] + NABLA[2], abs=1e-12)
    eta, xi, _, _ = dov_from_base_force(sol.f_b - np.array([0, 0, NABLA[2]]), sol.cov_xy, C_B_N)
    assert (eta, xi) == pytest.approx((ETA, XI), abs=1e-6 * ARCSEC)


def test_dual_position_separates_too_and_blocks_accumulate():
    f_b = C_B_N.T @ f_n_truth()
    th = np.concatenate([np.full(500, 0.1), np.full(500, 0.1 + math.pi)])
    rng = np.random.default_rng(1)
    f_p = samples(th, f_b, NABLA, 1e-3, rng)
    whole = EncoderLsq()
    whole.add(th, f_p)
    parts = EncoderLsq()
    for a, b in [(0, 3), (3, 400), (400, 777), (777, 1000)]:
        parts.add(th[a:b], f_p[a:b])
    s1, s2 = whole.solve(1e-3), parts.solve(1e-3)
    np.testing.assert_allclose(s2.f_b, s1.f_b, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(s2.nabla_xy, s1.nabla_xy, rtol=1e-9, atol=1e-16)
    # 1000 samples of 1e-3 m/s^2 noise: the horizontal force to a few 1e-5 m/s^2.
    np.testing.assert_allclose(s1.f_b[:2], f_b[:2], rtol=0, atol=2e-4)


def test_static_is_singular_and_says_so():
    f_b = C_B_N.T @ f_n_truth()
    th = np.full(2000, 0.4)
    lsq = EncoderLsq()
    lsq.add(th, samples(th, f_b, NABLA))
    assert lsq.solve(1e-3) is None
    assert EncoderLsq().solve(1e-3) is None
    few = EncoderLsq()
    th = one_revolution(9)
    few.add(th, samples(th, f_b, NABLA))
    assert few.solve(1e-3) is None  # fewer than 10 samples


def test_dov_from_base_force_sign_convention():
    # Level base, heading 0: f_n = g [eta, xi, 1] / |.| gives back eta and xi with their signs.
    for eta, xi in [(5.0, 18.0), (-7.0, 3.0), (12.0, -30.0)]:
        f_b = f_n_truth(eta * ARCSEC, xi * ARCSEC)
        e, x, _, _ = dov_from_base_force(f_b, np.zeros((2, 2)), np.eye(3))
        assert e == pytest.approx(eta * ARCSEC, rel=1e-12)
        assert x == pytest.approx(xi * ARCSEC, rel=1e-12)
    # Positive eta: the plumb line's up direction leans east, so the east specific force is positive.
    e, _, _, _ = dov_from_base_force(np.array([1e-4, 0.0, 9.8]), np.zeros((2, 2)), np.eye(3))
    assert e > 0
    # Tilted, headed base: the same DOV through C_b^n.
    f_b = C_B_N.T @ f_n_truth()
    e, x, _, _ = dov_from_base_force(f_b, np.zeros((2, 2)), C_B_N)
    assert (e, x) == pytest.approx((ETA, XI), rel=1e-10)


def test_dov_sigma_is_the_linear_propagation():
    f_b = C_B_N.T @ f_n_truth()
    cov = np.array([[4e-10, 1e-10], [1e-10, 9e-10]])
    _, _, se, sx = dov_from_base_force(f_b, cov, C_B_N)
    # Jacobian by central differences of the sign convention eta = f_E / f_U, xi = f_N / f_U.
    J = np.zeros((2, 2))
    h = 1e-6
    for j in range(2):
        d = np.zeros(3)
        d[j] = h
        fp, fm = C_B_N @ (f_b + d), C_B_N @ (f_b - d)
        dov_p = np.array([fp[0] / fp[2], fp[1] / fp[2]])
        dov_m = np.array([fm[0] / fm[2], fm[1] / fm[2]])
        J[:, j] = (dov_p - dov_m) / (2 * h)
    ref = J @ cov @ J.T
    assert se == pytest.approx(math.sqrt(ref[0, 0]), rel=1e-6)
    assert sx == pytest.approx(math.sqrt(ref[1, 1]), rel=1e-6)


def test_reported_sigma_matches_monte_carlo_scatter():
    f_b = C_B_N.T @ f_n_truth()
    n = 3000
    th = one_revolution(n)
    sigma = 10.0 * UG * math.sqrt(100.0)  # 10 ug/sqrt(Hz) at 100 Hz, per sample
    rng = np.random.default_rng(7)
    est, reported = [], None
    for _ in range(400):
        lsq = EncoderLsq()
        lsq.add(th, samples(th, f_b, NABLA, sigma, rng))
        sol = lsq.solve(sigma)
        eta, xi, se, sx = dov_from_base_force(sol.f_b, sol.cov_xy, C_B_N)
        est.append((eta, xi))
        reported = (se, sx)
    est = np.array(est)
    scatter = est.std(axis=0, ddof=1)
    np.testing.assert_allclose(scatter, reported, rtol=0.2)
    # Unbiased but for the unmodulated z bias (pitfall 3): it adds nabla_z C_b^n e_z to f^n, i.e.
    # nabla_z sin(tilt) / g = 1.43" for 40 ug at 10 deg, towards azimuth heading + 180 deg = 210 deg.
    leak = NABLA[2] * math.sin(10 * DEG) / G * np.array([math.sin(210 * DEG), math.cos(210 * DEG)])
    np.testing.assert_allclose(est.mean(axis=0), np.array([ETA, XI]) + leak,
                               rtol=0, atol=4 * max(reported) / math.sqrt(len(est)))
    # Hand value: uniform angles give N = n I, cov(f^b_xy) = sigma^2 / n I. For this base, eta and xi
    # see the horizontal f^b through C_b^n rows / g: sigma_dov ~ sigma / (g sqrt(n)) times row norms.
    Cxy = C_B_N[:2, :2]
    hand = sigma / (G * math.sqrt(n)) * np.linalg.norm(Cxy, axis=1)
    np.testing.assert_allclose(reported, hand, rtol=0.01)
