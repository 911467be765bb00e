"""Fine-alignment Kalman filter (dov_align_ros.core.kalman), eqs. 70-75.

The truth for the convergence test is propagated here with the continuous error model written out
independently (eqs. 70-71) and discretised by scipy's matrix exponential, not by the filter's own
second-order transition.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from dov_align_ros.core import kalman as K
from dov_align_ros.core.earth import omega_ie_n
from dov_align_ros.core.rotations import euler_to_dcm, rot_z, skew
from dov_align_ros.core.units import ARCSEC, DPH, DPSH, UG

DEG = math.pi / 180.0
LAT = 34.03 * DEG
G = 9.7965
T = 0.1


def table1_noise(**changes) -> K.FilterNoise:
    base = dict(
        arw_rad_rts=0.001 * DPSH,
        vrw_mps_rts=10.0 * UG,
        phi0_rad=(60 * ARCSEC, 60 * ARCSEC, 1800 * ARCSEC),
        dv0_mps=0.01,
        eps0_rps=(0.01 * DPH,) * 3,
        nabla0_mps2=(100 * UG, 100 * UG, 0.0),
        dg0_mps2=0.0,
        dg_corr_time_s=3600.0,
        zupt_sigma_mps=1e-4,
    )
    base.update(changes)
    return K.FilterNoise(**base)


def F_continuous(C_p_n: np.ndarray, f_n: np.ndarray) -> np.ndarray:
    """Eqs. 70-71: phi' = -w_ie x phi - C eps;  dV' = f x phi + C nabla (dg off); psi' = phi."""
    F = np.zeros((K.N_STATES, K.N_STATES))
    F[15:18, 0:3] = np.eye(3)
    F[0:3, 0:3] = -skew(omega_ie_n(LAT))
    F[0:3, 6:9] = -C_p_n
    F[3:6, 0:3] = skew(f_n)
    F[3:6, 9:12] = C_p_n
    return F


def test_transition_matches_matrix_exponential_of_eqs_70_71():
    kf = K.FineAlignmentFilter(table1_noise(), omega_ie_n(LAT))
    C = euler_to_dcm(10 * DEG, 0.0, 30 * DEG) @ rot_z(0.7)
    f = np.array([0.0, 0.0, G])
    Phi = kf.transition(C, f, T)
    ref = expm(F_continuous(C, f) * T)
    # Second-order series vs exact: the third-order term (F T)^3 / 6 is below 1e-5 here.
    np.testing.assert_allclose(Phi, ref, rtol=0, atol=1e-5)
    # First-order blocks exactly: d(dV)/d(phi) = [f x] T, d(phi)/d(eps) = -C T.
    np.testing.assert_allclose(Phi[3:6, 0:3], skew(f) * T, rtol=0, atol=1e-4 * G * T)
    np.testing.assert_allclose(Phi[0:3, 6:9], -C * T, rtol=0, atol=1e-6)
    np.testing.assert_allclose(Phi[3:6, 9:12], C * T, rtol=0, atol=1e-6)


@pytest.mark.slow
def test_joseph_update_equals_optimal_form_and_keeps_P_spd():
    kf = K.FineAlignmentFilter(table1_noise(), omega_ie_n(LAT))
    C_b_n = euler_to_dcm(10 * DEG, 0.0, 30 * DEG)
    f = np.array([0.0, 0.0, G])
    rng = np.random.default_rng(0)
    H = np.zeros((2, K.N_STATES))
    H[0, 3] = H[1, 4] = 1.0
    R = np.eye(2) * 1e-8
    omega = 12 * DEG
    for k in range(5000):
        kf.predict(C_b_n @ rot_z(omega * k * T), f, T)
        P_prior, x_prior = kf.P.copy(), kf.x.copy()
        z = rng.normal(size=2) * 1e-4
        kf.update(z)
        if k % 500 == 0:
            # Optimal gain: Joseph form == (I - K H) P; the state update is x + K (z - H x).
            Kg = P_prior @ H.T @ np.linalg.inv(H @ P_prior @ H.T + R)
            np.testing.assert_allclose(kf.P, (np.eye(K.N_STATES) - Kg @ H) @ P_prior,
                                       rtol=1e-6, atol=1e-9 * np.abs(P_prior).max())
            np.testing.assert_allclose(kf.x, x_prior + Kg @ (z - H @ x_prior), rtol=1e-8, atol=1e-15)
        np.testing.assert_array_equal(kf.P, kf.P.T)
        kf.take_feedback()
    # Positive definite in every direction (scale the states to comparable units first).
    live = np.diag(kf.P) > 0  # z accelerometer bias and dg have zero variance by configuration
    assert np.count_nonzero(live) == 14  # psi grows from zero with the integral of phi
    scale = np.sqrt(np.diag(kf.P)[live])
    corr = kf.P[np.ix_(live, live)] / np.outer(scale, scale)
    assert np.linalg.eigvalsh(corr).min() > 0.0
    # The x/y accelerometer biases became observable under rotation: far below the 100 ug prior.
    assert kf.sigma(K.NABLA)[:2].max() < 10 * UG


def closed_loop(omega_table: float, phi0_arcsec, steps: int = 3000):
    """Closed loop against an independently propagated true error state (no sensor errors): static
    base, turntable at ``omega_table`` rad/s. Returns (true residual phi, filter, initial sigma)."""
    C_b_n = euler_to_dcm(10 * DEG, 0.0, 30 * DEG)
    f = np.array([0.0, 0.0, G])
    kf = K.FineAlignmentFilter(table1_noise(), omega_ie_n(LAT))
    x_true = np.zeros(K.N_STATES)
    x_true[0:3] = np.array(phi0_arcsec) * ARCSEC
    sig0 = kf.sigma(K.PHI).copy()
    for k in range(steps):
        C_mid = C_b_n @ rot_z(omega_table * (k + 0.5) * T)
        # With no true sensor errors the C blocks of F act on zero states: one exact transition.
        x_true = PHI_TRUE @ x_true
        kf.predict(C_mid, f, T)
        kf.update(x_true[3:5])  # computed velocity = velocity error (true velocity is zero)
        phi_fb, dv_fb = kf.take_feedback()
        x_true[0:3] -= phi_fb  # C <- (I + [phi x]) C removes phi from the true error
        x_true[3:6] -= dv_fb
    return x_true[0:3], kf, sig0


PHI_TRUE = expm(F_continuous(euler_to_dcm(10 * DEG, 0.0, 30 * DEG), np.array([0.0, 0.0, G])) * T)


def test_static_base_with_rotation_phi_converges():
    phi0 = [40.0, -25.0, 900.0]
    resid, kf, sig0 = closed_loop(12 * DEG, phi0)
    sig = kf.sigma(K.PHI)
    assert np.abs(resid[:2]).max() < 0.05 * ARCSEC  # level: 40" / 25" -> below 0.05"
    assert np.all(sig[:2] < 0.02 * sig0[:2])
    assert abs(resid[2]) < 0.02 * 900 * ARCSEC  # heading: 900" -> below 18"
    assert abs(resid[2]) < 3 * sig[2]
    assert sig[2] < 0.1 * sig0[2]


def test_static_without_rotation_level_and_bias_share_the_tilt():
    """No rotation: the x/y accelerometer biases are inseparable from the level (eq. 60), so the
    filter converges on the observable sum f x phi + C nabla (zero here, no true bias) and leaves a
    share of the tilt in its bias states, about sigma_nabla^2 / (sigma_nabla^2 + (g sigma_phi)^2) = 0.11
    for the 100 ug / 60" priors."""
    phi0 = [40.0, -25.0, 900.0]
    resid, kf, sig0 = closed_loop(0.0, phi0)
    C = euler_to_dcm(10 * DEG, 0.0, 30 * DEG)
    f = np.array([0.0, 0.0, G])
    observable = skew(f) @ resid - C @ kf.x[K.NABLA]  # true dV' = f x phi_true; the filter explains it as
    assert np.abs(observable[:2]).max() < 0.05 * ARCSEC * G  # ... f x phi_est + C nabla_est
    share = np.abs(resid[:2]) / np.abs(np.array(phi0[:2]) * ARCSEC)
    assert np.all((share > 0.05) & (share < 0.2))
    # The level sigma stops at the prior-limited value: with s_phi = 60" and s_nabla / g = 20.65",
    # s_phi s_nabla/g / sqrt(s_phi^2 + (s_nabla/g)^2) = 19.5".
    sn = 100 * UG / G / ARCSEC
    expected = 60.0 * sn / math.hypot(60.0, sn)
    np.testing.assert_allclose(kf.sigma(K.PHI)[:2] / ARCSEC, expected, rtol=0.05)


def test_take_feedback_resets_phi_and_dv_only():
    kf = K.FineAlignmentFilter(table1_noise(), omega_ie_n(LAT))
    kf.x[:] = np.arange(1.0, K.N_STATES + 1.0) * 1e-6
    P_before = kf.P.copy()
    phi, dv = kf.take_feedback()
    np.testing.assert_array_equal(phi, np.array([1.0, 2.0, 3.0]) * 1e-6)
    np.testing.assert_array_equal(dv, np.array([4.0, 5.0, 6.0]) * 1e-6)
    np.testing.assert_array_equal(kf.x[0:6], 0.0)
    np.testing.assert_array_equal(kf.x[6:], np.arange(7.0, K.N_STATES + 1.0) * 1e-6)  # psi kept too
    np.testing.assert_array_equal(kf.P, P_before)
    # The returned arrays are copies.
    phi[:] = 99.0
    assert np.all(kf.x[0:3] == 0.0)


def test_initial_covariance_and_process_noise():
    noise = table1_noise()
    kf = K.FineAlignmentFilter(noise, omega_ie_n(LAT))
    np.testing.assert_allclose(kf.sigma(K.PHI), [60 * ARCSEC, 60 * ARCSEC, 1800 * ARCSEC], rtol=1e-15)
    np.testing.assert_allclose(kf.sigma(K.NABLA), [100 * UG, 100 * UG, 0.0], rtol=1e-15)
    # With Phi = I the discrete Q is Qc T: ARW^2 T on phi, VRW^2 T on dV.
    Q = kf.process_noise(np.eye(K.N_STATES), T)
    assert Q[0, 0] == pytest.approx((0.001 * DPSH) ** 2 * T, rel=1e-15)
    assert Q[3, 3] == pytest.approx((10 * UG) ** 2 * T, rel=1e-15)
