"""Average of the computed attitude over the last whole revolution (dov_align_ros.core.revolution).

A computed ``C_b^n`` that wobbles at the table period, ``exp([w(theta) x]) C_true`` with
``w(theta) = A [cos(theta + b), sin(theta + b), 0.3 cos theta]``, averages back to ``C_true`` over one
revolution: the first-order term integrates to zero and the second-order one is symmetric, which the
polar decomposition removes.
"""

from __future__ import annotations

import math

import numpy as np

from dov_align_ros.core.revolution import RevolutionAverage
from dov_align_ros.core.rotations import euler_to_dcm, misalignment, rotvec_to_dcm
from dov_align_ros.core.units import ARCSEC

DEG = math.pi / 180.0
C_TRUE = euler_to_dcm(10 * DEG, 0.0, 30 * DEG)
A = 20.0 * ARCSEC


def wobbled(theta: float) -> np.ndarray:
    w = A * np.array([math.cos(theta + 0.7), math.sin(theta + 0.7), 0.3 * math.cos(theta)])
    return rotvec_to_dcm(w) @ C_TRUE


def err_arcsec(C: np.ndarray) -> float:
    return float(np.linalg.norm(misalignment(C, C_TRUE)) / ARCSEC)


def test_mean_over_one_revolution_removes_the_wobble():
    avg = RevolutionAverage()
    step = 1.2 * DEG  # 12 deg/s at 0.1 s
    worst_latest = 0.0
    for k in range(700):  # 2.3 revolutions
        th = 0.123 + k * step
        C = wobbled(th)
        avg.add(th, C)
        worst_latest = max(worst_latest, err_arcsec(C))
        m = avg.mean(C)
        if k * step >= 2 * math.pi + 1e-9:
            assert err_arcsec(m) < 1e-6, k  # from ~20" to rounding: trapezoid is exact for harmonics
        elif k * step < 2 * math.pi - 1e-9:
            assert m is C  # not a whole revolution yet: the latest attitude
    assert worst_latest > 19.0


def test_mean_weights_by_angle_for_a_nonuniform_rate():
    """Pitfall 5: the table accelerates, so samples are not uniform in angle."""
    avg = RevolutionAverage()
    ths = 0.5 * 0.002 * np.arange(1500.0) ** 2 * DEG  # constant acceleration from rest
    for th in ths:
        avg.add(float(th), wobbled(float(th)))
    assert ths[-1] - ths[0] > 2 * math.pi
    assert err_arcsec(avg.mean(wobbled(float(ths[-1])))) < 0.001
    # A plain sample mean over the same last revolution would not cancel the wobble.
    last = ths >= ths[-1] - 2 * math.pi
    M = np.mean([wobbled(float(t)) for t in ths[last]], axis=0)
    u, _, vt = np.linalg.svd(M)
    assert err_arcsec(u @ vt) > 0.05


def test_negative_direction_and_reversal_resets():
    avg = RevolutionAverage()
    step = 1.2 * DEG
    th = 0.0
    for _ in range(450):  # 1.5 revolutions forwards
        th += step
        avg.add(th, wobbled(th))
    assert err_arcsec(avg.mean(wobbled(th))) < 0.005
    # Reversal: history cleared, the latest attitude is reported until a whole backward revolution.
    back = 0
    while True:
        th -= step
        back += 1
        C = wobbled(th)
        avg.add(th, C)
        m = avg.mean(C)
        if back * step < 2 * math.pi - step - 1e-9:
            assert m is C, back
        if back * step > 2 * math.pi + step:
            assert err_arcsec(m) < 0.005
            break


def test_static_table_never_averages():
    avg = RevolutionAverage()
    for _ in range(100):
        avg.add(0.0, wobbled(0.0))
    latest = wobbled(0.0)
    assert avg.mean(latest) is latest


def test_factors_given_instead_of_their_product_give_the_same_bits():
    """The pipeline hands over the matrices whose product the attitude is; the mean, the transform and
    what follows are those of the product formed at once (left to right)."""
    rng = np.random.default_rng(3)
    by_product, by_factors = RevolutionAverage(), RevolutionAverage()
    step = 1.2 * DEG
    for k in range(420):
        th = k * step
        F = [rotvec_to_dcm(rng.standard_normal(3) * 1e-3) for _ in range(3)]
        by_product.add(th, F[0].T.dot(F[1]).dot(F[2]))
        by_factors.add(th, F[0].T, F[1], F[2])
        if k in (100, 350):
            assert np.array_equal(by_factors.mean(F[2]), by_product.mean(F[2]))
    R = rotvec_to_dcm(np.array([1e-5, -2e-5, 3e-5]))
    for avg in (by_product, by_factors):
        avg.transform(lambda th, dth, C: R @ C)
        avg.add(420 * step, F[0], F[1])
        avg.add(421 * step, F[0].dot(F[1]))
    assert np.array_equal(by_factors.mean(F[2]), by_product.mean(F[2]))
    assert not np.array_equal(by_factors.mean(F[2]), F[2])
