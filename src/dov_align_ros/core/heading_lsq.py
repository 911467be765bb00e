"""Near-limit heading (beyond the paper): the Earth rate in the base frame by least squares over the
encoder angle, the gyro twin of :mod:`.dov_lsq`.

On a static base the x/y gyros read, in the IMU frame p (``C_p^b = Rz(theta)``, theta from the encoder)::

    omega^p_x =  c w^b_x + s w^b_y + eps_x + m_x omega^p_z + noise
    omega^p_y = -s w^b_x + c w^b_y + eps_y + m_y omega^p_z + noise       (c, s = cos, sin theta)

``w^b`` is the Earth rate in the base frame, ``eps`` the x/y gyro biases and ``m`` the share of the table
rate that the x/y gyro axes see (non-orthogonality to z, the IMU tilted on the table): a constant rate
makes it a bias, rate changes (start, stop, flips) separate it, and a prior (:data:`M_PRIOR_RAD`) keeps
it defined when they do not. A turntable that covers the circle separates ``w^b_xy`` from ``eps``.

The z gyro is not used: its bias is not modulated by rotation about z, and on a base tilted by ``tau``
its horizontal part ``eps_z sin(tau)`` is the heading leak of the Kalman filter
(``eps_z sin(tau) / (omega_ie cos L)``); the x/y gyros alone carry no such term.

With the level known (the computed frame, levelled on the plumb line), the heading is the rotation about
the vertical that makes ``C_n^b omega_ie^n`` match ``w^b_xy`` (Gauss-Newton, 1-sigma from the normal
matrix): to first order ``sigma_psi = sigma(w^b) / (omega_ie cos L)``, i.e. the gyrocompass limit
``ARW / (omega_ie cos L sqrt(T))`` over every sample of the alignment. The frame is the plumb line's
and the Earth rate the geodetic one, so a DOV leaves a heading term: eq. 60's ``eta tan L`` on a level
base, another mix of eta and xi on a tilted one
(:func:`~dov_align_ros.core.theory.lsq_heading_misalignment_from_dov`).

An encoder offset ``d`` (encoder late by ``d``) is compensated at solve time to first order,
``theta -> theta + d omega^p_z``, from derivative sums kept beside the normal equations.
Sums of :meth:`GyroLsq.terms` over any grouping of samples give the same normal equations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .rotations import rot_z

__all__ = ["M_PRIOR_RAD", "MIN_CONDITION", "GyroLsq", "GyroLsqSolution", "heading_correction"]

M_PRIOR_RAD = 1.0e-3
"""Prior 1-sigma of the x/y gyro axes' share of the table rate (200": far beyond any real mounting)."""
MIN_CONDITION = 1e-3
N_TERMS = 18


@dataclass
class GyroLsqSolution:
    w_b_xy: np.ndarray  # (2,) Earth rate, base frame x/y, rad/s
    cov_xy: np.ndarray  # (2, 2) its covariance, (rad/s)^2
    eps_xy: np.ndarray  # (2,) x/y gyro bias, p frame, rad/s
    m_xy: np.ndarray  # (2,) table-rate share of the x/y gyros, rad
    n_samples: int
    chi2_dof: float  # residuals against the sample sigma, per degree of freedom (1 expected)


class GyroLsq:
    """Normal equations of the model in the module docstring, accumulated from summed per-sample terms."""

    def __init__(self) -> None:
        self.sums = np.zeros(N_TERMS)

    @staticmethod
    def terms(theta: np.ndarray, omega_p: np.ndarray) -> np.ndarray:
        """Per-sample terms (N, 18): ``[1, c, s, c wz, s wz, wz, wz^2, c wx - s wy, s wx + c wy, wx, wy,
        wz wx, wz wy, wx^2 + wy^2]`` then the encoder-offset derivatives ``[s wz^2, c wz^2,
        wz (-s wx - c wy), wz (c wx - s wy)]``."""
        c, s = np.cos(theta), np.sin(theta)
        wx, wy, wz = omega_p[:, 0], omega_p[:, 1], omega_p[:, 2]
        wz2 = wz * wz
        return np.column_stack([
            np.ones_like(c), c, s, c * wz, s * wz, wz, wz2, c * wx - s * wy, s * wx + c * wy, wx, wy,
            wz * wx, wz * wy, wx * wx + wy * wy, s * wz2, c * wz2, wz * (-s * wx - c * wy),
            wz * (c * wx - s * wy),
        ])

    def add_sums(self, sums: np.ndarray) -> None:
        self.sums = self.sums + np.asarray(sums, dtype=float)

    def add(self, theta: np.ndarray, omega_p: np.ndarray) -> None:
        """Accumulate samples: encoder angles (N,) rad and angular rate (N, 3) in p."""
        self.add_sums(self.terms(theta, omega_p).sum(axis=0))

    @property
    def n(self) -> int:
        return int(round(self.sums[0]))

    def normal_equations(self, offset_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(N, b) of the unknowns ``[w_bx, w_by, eps_x, eps_y, m_x, m_y]`` (unit sample weight), with the
        encoder ``offset_s`` late compensated to first order."""
        (n, sc, ss, scw, ssw, sw, sw2, b0, b1, bx, by, bzx, bzy, _, ssw2, scw2, d0, d1) = self.sums
        d = offset_s
        C, S = sc - d * ssw, ss + d * scw
        CW, SW = scw - d * ssw2, ssw + d * scw2
        N = np.array([
            [n, 0.0, C, -S, CW, -SW],
            [0.0, n, S, C, SW, CW],
            [C, S, n, 0.0, sw, 0.0],
            [-S, C, 0.0, n, 0.0, sw],
            [CW, SW, sw, 0.0, sw2, 0.0],
            [-SW, CW, 0.0, sw, 0.0, sw2],
        ])
        b = np.array([b0 + d * d0, b1 + d * d1, bx, by, bzx, bzy])
        return N, b

    def solve(self, sample_sigma_rps: float, offset_s: float = 0.0) -> GyroLsqSolution | None:
        """The estimate, or None while the angles do not separate the Earth rate from the biases."""
        n = self.n
        if n < 10 or not sample_sigma_rps > 0.0:
            return None
        N, b = self.normal_equations(offset_s)
        if np.linalg.eigvalsh(N[:4, :4])[0] < MIN_CONDITION * n:
            return None
        prior = (sample_sigma_rps / M_PRIOR_RAD) ** 2
        Np = N.copy()
        Np[4, 4] += prior
        Np[5, 5] += prior
        Ninv = np.linalg.inv(Np)
        u = Ninv @ b
        rss = max(0.0, float(self.sums[13]) - 2.0 * float(u @ b) + float(u @ N @ u))
        chi2_dof = rss / sample_sigma_rps**2 / max(1, 2 * n - 6)
        return GyroLsqSolution(u[:2].copy(), sample_sigma_rps**2 * Ninv[:2, :2], u[2:4].copy(),
                               u[4:6].copy(), n, chi2_dof)


def heading_correction(sol: GyroLsqSolution, C_b_n: np.ndarray, omega_ie_n: np.ndarray,
                       iterations: int = 6) -> tuple[float, float]:
    """(delta, sigma) in rad: the rotation about the vertical, ``C_b^n <- Rz(delta) C_b^n``, that makes
    ``C_n^b omega_ie^n`` match the measured ``w^b_xy``, and its 1-sigma. ``C_b_n`` gives the level
    (and the starting heading: within a few degrees converges in a few iterations)."""
    W = np.linalg.inv(sol.cov_xy)
    delta, info = 0.0, 0.0
    gen = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # d Rz(a) / da at a = 0
    for _ in range(iterations):
        R = rot_z(delta)
        pred = (R @ C_b_n).T @ omega_ie_n
        J = ((gen @ R @ C_b_n).T @ omega_ie_n)[:2]
        r = sol.w_b_xy - pred[:2]
        info = float(J @ W @ J)
        if not info > 0.0:
            return 0.0, float("inf")
        step = float(J @ W @ r) / info
        delta += step
        if abs(step) < 1e-12:
            break
    return delta, float(1.0 / np.sqrt(info))
