"""Rotation algebra of the alignment core (dov_align_ros.core.rotations).

References are built here from first principles (axis geometry, scipy.spatial.transform, the paper's
eq. 7 written out with an explicit matrix inverse), never from values printed by the module.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dov_align_ros.core import rotations as R
from dov_align_ros.core.units import ARCSEC

DEG = math.pi / 180.0


def random_rotations(n: int, seed: int = 0) -> np.ndarray:
    return Rotation.random(n, random_state=seed).as_matrix()


# ------------------------------------------------------------------------------------------ skew
def test_skew_is_the_cross_product_matrix():
    rng = np.random.default_rng(1)
    for _ in range(20):
        v, u = rng.normal(size=3), rng.normal(size=3)
        S = R.skew(v)
        np.testing.assert_allclose(S @ u, np.cross(v, u), rtol=0, atol=1e-15)
        np.testing.assert_array_equal(S, -S.T)
    # Hand-written case: [e_x x] e_y = e_z.
    np.testing.assert_array_equal(R.skew(np.array([1.0, 0.0, 0.0])) @ np.array([0.0, 1.0, 0.0]),
                                  [0.0, 0.0, 1.0])


def test_elementary_rotations_are_active_and_right_handed():
    # Rz(+90 deg) takes x to y (counter-clockwise about +z, as C_p^b = Rz(theta) of the spec).
    np.testing.assert_allclose(R.rot_z(math.pi / 2) @ [1, 0, 0], [0, 1, 0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(R.rot_x(math.pi / 2) @ [0, 1, 0], [0, 0, 1], rtol=0, atol=1e-15)
    np.testing.assert_allclose(R.rot_y(math.pi / 2) @ [0, 0, 1], [1, 0, 0], rtol=0, atol=1e-15)
    th = np.array([0.0, 0.3, -2.0, 7.0])
    many = R.rot_z_many(th)
    for k, a in enumerate(th):
        np.testing.assert_allclose(many[k], R.rot_z(a), rtol=0, atol=1e-15)


# ------------------------------------------------------------------------------------------ Euler
def euler_reference(pitch: float, roll: float, heading: float) -> np.ndarray:
    """C_b^n built from the documented axis geometry (b = right-front-up, n = ENU).

    front (b y) points to azimuth ``heading`` (clockwise from north) and is raised by ``pitch``;
    right (b x) is horizontal before the roll; roll turns right and up about front, right wing down.
    """
    sh, ch, sp, cp = math.sin(heading), math.cos(heading), math.sin(pitch), math.cos(pitch)
    front = np.array([sh * cp, ch * cp, sp])
    right0 = np.array([ch, -sh, 0.0])
    up0 = np.cross(right0, front)
    right = math.cos(roll) * right0 - math.sin(roll) * up0
    up = math.sin(roll) * right0 + math.cos(roll) * up0
    return np.column_stack([right, front, up])


def test_euler_convention_heading_90_points_front_east():
    C = R.euler_to_dcm(0.0, 0.0, 90.0 * DEG)
    np.testing.assert_allclose(C[:, 1], [1.0, 0.0, 0.0], rtol=0, atol=1e-15)  # b y (front) -> east
    np.testing.assert_allclose(C[:, 0], [0.0, -1.0, 0.0], rtol=0, atol=1e-15)  # b x (right) -> south
    # Heading 30 deg: front at azimuth 30 deg, i.e. [sin 30, cos 30, 0] in ENU.
    C = R.euler_to_dcm(0.0, 0.0, 30.0 * DEG)
    np.testing.assert_allclose(C[:, 1], [0.5, math.sqrt(3) / 2, 0.0], rtol=0, atol=1e-15)


def test_euler_convention_pitch_nose_up_roll_right_wing_down():
    C = R.euler_to_dcm(10.0 * DEG, 0.0, 0.0)
    assert C[2, 1] == pytest.approx(math.sin(10.0 * DEG), abs=1e-15)  # front goes up
    C = R.euler_to_dcm(0.0, 10.0 * DEG, 0.0)
    assert C[2, 0] == pytest.approx(-math.sin(10.0 * DEG), abs=1e-15)  # right wing goes down
    assert C[2, 1] == pytest.approx(0.0, abs=1e-15)


def test_euler_matches_independent_geometry():
    rng = np.random.default_rng(2)
    for _ in range(50):
        p, r, h = rng.uniform(-80, 80) * DEG, rng.uniform(-170, 170) * DEG, rng.uniform(0, 360) * DEG
        np.testing.assert_allclose(R.euler_to_dcm(p, r, h), euler_reference(p, r, h), rtol=0, atol=1e-14)


def test_euler_round_trip():
    rng = np.random.default_rng(3)
    for _ in range(200):
        p, r, h = rng.uniform(-89, 89) * DEG, rng.uniform(-179, 179) * DEG, rng.uniform(0, 359.9) * DEG
        p2, r2, h2 = R.dcm_to_euler(R.euler_to_dcm(p, r, h))
        assert (p2, r2, h2) == pytest.approx((p, r, h), abs=1e-12)
        assert 0.0 <= h2 < 2 * math.pi
    # Heading is reported in [0, 2 pi): -30 deg comes back as 330 deg.
    _, _, h = R.dcm_to_euler(R.euler_to_dcm(0.0, 0.0, -30.0 * DEG))
    assert h == pytest.approx(330.0 * DEG, abs=1e-12)


# ------------------------------------------------------------------------------------------ quaternions
def test_quat_to_dcm_matches_scipy_and_ros_order():
    rng = np.random.default_rng(4)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        np.testing.assert_allclose(R.quat_to_dcm(q), Rotation.from_quat(q).as_matrix(), rtol=0, atol=1e-14)
    # Hand case: 90 deg about +z is (0, 0, sin 45, cos 45) in (x, y, z, w); it turns x into y.
    q = np.array([0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)])
    np.testing.assert_allclose(R.quat_to_dcm(q) @ [1, 0, 0], [0, 1, 0], rtol=0, atol=1e-15)


@pytest.mark.parametrize("angle_deg", [0.0, 1e-6, 30.0, 120.0, 179.0, 179.999, 180.0])
def test_dcm_quat_round_trip_all_branches(angle_deg):
    rng = np.random.default_rng(int(angle_deg * 1000) % 2**31)
    for _ in range(20):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        C = Rotation.from_rotvec(axis * angle_deg * DEG).as_matrix()
        q = R.dcm_to_quat(C)
        assert q[3] >= 0.0
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
        np.testing.assert_allclose(R.quat_to_dcm(q), C, rtol=0, atol=1e-14)
        ref = Rotation.from_matrix(C).as_quat()
        ref = -ref if ref[3] < 0 else ref
        if angle_deg < 179.5:  # w > 0 fixes the sign uniquely
            np.testing.assert_allclose(q, ref, rtol=0, atol=1e-14)


def test_quat_negative_w_input_same_rotation_and_normalised_output():
    q = np.array([0.1, -0.2, 0.3, -0.9])
    q /= np.linalg.norm(q)
    np.testing.assert_allclose(R.quat_to_dcm(q), R.quat_to_dcm(-q), rtol=0, atol=1e-15)
    back = R.dcm_to_quat(R.quat_to_dcm(q))
    np.testing.assert_allclose(back, -q, rtol=0, atol=1e-14)


def test_rotvec_round_trip_against_scipy():
    rng = np.random.default_rng(5)
    for scale in (1e-10, 1e-5, 0.3, 3.0):
        for _ in range(10):
            phi = rng.normal(size=3)
            phi *= scale / np.linalg.norm(phi)
            C = R.rotvec_to_dcm(phi)
            np.testing.assert_allclose(C, Rotation.from_rotvec(phi).as_matrix(), rtol=0, atol=1e-14)
            np.testing.assert_allclose(R.dcm_to_rotvec(C), phi, rtol=1e-9, atol=1e-16)


def test_orthonormalize_recovers_rotation():
    C = random_rotations(1, 6)[0]
    noisy = C + 1e-6 * np.random.default_rng(6).normal(size=(3, 3))
    M = R.orthonormalize(noisy)
    np.testing.assert_allclose(M @ M.T, np.eye(3), rtol=0, atol=1e-14)
    assert np.linalg.det(M) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(M, C, rtol=0, atol=1e-5)


# ------------------------------------------------------------------------------------------ misalignment
def test_misalignment_sign_small_angle_definition():
    """C' = (I - [phi x]) C gives back phi (to second order in phi)."""
    rng = np.random.default_rng(7)
    for C in random_rotations(10, 7):
        phi = rng.normal(size=3) * 30.0 * ARCSEC
        C_comp = (np.eye(3) - R.skew(phi)) @ C
        got = R.misalignment(C_comp, C)
        # Second-order terms are |phi|^2 ~ 2e-8 rad relative to 1.5e-4: 1e-3 relative is generous.
        np.testing.assert_allclose(got, phi, rtol=0, atol=1e-3 * np.linalg.norm(phi))


def test_misalignment_exact_for_exponential_form():
    rng = np.random.default_rng(8)
    for C in random_rotations(10, 8):
        phi = rng.normal(size=3) * 1e-3
        C_comp = Rotation.from_rotvec(-phi).as_matrix() @ C
        np.testing.assert_allclose(R.misalignment(C_comp, C), phi, rtol=0, atol=1e-15)


def test_misalignment_hand_case_heading():
    # Computed frame turned by +1" counter-clockwise about up (n' axes = Rz(+1") n axes):
    # C_b^n' = Rz(1")^T C_b^n = (I - [phi x]) C_b^n with phi = [0, 0, 1"].
    C = R.euler_to_dcm(10 * DEG, 0.0, 30 * DEG)
    C_comp = R.rot_z(ARCSEC).T @ C
    np.testing.assert_allclose(R.misalignment(C_comp, C), [0.0, 0.0, ARCSEC], rtol=0, atol=1e-15)


# ------------------------------------------------------------------------------------------ triad (eq. 7)
def paper_eq7(g1_n, g2_n, g1_b, g2_b):
    """Eq. 7 literally: [g1; g1 x g2; g1 x g2 x g1]^(-1) of the reference frame times that of the
    body frame."""
    def M(a, b):
        return np.vstack([a, np.cross(a, b), np.cross(np.cross(a, b), a)])
    return np.linalg.inv(M(g1_n, g2_n)) @ M(g1_b, g2_b)


def test_triad_recovers_known_rotation():
    rng = np.random.default_rng(9)
    for C in random_rotations(20, 9):
        v1_b, v2_b = rng.normal(size=3) * 9.8, rng.normal(size=3) * 3.0
        v1_a, v2_a = C @ v1_b, C @ v2_b
        got = R.triad(v1_a, v2_a, v1_b, v2_b)
        np.testing.assert_allclose(got, C, rtol=0, atol=1e-13)
        np.testing.assert_allclose(got, paper_eq7(v1_a, v2_a, v1_b, v2_b), rtol=0, atol=1e-12)


def test_triad_first_vector_is_exact_and_output_orthonormal_with_noise():
    rng = np.random.default_rng(10)
    C = random_rotations(1, 10)[0]
    v1_b, v2_b = np.array([0.1, -0.2, 9.8]), np.array([3.0, 1.0, 0.5])
    v1_a = C @ v1_b
    v2_a = C @ v2_b + 1e-3 * rng.normal(size=3)  # inconsistent second pair
    got = R.triad(v1_a, v2_a, v1_b, v2_b)
    np.testing.assert_allclose(got @ got.T, np.eye(3), rtol=0, atol=1e-14)
    assert np.linalg.det(got) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(got @ v1_b, v1_a, rtol=0, atol=1e-13)  # the first pair is matched exactly


# ------------------------------------------------------------------------- the simulator's twins
def test_euler_and_turntable_rotations_match_scipy():
    rng = np.random.default_rng(7)
    for pitch, roll, heading in rng.uniform([-89, -179, 0], [89, 179, 360], size=(50, 3)):
        ref = Rotation.from_euler("ZXY", [-heading, pitch, roll], degrees=True).as_matrix()
        np.testing.assert_allclose(R.euler_to_dcm(pitch * DEG, roll * DEG, heading * DEG), ref, atol=1e-14)
    theta = rng.uniform(-10.0, 10.0, 200)
    np.testing.assert_allclose(R.rot_z_many(theta), Rotation.from_euler("z", theta[:, None]).as_matrix(),
                               atol=1e-14)


def test_core_and_simulator_twins_agree():
    """The estimator's hand-written rotations and the simulator's (scipy-based) give the same numbers."""
    from imu_sim_ros import attitude as S

    rng = np.random.default_rng(11)
    for C in random_rotations(100, seed=3):
        pitch, roll, heading = (math.degrees(a) for a in R.dcm_to_euler(C))
        np.testing.assert_allclose(S.dcm_from_euler_deg(pitch, roll, heading), C, atol=1e-13)
        np.testing.assert_allclose(S.euler_deg_from_dcm(C), (pitch, roll, heading), atol=1e-9)
        np.testing.assert_allclose(S.quat_from_dcm(C), R.dcm_to_quat(C), atol=1e-14)
        q = R.dcm_to_quat(C)
        np.testing.assert_allclose(S.dcm_from_quat(q), R.quat_to_dcm(q), atol=1e-14)
    theta = rng.uniform(-10.0, 10.0, 100)
    np.testing.assert_allclose(S.rot_z_batch(theta), R.rot_z_many(theta), atol=0)


def test_stacked_rotvec_and_orthonormalize_match_one_at_a_time():
    """dcm_to_rotvec_many and orthonormalize_many (the motion figures' batched forms) give the
    one-matrix results, from microradians to near 180 deg, and a perturbed stack comes back to the
    nearest rotations."""
    rng = np.random.default_rng(5)
    for size in (1e-6, 1e-3, 0.3, 2.0, 3.13):
        v = rng.normal(size=(40, 3))
        v *= (size * rng.uniform(0.5, 1.0, 40) / np.linalg.norm(v, axis=1))[:, None]
        C = np.array([R.rotvec_to_dcm(x) for x in v])
        np.testing.assert_allclose(R.dcm_to_rotvec_many(C), v, atol=1e-12, rtol=0)
        np.testing.assert_allclose(R.dcm_to_rotvec_many(C), [R.dcm_to_rotvec(c) for c in C], atol=1e-12)
        M = C + rng.normal(scale=1e-4, size=C.shape)
        np.testing.assert_allclose(R.orthonormalize_many(M), [R.orthonormalize(m) for m in M], atol=1e-14)
