"""Rotation matrices, Euler angles and quaternions of the base attitude.

Conventions (paper Sec. 2 and shared/spec/interfaces.md):
- n = East-North-Up, b = base right-front-up; `C_b^n` maps b-vectors into n (`v_n = C_b^n v_b`).
- Active elementary rotations: `Rx(a) = [[1,0,0],[0,c,-s],[0,s,c]]`,
  `Ry(a) = [[c,0,s],[0,1,0],[-s,0,c]]`, `Rz(a) = [[c,-s,0],[s,c,0],[0,0,1]]`.
- The truth's conversions come from `scipy.spatial.transform.Rotation`, an implementation independent
  of the alignment's hand-written `dov_align_ros.core.rotations` (the intentional twins); only the
  per-sample turntable rotation `rot_z_batch` is written out here (3x faster than scipy's, measured).
- `C_b^n = Rz(-heading) @ Rx(pitch) @ Ry(roll)`: heading clockwise from north (the b y-axis, "front",
  points to azimuth `heading`), pitch positive nose up, roll positive right wing down.
- Quaternions are ROS order `(x, y, z, w)`, rotate child vectors into the parent
  (`v_n = q v_b q^-1`), and are returned with `w >= 0`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from .units import DEG


def rot_z_batch(a_rad: np.ndarray) -> np.ndarray:
    """Active rotations about z, (N,) angles -> (N,3,3); C_p^b = Rz(theta) for the turntable."""
    a = np.asarray(a_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 2, 2] = 1.0
    return out


def dcm_from_euler_deg(pitch_deg: float, roll_deg: float, heading_deg: float) -> np.ndarray:
    """C_b^n = Rz(-heading) Rx(pitch) Ry(roll) (angles in degrees; intrinsic z-x-y sequence)."""
    return Rotation.from_euler("ZXY", [-heading_deg, pitch_deg, roll_deg], degrees=True).as_matrix()


def euler_deg_from_dcm(C_b_n: np.ndarray) -> tuple[float, float, float]:
    """(pitch_deg, roll_deg, heading_deg) of C_b^n = Rz(-heading) Rx(pitch) Ry(roll).

    Row 3 of C is [-cos(p) sin(r), sin(p), cos(p) cos(r)]; column 2 (front axis) is
    [sin(h) cos(p), cos(h) cos(p), sin(p)]. Heading is returned in [0, 360).
    """
    C = np.asarray(C_b_n, dtype=float)
    pitch = math.asin(max(-1.0, min(1.0, C[2, 1])))
    roll = math.atan2(-C[2, 0], C[2, 2])
    heading = math.atan2(C[0, 1], C[1, 1]) / DEG % 360.0
    return pitch / DEG, roll / DEG, heading


def quat_from_dcm(C: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix."""
    q = Rotation.from_matrix(np.asarray(C, dtype=float)).as_quat()
    return -q if q[3] < 0 else q


def dcm_from_quat(q_xyzw: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a quaternion (x, y, z, w) (normalised first): v_parent = C v_child."""
    return Rotation.from_quat(np.asarray(q_xyzw, dtype=float)).as_matrix()


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation nearest to M in the Frobenius norm (SVD, det +1): the chordal L2 mean of rotations
    is `nearest_rotation(mean of their matrices)`, as scipy's `Rotation.mean`."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=float))
    d = np.sign(np.linalg.det(U @ Vt))
    return U @ np.diag([1.0, 1.0, d]) @ Vt
