"""Message <-> number conversions for the alignment node (no rclpy import: usable by tests and tools).

Stamps cross every seam as int nanoseconds (``core.units.stamp_ns``). Quaternions are ROS order
(x, y, z, w) rotating child-frame vectors into ENU.
"""

from __future__ import annotations

import numpy as np

from ..core.result import covariance_diag  # noqa: F401 - re-exported for the node
from ..core.rotations import quat_times_rz  # noqa: F401 - re-exported for the node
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


UNKNOWN_COVARIANCE = np.array([-1.0, 0, 0, 0, 0, 0, 0, 0, 0])


def fill_vector3(v, values) -> None:
    v.x, v.y, v.z = (float(a) for a in values)
