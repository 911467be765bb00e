"""Earth model of the alignment (dov_align_ros.core.earth): eq. 2, Somigliana, eq. 29 / eq. 5 and the
integral used by the coarse alignment.

Finding on eq. 5 (written down as the brief asks): eq. 5 *as printed* is not the transpose of eq. 29.
At t = t0 it equals ``[[0, 1, 0], [-sin L, 0, cos L], [cos L, 0, sin L]]``, not I: it is the familiar
``C_e^n`` with the longitude replaced by ``w_ie (t - t0)``, i.e. the paper's eq. 5 uses an Earth-centred
inertial frame whose x axis lies in the site meridian at t0 (call it i_e0), while eq. 29 (and the rest of
the derivation, ``C_n^{i_n0}(0) = I``) uses the local-level frame frozen at t0. The two agree up to the
constant ``C_{i_n0}^{i_e0} = eq5(0)^T``: ``C_{i_n0}^n(t) = eq5(t) eq5(0)^T``. The module uses the
i_n0 frame (eq. 29 transposed), which is what eqs. 4 and 7 need; the test below checks that relation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm

from dov_align_ros.core import earth as E
from dov_align_ros.core.rotations import skew
from dov_align_ros.core.units import ARCSEC

DEG = math.pi / 180.0
W = 7.292115e-5


def test_constants():
    assert E.OMEGA_IE == 7.292115e-5


def test_eq2_hand_computed_at_30_deg_1000_m():
    # L = 30 deg: sin^2 L = 1/4, sin^2 2L = 3/4.
    # 9.780327 * (1 + 0.00527094/4 + 0.0000232718*3/4) = 9.780327 * 1.00133518885 = 9.79338558356
    # minus 0.3086e-5 * 1000 = 0.003086  ->  9.79029958356 m/s^2
    assert E.normal_gravity_eq2(30.0 * DEG, 1000.0) == pytest.approx(9.79029958356, abs=1e-10)
    # Equator, sea level: the leading constant itself.
    assert E.normal_gravity_eq2(0.0, 0.0) == pytest.approx(9.780327, abs=1e-12)
    # Pole: sin^2 L = 1, sin 2L = 0: 9.780327 * 1.00527094 = 9.83187816...
    assert E.normal_gravity_eq2(90.0 * DEG, 0.0) == pytest.approx(9.780327 * 1.00527094, abs=1e-12)


def test_somigliana_equator_pole_and_free_air():
    assert E.normal_gravity_somigliana(0.0, 0.0) == pytest.approx(9.7803253359, abs=1e-10)
    assert E.normal_gravity_somigliana(90.0 * DEG, 0.0) == pytest.approx(9.8321849378, abs=1e-9)
    assert (E.normal_gravity_somigliana(45 * DEG, 0.0) - E.normal_gravity_somigliana(45 * DEG, 100.0)
            == pytest.approx(3.086e-4, abs=1e-12))
    assert E.normal_gravity("somigliana", 0.3, 10.0) == E.normal_gravity_somigliana(0.3, 10.0)
    assert E.normal_gravity("paper_eq2", 0.3, 10.0) == E.normal_gravity_eq2(0.3, 10.0)
    with pytest.raises(ValueError):
        E.normal_gravity("egm2008", 0.3, 0.0)


def test_somigliana_vs_grs80_series_and_eq2_offset():
    """Somigliana against the GRS80 series 9.780327 (1 + 0.0052790414 sin^2 L + 0.0000232718 sin^4 L)
    (within 0.2 mGal). Finding: eq. 2 as printed (0.00527094 sin^2 L + 0.0000232718 sin^2 2L) is not that
    series; it departs from Somigliana by up to ~31 mGal (15 mGal at 34 deg). Magnitude only: no DOV
    effect."""
    for lat in np.linspace(-89, 89, 37):
        L = lat * DEG
        s2 = math.sin(L) ** 2
        series = 9.780327 * (1 + 0.0052790414 * s2 + 0.0000232718 * s2 * s2)
        assert abs(series - E.normal_gravity_somigliana(L, 0.0)) < 0.2e-5
        assert abs(E.normal_gravity_eq2(L, 0.0) - E.normal_gravity_somigliana(L, 0.0)) < 35e-5


def test_omega_ie_n_and_specific_force():
    L = 34.03 * DEG
    np.testing.assert_allclose(E.omega_ie_n(L), [0.0, W * math.cos(L), W * math.sin(L)], rtol=1e-15)
    eta, xi, g = 5.0 * ARCSEC, 18.0 * ARCSEC, 9.8
    f = E.specific_force_n(g, eta, xi)
    assert np.linalg.norm(f) == pytest.approx(g, rel=1e-15)
    assert f[0] / f[2] == pytest.approx(eta, rel=1e-12)  # plumb line up ~ [eta, xi, 1]
    assert f[1] / f[2] == pytest.approx(xi, rel=1e-12)


def eq29_explicit(L: float, t: float) -> np.ndarray:
    """The explicit matrix of eq. 29 as printed."""
    s, c = math.sin(W * t), math.cos(W * t)
    sL, cL = math.sin(L), math.cos(L)
    return np.array([
        [c, -sL * s, cL * s],
        [sL * s, cL**2 + c * sL**2, (1 - c) * sL * cL],
        [-cL * s, (1 - c) * sL * cL, sL**2 + c * cL**2],
    ])


def eq5_printed(L: float, t: float) -> np.ndarray:
    s, c = math.sin(W * t), math.cos(W * t)
    sL, cL = math.sin(L), math.cos(L)
    return np.array([[-s, c, 0.0], [-sL * c, -sL * s, cL], [cL * c, cL * s, sL]])


TIMES = [0.0, 1.0, 180.0, 3600.0, 21600.0, 43082.0]


@pytest.mark.parametrize("lat_deg", [0.0, 34.03, -60.0, 89.0])
def test_C_n_in0_is_matrix_exponential_and_eq29(lat_deg):
    L = lat_deg * DEG
    er = E.EarthFrameRotation(L)
    K = skew(E.omega_ie_n(L))
    for t in TIMES:
        C = er.C_n_in0(t)
        np.testing.assert_allclose(C, expm(t * K), rtol=0, atol=1e-12)
        np.testing.assert_allclose(C, eq29_explicit(L, t), rtol=0, atol=1e-12)
        np.testing.assert_allclose(er.C_in0_n(t), C.T, rtol=0, atol=0)


def test_C_in0_n_physics_hand_case_equator():
    # At the equator the n frame turns eastwards about north: the inertial direction that was east at
    # t0 rises above the eastern horizon, [cos wt, 0, sin wt] in n at t; the spin axis stays put.
    er = E.EarthFrameRotation(0.0)
    t = 3600.0
    np.testing.assert_allclose(er.C_in0_n(t) @ [1, 0, 0], [math.cos(W * t), 0, math.sin(W * t)],
                               rtol=0, atol=1e-15)
    np.testing.assert_allclose(er.C_in0_n(t) @ [0, 1, 0], [0, 1, 0], rtol=0, atol=1e-15)


@pytest.mark.parametrize("lat_deg", [34.03, -20.0])
def test_C_in0_n_vs_paper_eq5(lat_deg):
    L = lat_deg * DEG
    er = E.EarthFrameRotation(L)
    # Eq. 5 as printed is not I at t0 (see the module docstring) ...
    assert np.abs(eq5_printed(L, 0.0) - np.eye(3)).max() > 0.5
    # ... it differs from the module's C_{i_n0}^n by the constant frame change eq5(0)^T.
    for t in TIMES:
        np.testing.assert_allclose(er.C_in0_n(t), eq5_printed(L, t) @ eq5_printed(L, 0.0).T,
                                   rtol=0, atol=1e-12)


def test_C_in0_n_many_matches_single():
    er = E.EarthFrameRotation(34.03 * DEG)
    t = np.array(TIMES)
    many = er.C_in0_n_many(t)
    for k, tk in enumerate(TIMES):
        np.testing.assert_allclose(many[k], er.C_in0_n(tk), rtol=0, atol=1e-14)


@pytest.mark.parametrize("t", [0.5, 180.0, 360.0, 7200.0])
def test_integral_C_n_in0_equals_quadrature(t):
    er = E.EarthFrameRotation(34.03 * DEG)
    ref, err = quad_vec(lambda tau: expm(tau * er.K), 0.0, t, epsabs=1e-13, epsrel=1e-13)
    np.testing.assert_allclose(er.integral_C_n_in0(t), ref, rtol=0, atol=1e-9 * t)
    # Leading order: t I + t^2/2 K.
    approx = t * np.eye(3) + 0.5 * t * t * er.K
    np.testing.assert_allclose(er.integral_C_n_in0(t), approx, rtol=0, atol=(W * t) ** 2 * t)
