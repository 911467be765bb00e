"""Near-limit DOV estimator: the base-frame specific force by least squares over the encoder angle.

Beyond the paper. On a static base the accelerometers read, in the IMU frame p,
``f^p_k = C_b^p(theta_k) f^b + nabla^p + noise`` with ``C_p^b = Rz(theta)`` from the encoder. The
horizontal part has four constant unknowns, ``[f^b_x, f^b_y, nabla_x, nabla_y]``, which a turntable
that covers the circle (continuous rotation, or the two opposite positions of a dual-position run)
separates; a static run cannot (the normal matrix is singular and the estimator says so).
``f^b_z`` and ``nabla_z`` are inseparable (rotation about z does not modulate them); their sum is used,
which is the ``nabla_z sin(tilt) / g`` leak of pitfall 3 that no estimator here removes.

With the reference attitude, ``f^n = C_b^n f^b`` and, per the spec's sign convention
``f^n = g [eta, xi, 1] / |.|``: ``eta = f^n_E / f^n_U``, ``xi = f^n_N / f^n_U``.
The samples are equally weighted (white VRW noise, per-sample variance ``VRW^2 / dt_nominal``), so
this is the minimum-variance unbiased estimate from the accelerometers: about
``VRW / (g sqrt(T))`` per component (0.12" for Table 1 over 300 s, pitfall 6), below the Kalman
filter's tilt floor ``sqrt(ARW VRW / g)`` because gyro noise never enters.
Normal equations are accumulated per block, so memory is constant and the node can stream.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .tapered_sums import lf_variance_ratio

__all__ = [
    "BATCH_COLS", "MIN_CONDITION", "dov_and_covariance", "dov_from_base_force", "EncoderLsq", "LsqSolution",
    "lf_ratio", "systematic_dov_covariance", "systematic_dov_sigma",
]

MIN_CONDITION = 1e-3


@dataclass
class LsqSolution:
    f_b: np.ndarray  # (3,) m/s^2, base frame
    cov_xy: np.ndarray  # (2, 2) covariance of f^b_x, f^b_y, (m/s^2)^2
    nabla_xy: np.ndarray  # (2,) horizontal accelerometer bias, p frame, m/s^2
    n_samples: int
    chi2_dof: float  # horizontal residuals against the sample sigma, per degree of freedom (1 expected)
    u: np.ndarray | None = None  # the solution [f_x, f_y, nabla_x, nabla_y]


class EncoderLsq:
    def __init__(self) -> None:
        self.N = np.zeros((4, 4))
        self.b = np.zeros(4)
        self.sum_fz = 0.0
        self.sum_fxy2 = 0.0
        self.n = 0.0  # sum of the sample weights

    @staticmethod
    def terms(theta: np.ndarray, f_p: np.ndarray) -> np.ndarray:
        """Per-sample terms of the normal equations, (N, 9): ``[1, cos, sin, c fx - s fy, s fx + c fy,
        fx, fy, fz, fx^2 + fy^2]`` (the last for the residuals); sums of rows (any grouping) feed
        :meth:`add_sums`."""
        c, s = np.cos(theta), np.sin(theta)
        fx, fy = f_p[:, 0], f_p[:, 1]
        return np.column_stack([np.ones_like(c), c, s, c * fx - s * fy, s * fx + c * fy, fx, fy, f_p[:, 2],
                                fx * fx + fy * fy])

    def add_sums(self, sums: np.ndarray) -> None:
        """Accumulate summed :meth:`terms` of some samples."""
        n, sc, ss, b0, b1, b2, b3, fz, fxy2 = (float(v) for v in sums)
        self.N += np.array([
            [n, 0.0, sc, -ss],
            [0.0, n, ss, sc],
            [sc, ss, n, 0.0],
            [-ss, sc, 0.0, n],
        ])
        self.b += np.array([b0, b1, b2, b3])
        self.sum_fz += fz
        self.sum_fxy2 += fxy2
        self.n += n

    @classmethod
    def from_sums(cls, sums: np.ndarray) -> EncoderLsq:
        """The normal equations of summed :meth:`terms` (e.g. tapered, :mod:`.tapered_sums`)."""
        out = cls()
        out.add_sums(sums)
        return out

    def add(self, theta: np.ndarray, f_p: np.ndarray) -> None:
        """Accumulate samples: encoder angles (N,) rad and specific force (N, 3) in p."""
        self.add_sums(self.terms(theta, f_p).sum(axis=0))

    def solve(self, sample_sigma_mps2: float) -> LsqSolution | None:
        """The estimate, or None while the angles do not separate bias from force."""
        if self.n < 10:
            return None
        eig = np.linalg.eigvalsh(self.N)
        if eig[0] < MIN_CONDITION * self.n:
            return None
        Ninv = np.linalg.inv(self.N)
        u = Ninv @ self.b
        f_b = np.array([u[0], u[1], self.sum_fz / self.n])
        # Residual sum of squares of the horizontal model: sum |f_xy|^2 - 2 u.b + u^T N u.
        rss = max(0.0, self.sum_fxy2 - 2.0 * float(u @ self.b) + float(u @ self.N @ u))
        chi2_dof = rss / sample_sigma_mps2**2 / max(1.0, 2.0 * self.n - 4.0)
        return LsqSolution(f_b, sample_sigma_mps2**2 * Ninv[:2, :2], u[2:4].copy(), int(round(self.n)),
                           chi2_dof, u.copy())


BATCH_COLS = [0, 1, 2, 3, 4]
"""Columns of :meth:`EncoderLsq.terms` summed per batch for the residuals' batch means."""


def lf_ratio(batches: tuple[np.ndarray, np.ndarray, np.ndarray], sol: LsqSolution, sample_sigma_mps2: float
             ) -> float:
    """:func:`~.tapered_sums.lf_variance_ratio` of the horizontal residuals in b,
    ``Rz(theta) (f^p - nabla) - f^b``, from the batch sums of :data:`BATCH_COLS`."""
    B, sw, sw2 = batches
    if not len(sw) or sol.u is None:
        return float("nan")
    fx, fy, nx, ny = sol.u
    resid = np.column_stack([B[:, 3] - (B[:, 1] * nx - B[:, 2] * ny) - sw * fx,
                             B[:, 4] - (B[:, 2] * nx + B[:, 1] * ny) - sw * fy])
    return lf_variance_ratio(resid / sw[:, None], sw, sw2, sample_sigma_mps2)


def dov_from_base_force(f_b: np.ndarray, cov_xy: np.ndarray, C_b_n: np.ndarray
                        ) -> tuple[float, float, float, float]:
    """(eta, xi, sigma_eta, sigma_xi) in rad from the base-frame specific force and ``C_b^n``;
    ``cov_xy`` is the covariance of ``f^b_x, f^b_y`` (2, 2) or of all of ``f^b`` (3, 3)."""
    eta, xi, cov = dov_and_covariance(f_b, cov_xy, C_b_n)
    return eta, xi, float(np.sqrt(cov[0, 0])), float(np.sqrt(cov[1, 1]))


def dov_and_covariance(f_b: np.ndarray, cov_xy: np.ndarray, C_b_n: np.ndarray
                       ) -> tuple[float, float, np.ndarray]:
    """(eta, xi, 2x2 covariance of (eta, xi)) in rad and rad^2 from the base-frame specific force, its
    covariance (of ``f^b_x, f^b_y`` or of all of ``f^b``) and ``C_b^n``: first-order propagation through
    ``eta = f^n_E / f^n_U``, ``xi = f^n_N / f^n_U``."""
    f_n = C_b_n @ f_b
    eta = f_n[0] / f_n[2]
    xi = f_n[1] / f_n[2]
    m = np.shape(cov_xy)[0]
    # d(eta, xi)/d(f^b_x, f^b_y[, f^b_z])
    J = np.vstack([
        (C_b_n[0, :m] - eta * C_b_n[2, :m]) / f_n[2],
        (C_b_n[1, :m] - xi * C_b_n[2, :m]) / f_n[2],
    ])
    return float(eta), float(xi), J @ cov_xy @ J.T


def systematic_dov_sigma(C_b_n: np.ndarray, g: float, scale_diff_sigma: float, z_rotation_sigma_rad: float
                         ) -> tuple[float, float]:
    """(sigma_eta, sigma_xi) in rad of the accelerometer errors no rotation about z separates from the DOV.

    A horizontal-minus-vertical scale difference ``k = (s_x + s_y) / 2 - s_z`` scales the base-frame
    horizontal specific force (``g sin(tilt)``): ``d f^b_xy = k f^b_xy``; a turn ``alpha`` of the
    accelerometer triad about z against the encoder zero turns it: ``d f^b_xy = alpha [-f_y, f_x]``. On a
    level base both vanish. Both estimators see the same error (the same accelerometers level both).
    """
    cov = systematic_dov_covariance(C_b_n, g, scale_diff_sigma, z_rotation_sigma_rad)
    return float(np.sqrt(cov[0, 0])), float(np.sqrt(cov[1, 1]))


def systematic_dov_covariance(C_b_n: np.ndarray, g: float, scale_diff_sigma: float,
                              z_rotation_sigma_rad: float) -> np.ndarray:
    """The 2x2 covariance of (eta, xi), rad^2, behind :func:`systematic_dov_sigma`."""
    f_b = np.asarray(C_b_n, dtype=float).T @ np.array([0.0, 0.0, g])
    u = f_b[:2]
    v = np.array([-u[1], u[0]])
    cov_xy = scale_diff_sigma**2 * np.outer(u, u) + z_rotation_sigma_rad**2 * np.outer(v, v)
    return dov_and_covariance(f_b, cov_xy, C_b_n)[2]
