"""Message <-> number conversions for the alignment node (no rclpy import: usable by tests and tools).

Stamps cross every seam as int nanoseconds (``core.units.stamp_ns``). Quaternions are ROS order
(x, y, z, w) rotating child-frame vectors into ENU.
"""

from __future__ import annotations

import numpy as np

from ..core.units import sec_nanosec, stamp_ns

__all__ = [
    "UNKNOWN_COVARIANCE", "covariance_diag", "fill_vector3", "joint_position", "quat_times_rz", "set_stamp",
    "stamp_ns", "unit_quaternion",
]


def set_stamp(stamp, ns: int) -> None:
    """Write int ns into a ``builtin_interfaces/Time`` in place (negative stamps are clamped to 0)."""
    sec, nsec = sec_nanosec(max(0, int(ns)))
    stamp.sec = sec
    stamp.nanosec = nsec


def quat_times_rz(q_bn_xyzw, theta) -> np.ndarray:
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


def unit_quaternion(values, tol: float = 1e-3) -> np.ndarray | None:
    """(x, y, z, w) as a float array if finite and of norm 1 within ``tol``, else None."""
    try:
        q = np.asarray([float(v) for v in values], dtype=float)
    except (TypeError, ValueError):
        return None
    if q.shape != (4,) or not np.isfinite(q).all():
        return None
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > tol:
        return None
    return q / n


def joint_position(msg, joint: str) -> float | None:
    """The position of ``joint`` in a JointState (the only one if the message has no names), else None."""
    names = list(msg.name)
    pos = msg.position
    if names:
        try:
            i = names.index(joint)
        except ValueError:
            return None
        return float(pos[i]) if i < len(pos) else None
    return float(pos[0]) if len(pos) == 1 else None


def covariance_diag(sigmas) -> np.ndarray:
    """A 3x3 row-major covariance (9,) with ``sigmas**2`` on the diagonal; NaN sigmas give -1 (unknown)."""
    out = np.zeros(9)
    s = np.asarray(sigmas, dtype=float)
    if s.shape != (3,) or not np.isfinite(s).all():
        out[0] = -1.0
        return out
    out[0], out[4], out[8] = s * s
    return out


UNKNOWN_COVARIANCE = np.array([-1.0, 0, 0, 0, 0, 0, 0, 0, 0])


def fill_vector3(v, values) -> None:
    v.x, v.y, v.z = (float(a) for a in values)
