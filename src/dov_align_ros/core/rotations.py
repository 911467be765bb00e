"""Rotation algebra as plain functions (numpy), frames documented per function.

Conventions (``../shared/spec/interfaces.md``):
- ``C_a^b`` (named ``C_a_b``) rotates vectors from frame a into frame b: ``v_b = C_a_b @ v_a``.
- Quaternions are ROS order ``(x, y, z, w)`` and rotate child-frame vectors into the parent frame,
  like ``C_child^parent``; returned with ``w >= 0``.
- Misalignment ``phi`` of a computed frame n' against the reference n: ``C_b^n' = (I - [phi x]) C_b^n``.
- Euler angles of the base b (right-front-up, paper Sec. 2) in ENU:
  ``C_b^n = Rz(-heading) Rx(pitch) Ry(roll)``; heading clockwise from north (the b y axis, "front",
  points to azimuth ``heading``), pitch positive nose up, roll positive right wing down.

Intentional twins: the simulator's ``imu_sim_ros.attitude`` has its own ``dcm_from_euler_deg``,
``dcm_from_quat`` and ``quat_from_dcm`` (on ``scipy.spatial.transform.Rotation``) and ``rot_z_batch``
(and ``imu_sim_ros.earth`` its own gravity and Earth rate), independent of these on purpose, so that a
convention error cannot cancel between the truth and the estimator. The functions here are hand-written
(the estimator's hot path); the tests check them against ``Rotation`` and against the simulator's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "dcm_to_euler", "dcm_to_quat", "dcm_to_rotvec", "dcm_to_rotvec_many", "euler_to_dcm", "misalignment",
    "orthonormalize", "orthonormalize_many", "quat_to_dcm", "rot_x", "rot_y", "rot_z", "rot_z_many",
    "rotvec_to_dcm", "skew", "triad",
]

_EYE3 = np.eye(3)
_EYE3.setflags(write=False)  # added to, never changed


def skew(v: np.ndarray) -> NDArray[np.float64]:
    """``[v x]``: the matrix with ``skew(v) @ u == cross(v, u)``."""
    x, y, z = v.tolist() if isinstance(v, np.ndarray) else v
    return np.array((0.0, -z, y, z, 0.0, -x, -y, x, 0.0)).reshape(3, 3)


def rot_x(a: float) -> NDArray[np.float64]:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> NDArray[np.float64]:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> NDArray[np.float64]:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_z_many(theta: np.ndarray) -> NDArray[np.float64]:
    """``Rz(theta_k)`` for an array of angles, shape (N, 3, 3) (``C_p^b`` of the turntable)."""
    c, s = np.cos(theta), np.sin(theta)
    out = np.zeros((len(theta), 3, 3))
    out[:, 0, 0] = c
    out[:, 0, 1] = -s
    out[:, 1, 0] = s
    out[:, 1, 1] = c
    out[:, 2, 2] = 1.0
    return out


def euler_to_dcm(pitch: float, roll: float, heading: float) -> NDArray[np.float64]:
    """``C_b^n`` from pitch, roll, heading (rad) in the convention of this module."""
    return rot_z(-heading) @ rot_x(pitch) @ rot_y(roll)


def dcm_to_euler(C_b_n: np.ndarray) -> tuple[float, float, float]:
    """(pitch, roll, heading) in rad from ``C_b^n``; heading in [0, 2 pi)."""
    pitch = math.asin(max(-1.0, min(1.0, C_b_n[2, 1])))
    roll = math.atan2(-C_b_n[2, 0], C_b_n[2, 2])
    heading = math.atan2(C_b_n[0, 1], C_b_n[1, 1]) % (2.0 * math.pi)
    return pitch, roll, heading


def quat_to_dcm(q_xyzw: np.ndarray) -> NDArray[np.float64]:
    """DCM of a unit quaternion (x, y, z, w): the rotation child -> parent."""
    x, y, z, w = np.asarray(q_xyzw, dtype=float) / np.linalg.norm(q_xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def dcm_to_quat(C: np.ndarray) -> NDArray[np.float64]:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (Shepperd's method)."""
    tr = C[0, 0] + C[1, 1] + C[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        v = [(C[2, 1] - C[1, 2]) / s, (C[0, 2] - C[2, 0]) / s, (C[1, 0] - C[0, 1]) / s, 0.25 * s]
    elif C[0, 0] > C[1, 1] and C[0, 0] > C[2, 2]:
        s = 2.0 * math.sqrt(1.0 + C[0, 0] - C[1, 1] - C[2, 2])
        v = [0.25 * s, (C[0, 1] + C[1, 0]) / s, (C[0, 2] + C[2, 0]) / s, (C[2, 1] - C[1, 2]) / s]
    elif C[1, 1] > C[2, 2]:
        s = 2.0 * math.sqrt(1.0 + C[1, 1] - C[0, 0] - C[2, 2])
        v = [(C[0, 1] + C[1, 0]) / s, 0.25 * s, (C[1, 2] + C[2, 1]) / s, (C[0, 2] - C[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + C[2, 2] - C[0, 0] - C[1, 1])
        v = [(C[0, 2] + C[2, 0]) / s, (C[1, 2] + C[2, 1]) / s, 0.25 * s, (C[1, 0] - C[0, 1]) / s]
    q = np.array(v, dtype=float)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def rotvec_to_dcm(phi: np.ndarray) -> NDArray[np.float64]:
    """Rodrigues: ``exp([phi x])``."""
    v = phi if type(phi) is np.ndarray and phi.ndim == 1 and phi.dtype == np.float64 else (
        np.asarray(phi, dtype=float).ravel(order="K"))
    a = math.sqrt(float(v.dot(v)))  # np.linalg.norm(phi), as it computes it
    K = skew(v)
    R: NDArray[np.float64]
    if a < 1e-8:  # (ndarray.dot: matmul's bits, a call less; I + s K summed in place as s K + I)
        R = K + _EYE3
        R += (0.5 * K).dot(K)
    else:
        R = math.sin(a) / a * K
        R += _EYE3
        R += ((1.0 - math.cos(a)) / (a * a) * K).dot(K)
    return R


def orthonormalize(C: np.ndarray) -> NDArray[np.float64]:
    """Nearest rotation matrix (polar decomposition by SVD)."""
    u, _, vt = np.linalg.svd(C)
    R: NDArray[np.float64] = u @ vt
    if np.linalg.det(R) < 0:
        u[:, -1] *= -1
        R = u @ vt
    return R


def orthonormalize_many(C: np.ndarray) -> NDArray[np.float64]:
    """:func:`orthonormalize` of a stack (N, 3, 3)."""
    u, _, vt = np.linalg.svd(C)
    R: NDArray[np.float64] = u @ vt
    neg = np.linalg.det(R) < 0
    if neg.any():
        u[neg, :, -1] *= -1
        R[neg] = u[neg] @ vt[neg]
    return R


def misalignment(C_b_n_computed: np.ndarray, C_b_n_reference: np.ndarray) -> NDArray[np.float64]:
    """``phi`` with ``C_b^n' = (I - [phi x]) C_b^n`` (exact rotation vector of ``C_n^n'``, sign flipped).

    ``C_n^n' = C_b^n' C_n^b = exp(-[phi x])``; for small angles the two definitions agree.
    """
    E = C_b_n_computed @ C_b_n_reference.T
    return -dcm_to_rotvec(E)


def dcm_to_rotvec(C: np.ndarray) -> NDArray[np.float64]:
    """Rotation vector of a rotation matrix (inverse of :func:`rotvec_to_dcm`)."""
    q = dcm_to_quat(C)
    v = q[:3]
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return 2.0 * v
    angle = 2.0 * math.atan2(s, q[3])
    return v / s * angle


def dcm_to_rotvec_many(C: np.ndarray) -> NDArray[np.float64]:
    """:func:`dcm_to_rotvec` of a stack of rotation matrices (N, 3, 3) -> (N, 3): the angle from
    ``atan2(|v|, (tr - 1) / 2)`` with ``v`` the skew part, exact away from 180 deg (there, and beyond
    3 rad, the one-matrix Shepperd route)."""
    C = np.asarray(C, dtype=float).reshape(-1, 3, 3)
    v = 0.5 * np.stack([C[:, 2, 1] - C[:, 1, 2], C[:, 0, 2] - C[:, 2, 0], C[:, 1, 0] - C[:, 0, 1]], axis=1)
    s = np.linalg.norm(v, axis=1)
    angle = np.arctan2(s, 0.5 * (np.trace(C, axis1=1, axis2=2) - 1.0))
    scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 1.0)
    out: NDArray[np.float64] = v * scale[:, None]
    for k in np.flatnonzero(angle > 3.0):
        out[k] = dcm_to_rotvec(C[k])
    return out


def triad(v1_a: np.ndarray, v2_a: np.ndarray, v1_b: np.ndarray, v2_b: np.ndarray) -> NDArray[np.float64]:
    """``C_b^a`` from two vector pairs observed in frames a and b (paper eq. 7, orthonormalised).

    Rows of each triad are ``v1``, ``v1 x v2`` and ``(v1 x v2) x v1``, each normalised, so
    ``C_b^a = M_a^T M_b`` (for orthonormal ``M_a``, ``M_a^-1 = M_a^T``).
    """
    def frame(v1: np.ndarray, v2: np.ndarray) -> NDArray[np.float64]:
        r1 = v1 / np.linalg.norm(v1)
        r2 = np.cross(v1, v2)
        r2 /= np.linalg.norm(r2)
        r3 = np.cross(r2, r1)
        return np.vstack([r1, r2, r3])

    C_b_a: NDArray[np.float64] = frame(v1_a, v2_a).T @ frame(v1_b, v2_b)
    return C_b_a


def quat_times_rz(q_bn_xyzw: Sequence[float] | np.ndarray, theta: ArrayLike) -> NDArray[np.float64]:
    """``q_bn (x) q_z(theta)``: orientation of p in ENU from the base attitude and the table angle(s).

    ``C_p^n = C_b^n Rz(theta)``, so ``q_pn = q_bn * (0, 0, sin(theta/2), cos(theta/2))``. ``theta`` is a
    scalar or an (N,) array; returns (4,) or (N, 4) in (x, y, z, w), ``w >= 0``.
    """
    x, y, z, w = (float(v) for v in q_bn_xyzw)
    th = np.asarray(theta, dtype=float)
    s, c = np.sin(0.5 * th), np.cos(0.5 * th)
    out = np.stack([x * c + y * s, y * c - x * s, z * c + w * s, w * c - z * s], axis=-1)
    sign = np.where(out[..., 3] < 0.0, -1.0, 1.0)
    return out * sign[..., None] if out.ndim == 2 else out * sign
