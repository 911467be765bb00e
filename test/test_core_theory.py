"""Theoretical errors (dov_align_ros.core.theory): eq. 60, eqs. 62-69, pitfall 3 and 6 numbers, by hand.

Finding on eqs. 67-68 as printed: their closed forms carry the opposite sign of what eqs. 60, 64 and 65
give. From eq. 65, ``nabla_N = -|nabla| / (w t) [cos(wt + a) - cos a]``, so eq. 60's ``phi_E = -nabla_N/g``
is ``+|nabla| / (g w t) [cos(wt + a) - cos a]``; eq. 67 prints a leading minus. Likewise eq. 64 and
``phi_N = nabla_E / g`` give ``+|nabla| / (g w t) [sin(wt + a) - sin a]``; eq. 68 (and the first term of
eq. 69) print a minus. The module follows eqs. 60/64/65 (checked below also by direct quadrature), and
the test records that the printed forms are the negatives. Also, ``alpha = arccos(nabla_x / |nabla|)``
is right only for ``nabla_y >= 0`` (it must satisfy ``sin alpha = nabla_y / |nabla|``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad_vec

from dov_align_ros.core import theory as T
from dov_align_ros.core.earth import OMEGA_IE
from dov_align_ros.core.rotations import euler_to_dcm, rot_z
from dov_align_ros.core.units import ARCSEC, DPH, DPSH, G_STANDARD, UG

DEG = math.pi / 180.0


def test_eq60_hand_numbers():
    # g = 9.8, L = 45 deg (tan L = 1, cos L = 1/sqrt 2):
    # nabla_E = 9.8e-4 -> nabla_E/g = 1e-4; nabla_N = -4.9e-4 -> -nabla_N/g = 5e-5;
    # eta = 1e-5, xi = 2e-5; eps_E = w_ie cos L * 1e-5 -> eps_E/(w_ie cos L) = 1e-5.
    # phi_E = 5e-5 - 2e-5 = 3e-5; phi_N = 1e-4 + 1e-5 = 1.1e-4; phi_U = 1.1e-4 * 1 - 1e-5 = 1.0e-4.
    L = 45 * DEG
    eps_E = OMEGA_IE * math.cos(L) * 1e-5
    phi = T.misalignment_eq60(np.array([9.8e-4, -4.9e-4, 0.3]), np.array([eps_E, 7.0, 7.0]),
                              1e-5, 2e-5, L, 9.8)
    np.testing.assert_allclose(phi, [3e-5, 1.1e-4, 1.0e-4], rtol=1e-12)


def test_eq60_dov_alone_and_inverse():
    # Spec: a DOV alone gives phi_E = -xi, phi_N = eta; eq. 60 inverted returns it.
    eta, xi = 5 * ARCSEC, 18 * ARCSEC
    L = 34.03 * DEG
    phi = T.misalignment_eq60(np.zeros(3), np.zeros(3), eta, xi, L, 9.79)
    assert phi[0] == pytest.approx(-xi, rel=1e-15)
    assert phi[1] == pytest.approx(eta, rel=1e-15)
    assert phi[2] == pytest.approx(eta * math.tan(L), rel=1e-15)
    assert T.dov_from_misalignment(phi) == pytest.approx((eta, xi), rel=1e-15)
    assert T.heading_change_from_dov(eta, L) == pytest.approx(eta * math.tan(L), rel=1e-15)
    # 5" at 34.03 deg: 5 * 0.6758 = 3.379"
    assert T.heading_change_from_dov(eta, L) / ARCSEC == pytest.approx(3.3764, abs=1e-3)


def test_rotation_average_whole_revolutions_and_zero_rate():
    w = 12 * DEG
    for k in (1, 2, 10):
        M = T.rotation_averaged_p_to_b(w, k * 2 * math.pi / w)
        np.testing.assert_allclose(M[:2, :2], 0.0, rtol=0, atol=1e-15)
        assert M[2, 2] == 1.0
    np.testing.assert_array_equal(T.rotation_averaged_p_to_b(0.0, 300.0), np.eye(3))
    np.testing.assert_array_equal(T.rotation_averaged_p_to_b(w, 0.0), np.eye(3))
    # Small w t tends to I continuously.
    np.testing.assert_allclose(T.rotation_averaged_p_to_b(1e-9, 1.0), np.eye(3), rtol=0, atol=1e-9)


@pytest.mark.parametrize("t", [0.7, 13.0, 45.0, 299.0])
def test_rotation_average_equals_quadrature(t):
    w = 12 * DEG
    ref, _ = quad_vec(lambda tau: rot_z(w * tau), 0.0, t, epsabs=1e-13, epsrel=1e-13)
    np.testing.assert_allclose(T.rotation_averaged_p_to_b(w, t), ref / t, rtol=0, atol=1e-12)


@pytest.mark.parametrize("t", [5.0, 17.0, 29.0, 250.0])
def test_eqs_67_68_special_case_identity_base(t):
    """C_b^n = I: horizontal misalignment of the rotating IMU vs the closed forms with alpha."""
    w, g, L = 12 * DEG, 9.8, 34.03 * DEG
    nx, ny = 100 * UG, 50 * UG  # nabla_y >= 0, where alpha = arccos(nabla_x/|nabla|) is valid
    nab = math.hypot(nx, ny)
    alpha = math.acos(nx / nab)
    phi = T.misalignment_rotating(np.eye(3), np.array([nx, ny, 0.0]), np.zeros(3), 0.0, 0.0, L, g, w, t)
    wt = w * t
    phi_E_derived = +nab / (g * wt) * (math.cos(wt + alpha) - math.cos(alpha))  # eq. 60 with eq. 65
    phi_N_derived = +nab / (g * wt) * (math.sin(wt + alpha) - math.sin(alpha))  # eq. 60 with eq. 64
    assert phi[0] == pytest.approx(phi_E_derived, rel=1e-12, abs=1e-20)
    assert phi[1] == pytest.approx(phi_N_derived, rel=1e-12, abs=1e-20)
    # The printed eqs. 67 and 68 are the negatives of these (see the module docstring).
    phi_E_printed = -nab / (g * wt) * (math.cos(wt + alpha) - math.cos(alpha))
    phi_N_printed = -nab / (g * wt) * (math.sin(wt + alpha) - math.sin(alpha))
    assert phi[0] == pytest.approx(-phi_E_printed, rel=1e-12)
    assert phi[1] == pytest.approx(-phi_N_printed, rel=1e-12)
    # Independent: average Rz(w tau) nabla by quadrature, then eq. 60 by hand.
    avg, _ = quad_vec(lambda tau: rot_z(w * tau) @ [nx, ny, 0.0], 0.0, t, epsabs=1e-16, epsrel=1e-12)
    avg /= t
    assert phi[0] == pytest.approx(-avg[1] / g, rel=1e-9)
    assert phi[1] == pytest.approx(avg[0] / g, rel=1e-9)


def test_eq69_heading_with_drift_identity_base():
    w, g, L, t = 12 * DEG, 9.8, 34.03 * DEG, 17.0
    ex, ey = 0.01 * DPH, 0.004 * DPH
    phi = T.misalignment_rotating(np.eye(3), np.zeros(3), np.array([ex, ey, 0.0]), 0.0, 0.0, L, g, w, t)
    eps = math.hypot(ex, ey)
    beta = math.acos(ex / eps)
    eps_E = eps / (w * t) * (math.sin(w * t + beta) - math.sin(beta))  # eq. 66
    assert phi[2] == pytest.approx(-eps_E / (OMEGA_IE * math.cos(L)), rel=1e-12)
    assert phi[0] == 0.0 and phi[1] == 0.0


def test_rotating_whole_revolutions_leave_only_the_dov():
    w, g, L = 12 * DEG, 9.79, 34.03 * DEG
    C = euler_to_dcm(10 * DEG, 0.0, 30 * DEG)
    eta, xi = 5 * ARCSEC, 18 * ARCSEC
    phi = T.misalignment_rotating(C, np.array([100, 100, 0.0]) * UG, np.array([0.01, 0.01, 0]) * DPH,
                                  eta, xi, L, g, w, 10 * 2 * math.pi / w)
    np.testing.assert_allclose(phi[:2], [-xi, eta], rtol=0, atol=1e-15)
    assert phi[2] == pytest.approx(eta * math.tan(L), abs=1e-15)


def test_z_bias_leak_hand_value():
    # 100 ug = 100e-6 * 9.80665 m/s^2; / g (same g) = 1e-4 rad; * sin 10 deg = 0.173648 -> 1.73648e-5 rad
    # = 1.73648e-5 * 206264.806" = 3.5818".
    leak = T.z_bias_leak(100 * UG, 10 * DEG, G_STANDARD)
    assert leak / ARCSEC == pytest.approx(3.58, abs=0.005)
    assert leak / ARCSEC == pytest.approx(1e-4 * 0.17364817766693 * 206264.80624709636, rel=1e-12)


def test_noise_floors_of_pitfall_6():
    g, L, T_s = 9.7965, 34.03 * DEG, 300.0
    arw, vrw = 0.001 * DPSH, 10 * UG
    # VRW / (g sqrt T) = 9.80665e-5 / (9.7965 * 17.3205) = 5.78e-7 rad = 0.119"
    assert T.accel_average_floor(vrw, g, T_s) / ARCSEC == pytest.approx(0.1192, abs=5e-4)
    # sqrt(ARW VRW / g) = sqrt(2.9089e-7 * 1.00104e-5) = 1.7064e-6 rad = 0.352"
    assert T.kalman_tilt_floor(arw, vrw, g) / ARCSEC == pytest.approx(0.352, abs=1e-3)
    # ARW / (w_ie cos L sqrt T) = 2.9089e-7 / (7.292115e-5 * 0.82876 * 17.3205) = 2.779e-4 rad = 57.3"
    assert T.heading_floor(arw, L, T_s) / ARCSEC == pytest.approx(57.3, abs=0.1)


def test_tilt_of():
    assert T.tilt_of(euler_to_dcm(10 * DEG, 0.0, 30 * DEG)) == pytest.approx(10 * DEG, abs=1e-12)
    # cos(tilt) = cos(pitch) cos(roll)
    C = euler_to_dcm(10 * DEG, 5 * DEG, 200 * DEG)
    assert T.tilt_of(C) == pytest.approx(math.acos(math.cos(10 * DEG) * math.cos(5 * DEG)), abs=1e-12)


def test_lsq_heading_dov_term_is_eq60_on_a_level_base_only():
    from dov_align_ros.core.rotations import euler_to_dcm

    lat, eta, xi = math.radians(34.03), 5.0 * ARCSEC, 18.0 * ARCSEC
    level = euler_to_dcm(0.0, 0.0, math.radians(30.0))
    assert T.lsq_heading_misalignment_from_dov(level, eta, xi, lat) == pytest.approx(eta * math.tan(lat),
                                                                                     rel=1e-9)
    tilted = euler_to_dcm(math.radians(10.0), 0.0, math.radians(30.0))
    got = T.lsq_heading_misalignment_from_dov(tilted, eta, xi, lat) / ARCSEC
    assert abs(got - eta * math.tan(lat) / ARCSEC) > 1.0


def test_lsq_time_to_sigma_with_a_rest_first():
    assert T.lsq_time_to_sigma(106.7, 0.0) == 106.7
    t = T.lsq_time_to_sigma(106.7, 60.0)
    t_rot = t - 60.0
    # the rotation time plus the rest's worth once the rotation has separated the bias is the limit's time
    assert t_rot + 60.0 * t_rot / (60.0 + t_rot) == pytest.approx(106.7, rel=1e-12)
    assert 106.7 < t < 106.7 + 60.0  # the rest helps, less than rotating would
