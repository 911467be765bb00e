"""Strapdown attitude from instantaneous rates (dov_align_ros.core.strapdown), pitfall 1.

Reference motion with a closed-form attitude: ``C(t) = exp(t [a x]) exp(t [b x])`` (a horizontal
"Earth-like" rate a, fixed in the outer frame, and a table rate b about z). Its body rate is
``w(t) = exp(-t [b x]) a + b``: the horizontal part turns in the body at the table rate (coning).

Hand derivation of the errors after T with step dt (|a| << |b|, a perpendicular to b):
- rectangle rule: per step the body-frame error is ``(b x a) dt^2 / 2``; seen from the outer frame it
  turns about a at |a|, so the total is
  ``|b| |a| dt / 2 * |int_0^T exp(i |a| t) dt| = |b| dt sin(|a| T / 2)``;
- trapezoid + coning: the trapezoid misses ``-dt^3/12 w''`` per step with ``|w''| = |b|^2 |a|``, directed
  along a (not turned), so the total is ``|a| |b|^2 dt^2 T / 12``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dov_align_ros.core import strapdown as S


def test_rotation_increments_constant_rate_is_exact():
    rng = np.random.default_rng(0)
    w = rng.normal(size=(50, 3))
    dt = rng.uniform(0.001, 0.02, size=50)
    np.testing.assert_array_equal(S.rotation_increments(w, w.copy(), dt), w * dt[:, None])


def test_rotation_increments_formula_hand_case():
    w0 = np.array([[1.0, 0.0, 0.0]])
    w1 = np.array([[0.0, 1.0, 0.0]])
    dt = np.array([0.1])
    # (w0 + w1) dt / 2 + (w0 x w1) dt^2 / 12 = [0.05, 0.05, 0.01/12]
    np.testing.assert_allclose(S.rotation_increments(w0, w1, dt), [[0.05, 0.05, 0.01 / 12]], rtol=1e-15)


def test_cross_rows_matches_numpy():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    np.testing.assert_allclose(S.cross_rows(a, b), np.cross(a, b), rtol=0, atol=1e-15)


def test_rotvec_to_quat_many_matches_scipy():
    rng = np.random.default_rng(2)
    v = rng.normal(size=(30, 3)) * np.logspace(-12, 0.5, 30)[:, None]
    v[0] = 0.0
    q = S.rotvec_to_quat_many(v)
    ref = Rotation.from_rotvec(v).as_quat()
    # Same rotation; the sign is that of cos(|v|/2) (negative beyond pi, harmless for increments).
    sign = np.where(np.linalg.norm(v, axis=1) > math.pi, -1.0, 1.0) * np.sign(ref[:, 3])
    np.testing.assert_allclose(q, ref * sign[:, None], rtol=0, atol=1e-15)


def test_chain_quaternions_vs_scipy_composition():
    rng = np.random.default_rng(3)
    q0 = Rotation.random(random_state=4)
    dq = Rotation.from_rotvec(rng.normal(size=(200, 3)) * 0.05)
    got = S.chain_quaternions(tuple(q0.as_quat()), dq.as_quat())
    ref = q0
    for k in range(len(dq)):
        ref = ref * dq[k]  # q_k = q_{k-1} * dq_k: matrices C_{k-1} @ dC_k
        np.testing.assert_allclose(S.quat_to_dcm_many(got[k:k + 1])[0], ref.as_matrix(), rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, rtol=0, atol=1e-15)


def test_quat_to_dcm_many_matches_scipy():
    q = Rotation.random(20, random_state=5).as_quat()
    np.testing.assert_allclose(S.quat_to_dcm_many(q), Rotation.from_quat(q).as_matrix(), rtol=0, atol=1e-14)


def coning_case(dt=0.01, T=60.0):
    a = np.array([0.02, 0.01, 0.0])
    b = np.array([0.0, 0.0, 0.2])
    n = int(round(T / dt))
    t = np.arange(n + 1) * dt
    w = Rotation.from_rotvec(-t[:, None] * b).apply(a) + b
    truth = Rotation.from_rotvec(T * a) * Rotation.from_rotvec(T * b)
    return a, b, w, truth, n


def rectangle_rule(w, dt):
    """C <- C exp([w_k dt x]) with the instantaneous rate at the start of each interval."""
    q = S.chain_quaternions((0.0, 0.0, 0.0, 1.0), S.rotvec_to_quat_many(w[:-1] * dt))
    return Rotation.from_quat(q[-1])


def test_coning_trapezoid_beats_rectangle_rule():
    dt, T = 0.01, 60.0
    a, b, w, truth, n = coning_case(dt, T)
    att = S.InertialAttitude(w[0])
    C = att.propagate(w[1:], np.full(n, dt))
    err_trap = (Rotation.from_matrix(C[-1]).inv() * truth).magnitude()
    err_rect = (rectangle_rule(w, dt).inv() * truth).magnitude()
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    rect_theory = nb * dt * math.sin(na * T / 2)
    trap_theory = na * nb**2 * dt**2 * T / 12
    assert err_rect == pytest.approx(rect_theory, rel=0.02)
    assert err_trap == pytest.approx(trap_theory, rel=0.02)
    assert err_rect / err_trap > 1000.0
    assert err_trap < 1e-6  # rad, vs 1.2e-3 for the rectangle rule


def test_inertial_attitude_starts_at_identity_and_block_split_is_irrelevant():
    dt = 0.01
    _, _, w, _, n = coning_case(dt, 10.0)
    one = S.InertialAttitude(w[0]).propagate(w[1:], np.full(n, dt))
    att = S.InertialAttitude(w[0])
    cuts = [0, 1, 7, 300, 301, n]
    parts = [att.propagate(w[1 + i:1 + j], np.full(j - i, dt)) for i, j in zip(cuts[:-1], cuts[1:])]
    np.testing.assert_allclose(np.concatenate(parts), one, rtol=0, atol=1e-14)
    # The first propagated sample is one step from identity.
    first = Rotation.from_rotvec(0.5 * (w[0] + w[1]) * dt).as_matrix()
    np.testing.assert_allclose(one[0], first, rtol=0, atol=1e-9)
