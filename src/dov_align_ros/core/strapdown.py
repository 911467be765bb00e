"""Body attitude in the inertial frame, ``C_p^{i_p0}(t)`` (paper eq. 6), from instantaneous rates.

``sensor_msgs/Imu`` carries instantaneous angular rates, not increments. Over one sample interval the
rotation vector is taken from the trapezoid of the two bounding rates plus the coning term,
``alpha = (w_0 + w_1) dt / 2 + (w_0 x w_1) dt^2 / 12``, exact to third order for a linearly varying
rate (pitfall 1: the rectangle rule leaves ~213" of heading after 5 min at 12 deg/s).
The attitude at ``t_k`` is paired with the specific force at ``t_k`` (pitfall 2).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "chain_quaternions", "cross_rows", "InertialAttitude", "quat_to_dcm_many", "rotation_increments",
    "rotvec_to_quat_many",
]


def rotation_increments(w_prev: NDArray[np.float64], w: NDArray[np.float64],
                        dt: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation vectors of consecutive sample intervals.

    ``w_prev`` (N, 3) and ``w`` (N, 3) are the rates at the start and end of each interval (rad/s),
    ``dt`` (N,) the interval lengths (s). Returns (N, 3) rad.
    """
    d = dt[:, None]
    return 0.5 * (w_prev + w) * d + cross_rows(w_prev, w) * (d * d / 12.0)


def cross_rows(a: np.ndarray, b: np.ndarray) -> NDArray[np.float64]:
    """Row-wise cross product of (N, 3) arrays (``np.cross`` is several times slower on short arrays)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def rotvec_to_quat_many(alpha: np.ndarray) -> NDArray[np.float64]:
    """Quaternions (x, y, z, w) of rotation vectors (N, 3)."""
    a = np.linalg.norm(alpha, axis=1)
    half_sinc = 0.5 * np.sinc(a / (2.0 * np.pi))  # sin(a/2)/a, smooth at 0
    out = np.empty((len(alpha), 4))
    out[:, :3] = alpha * half_sinc[:, None]
    out[:, 3] = np.cos(0.5 * a)
    return out


def chain_quaternions(q0: tuple[float, float, float, float], dq: np.ndarray) -> NDArray[np.float64]:
    """``q_k = q_{k-1} * dq_k`` (Hamilton product, x-y-z-w), starting after ``q0``; returns (N, 4).

    A plain-float loop (the chain is sequential). Each product is renormalised, so rounding never
    depends on how the samples were grouped into blocks (node and replay agree to the last bit).
    """
    x0, y0, z0, w0 = q0
    xs: list[float] = []
    ys: list[float] = []
    zs: list[float] = []
    ws: list[float] = []
    put_x, put_y, put_z, put_w = xs.append, ys.append, zs.append, ws.append
    sqrt = math.sqrt
    for x1, y1, z1, w1 in zip(*np.asarray(dq, dtype=float).reshape(-1, 4).T.tolist()):
        x = w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1
        y = w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1
        z = w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1
        w0 = w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1
        r = 1.0 / sqrt(x * x + y * y + z * z + w0 * w0)
        x0 = x * r
        y0 = y * r
        z0 = z * r
        w0 = w0 * r
        put_x(x0)
        put_y(y0)
        put_z(z0)
        put_w(w0)
    out: NDArray[np.float64] = np.array([xs, ys, zs, ws], dtype=float).reshape(4, len(dq)).T
    return out


def quat_to_dcm_many(q: np.ndarray) -> NDArray[np.float64]:
    """Rotation matrices (N, 3, 3) of unit quaternions (N, 4) in x-y-z-w order."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    C = np.empty((len(q), 3, 3))
    C[:, 0, 0] = 1 - 2 * (y * y + z * z)
    C[:, 0, 1] = 2 * (x * y - z * w)
    C[:, 0, 2] = 2 * (x * z + y * w)
    C[:, 1, 0] = 2 * (x * y + z * w)
    C[:, 1, 1] = 1 - 2 * (x * x + z * z)
    C[:, 1, 2] = 2 * (y * z - x * w)
    C[:, 2, 0] = 2 * (x * z - y * w)
    C[:, 2, 1] = 2 * (y * z + x * w)
    C[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return C


class InertialAttitude:
    """Propagates ``C_p^{i_p0}`` sample by sample (paper eq. 6), in blocks.

    ``C_p^{i_p0}(t_0) = I`` at the first sample. Each call to :meth:`propagate` takes the next samples
    and returns their attitudes (N, 3, 3); the last rate and quaternion are kept for the next block.
    """

    def __init__(self, w0: np.ndarray):
        self.q = (0.0, 0.0, 0.0, 1.0)
        self.w_last = np.asarray(w0, dtype=float).copy()

    def propagate(self, w: np.ndarray, dt: np.ndarray) -> NDArray[np.float64]:
        w_prev = np.vstack([self.w_last[None], w[:-1]])
        alpha = rotation_increments(w_prev, w, dt)
        q = chain_quaternions(self.q, rotvec_to_quat_many(alpha))
        self.q = tuple(q[-1].tolist())
        self.w_last = w[-1].copy()
        return quat_to_dcm_many(q)
