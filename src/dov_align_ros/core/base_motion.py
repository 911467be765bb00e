"""The base's own motion, tracked by the gyros, and the DOV estimator that refers every sample to the
base's mean attitude (beyond the paper: a base that sways, vibrates or gets bumped).

Frames: ``i_p0`` is the IMU frame p at the first sample of the alignment (inertially fixed), ``i_n0``
the navigation frame n at that moment, ``A = C_{i_p0}^{i_n0}`` the alignment's constant (eq. 4). The
strapdown gives ``M_k = C_p^{i_p0}(t_k)`` (eq. 6) for every sample; with the encoder angle the base
follows as ``Q_k = C_b^{i_p0}(t_k) = M_k Rz(theta_k)^T``. Sway, vibration and bumps are all in ``Q_k``.

**Specific force** (eq. 4 read for the accelerometers). At the pivot the base turns about, the
specific force in n is the constant plumb-line force ``f^n = g [eta, xi, 1] / |.|``; in ``i_p0`` it
turns with the Earth, ``f^{i_p0}(t) = exp(t Omega) y``, ``Omega = [omega^{i_p0} x]``,
``omega^{i_p0} = A^T omega_ie^n``, ``y = A^T f^n``. The accelerometers read, per sample,

    f^p_k = M_k^T exp(t_k Omega) y + nabla^p + Rz(theta_k)^T K_k r + noise,
    K_k = [alpha_k x] + [omega_k x]^2      (lever arm r in b: IMU point minus pivot),

with ``omega_k``, ``alpha_k`` the base's angular rate and acceleration in b (gyros: ``Rz(theta)
omega^p - theta_dot e_z``, differenced for alpha). ``exp(t Omega) = I + a(t) Omega + b(t) Omega^2``
with ``a = sin(w t) / w``, ``b = (1 - cos(w t)) / w^2`` (``w = omega_ie``), so the normal equations
are sums of per-sample matrices weighted by 1, a, b: accumulated as the samples come, with ``Omega``
(i.e. the attitude ``A``) entering only when solved. Since ``exp(t Omega)`` and ``M_k`` are
rotations, ``sum H^T H = n I`` for ``y`` exactly.

**Reference** (../shared/spec/interfaces.md, "Frames and signs"): the chordal L2 mean of the base
attitude ``C_b^n(t_k) = A exp(-t_k Omega) Q_k`` over the data, so ``R = A P`` with
``P = polar(sum exp(-t_k Omega) Q_k)``, and the specific force in the reference base frame is
``f^{b_ref} = P^T y``: ``A`` cancels except through the Earth axis ``omega^{i_p0}``. Gyro errors
(drift, random walk, a wrong Earth axis) rotate ``Q_k`` and the model's frame alike, so to first order
they cancel between ``y`` and ``P`` (the mean is taken over the same samples): no single reference
epoch carries the gyros' random walk into the result. Second-order terms of a large sway (about half
the squared amplitude, 31" at 1 deg) are in ``Q_k`` exactly.

The DOV then follows from ``f^n = C_ref f^{b_ref}`` as in :mod:`.dov_lsq`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .base_reference import BaseReference, MotionFigures
from .earth import OMEGA_IE
from .rotations import skew
from .tapered_sums import TaperedSums, lf_variance_ratio

__all__ = [
    "LEVER_ARM_PRIOR_M", "STILL_RMS_RAD", "STILL_SWAY_RMS_RAD", "STILL_VIBRATION_RMS_RAD", "MovingBaseLsq",
    "MovingLsqSolution",
    "base_model", "earth_terms",
]

LEVER_ARM_PRIOR_M = 10.0
"""Prior 1-sigma of each lever-arm component (m): only keeps the normal matrix regular on a still base."""
MIN_CONDITION = 1e-3
STILL_SWAY_RMS_RAD = math.radians(5.0 / 3600.0)
"""Sway (1-s means about a straight line) below this leaves the base still for the estimators."""
STILL_RMS_RAD = math.radians(60.0 / 3600.0)
"""Zero-mean motion (any band) below this leaves the base still: the still model's error is second order
in it (below 0.01" at 60")."""
STILL_VIBRATION_RMS_RAD = math.radians(2.0 / 3600.0)
"""Angular motion within each second above this (vibration) makes the base moving: the x/y-gyro heading
of a still base averages the gyro rates, whose vibration leaves its net angle over the run in them."""
DEFER_SAMPLES = 50_000
"""Samples whose least-squares terms may wait (about 12 MB): a still base never needs them (its estimates
come from the encoder least squares), so they are formed only when :meth:`MovingBaseLsq.solve` is first
asked for, or once this many wait."""


def earth_terms(t_s: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(a, b) with ``exp(t Omega) = I + a Omega + b Omega^2`` for ``|omega| = omega_ie``."""
    wt = OMEGA_IE * np.asarray(t_s, dtype=float)
    return np.sin(wt) / OMEGA_IE, (1.0 - np.cos(wt)) / OMEGA_IE**2


def _rz_t_apply(c: NDArray[np.float64], s: NDArray[np.float64], v: NDArray[np.float64]
                ) -> NDArray[np.float64]:
    """``Rz(theta)^T v`` per row."""
    return np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]])


def _rz_apply(c: NDArray[np.float64], s: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``Rz(theta) v`` per row."""
    return np.column_stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]])


@dataclass
class MovingLsqSolution:
    f_bref: NDArray[np.float64]  # (3,) specific force in the reference (mean) base frame, m/s^2
    cov_f: NDArray[np.float64]  # (3, 3) its covariance
    nabla_xy: NDArray[np.float64]  # (2,) x/y accelerometer bias in p, m/s^2
    lever_arm_m: NDArray[np.float64]  # (3,) IMU point minus pivot, in b
    lever_arm_sigma_m: NDArray[np.float64]  # (3,)
    n_samples: int
    chi2_dof: float  # residuals against the configured per-sample noise, per degree of freedom
    P: NDArray[np.float64]  # (3, 3) C_{b_ref}^{i_p0} up to A: the mean base attitude in i_p0
    lf_ratio: float = math.nan  # the residuals' low-frequency variance over the white noise (tapered_sums)


_ROWS = 89
_M, _MF, _F, _FF, _QK, _RK, _KK, _KRF, _ONE = (slice(0, 27), slice(27, 36), slice(36, 39), slice(39, 40),
                                               slice(40, 67), slice(67, 76), slice(76, 85), slice(85, 88),
                                               slice(88, 89))
_BATCH_COLS = np.r_[0:27, 36:39, 67:76]  # M [1, a, b], f, Rz^T K: the residuals' batch means
_Block = dict[str, np.ndarray]
"""Per-sample arrays by name (t, f, c, s, M, Q, w, w3: float; g: the summing groups, integers)."""


class MovingBaseLsq:
    """Normal equations of the model in the module docstring, from per-sample terms (ends tapered and
    batch sums kept, :mod:`.tapered_sums`).

    Feed consecutive samples with :meth:`add` (any block split gives the same sums up to rounding);
    :meth:`solve` with the Earth axis in ``i_p0``. The angular acceleration of a sample is the central
    difference of its neighbours' rates, so each sample's terms wait for the next one (the last sample,
    whose end weight is zero anyway, never enters). The terms are formed lazily, block by block as the
    samples came (:data:`DEFER_SAMPLES`): the same sums, to the bit, whenever that happens.
    """

    def __init__(self) -> None:
        self._sums = TaperedSums(_ROWS, _BATCH_COLS)
        self._deferred: list[_Block] = []  # blocks whose terms are not formed yet, in order
        self._deferred_n = 0
        self.reference_sums = BaseReference()
        self._prev: tuple[float, float] | None = None  # t, theta of the last sample (encoder rate)
        self._hold: _Block | None = None  # the last sample, its terms waiting for the next one's rate
        self._w_before: tuple[float, NDArray[np.float64]] | None = None  # t, omega^b of the sample before it

    def add(self, t_s: NDArray[np.float64], omega_p: NDArray[np.float64], f_p: NDArray[np.float64],
            theta: NDArray[np.float64], M: NDArray[np.float64], groups: np.ndarray
            ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Samples: times since the first (s), rates and specific force in p, encoder angle,
        ``M = C_p^{i_p0}`` (N, 3, 3), the filter step of each (the summing groups, :mod:`.tapered_sums`).
        Returns the base attitudes ``Q = C_b^{i_p0}`` (N, 3, 3), the base's angular rates in b (N, 3)
        and the encoder rates (N,)."""
        n = len(t_s)
        if not n:
            return np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0)
        t_prev = np.concatenate([[t_s[0] if self._prev is None else self._prev[0]], t_s[:-1]])
        th_prev = np.concatenate([[theta[0] if self._prev is None else self._prev[1]], theta[:-1]])
        dt = t_s - t_prev
        theta_dot = np.where(dt > 0, (theta - th_prev) / np.where(dt > 0, dt, 1.0), 0.0)  # encoder rate
        self._prev = (float(t_s[-1]), float(theta[-1]))
        c, s = np.cos(theta), np.sin(theta)
        Q = M.copy()  # Q = M Rz^T: columns 0, 1 mix
        Q[:, :, 0] = M[:, :, 0] * c[:, None] - M[:, :, 1] * s[:, None]
        Q[:, :, 1] = M[:, :, 0] * s[:, None] + M[:, :, 1] * c[:, None]
        omega_b = _rz_apply(c, s, omega_p)
        omega_b[:, 2] -= theta_dot
        a, b = earth_terms(t_s)
        w3 = np.column_stack([np.ones(n), a, b])
        self.reference_sums.add(t_s, Q, w3, theta_dot, np.column_stack([c, s]))
        self._deferred.append(dict(t=t_s, f=np.array(f_p, dtype=float), c=c, s=s, M=M, Q=Q, w=omega_b, w3=w3,
                                   g=np.array(groups)))  # (the caller's arrays copied: they may be reused)
        self._deferred_n += n
        if self._deferred_n > DEFER_SAMPLES:
            self._form_terms()
        return Q, omega_b, theta_dot

    @property
    def sums(self) -> TaperedSums:
        """The normal equations' tapered sums of every sample so far but the last."""
        self._form_terms()
        return self._sums

    def _form_terms(self) -> None:
        blocks, self._deferred, self._deferred_n = self._deferred, [], 0
        for blk in blocks:
            self._add_terms(blk)

    def _add_terms(self, new: _Block) -> None:
        """Terms of the held sample and of all new ones but the last (held in turn)."""
        blk = new if self._hold is None else {k: np.concatenate([self._hold[k], v]) for k, v in new.items()}
        t, w = blk["t"], blk["w"]
        m = len(t)
        t_lo = np.concatenate([[t[0] if self._w_before is None else self._w_before[0]], t[:-1]])
        w_lo = np.vstack([(w[:1] if self._w_before is None else self._w_before[1][None]), w[:-1]])
        t_hi, w_hi = np.concatenate([t[1:], [t[-1]]]), np.vstack([w[1:], w[-1:]])
        span = t_hi - t_lo
        alpha = np.where(span[:, None] > 0, (w_hi - w_lo) / np.where(span > 0, span, 1.0)[:, None], 0.0)
        k = m - 1  # the last waits for its successor
        self._hold = {key: v[k:] for key, v in blk.items()}
        self._w_before = (float(t[k - 1]), w[k - 1].copy()) if k >= 1 else self._w_before
        if k:
            self._sums.add(t[:k], _rows({key: v[:k] for key, v in blk.items()}, alpha[:k]), blk["g"][:k])

    def _expand(self, S: NDArray[np.float64], Om: NDArray[np.float64]) -> NDArray[np.float64]:
        """``sum exp(t Omega)^T X`` from the [1, a, b] sums (3, ...): ``S0 - Om S1 + Om^2 S2``."""
        out: NDArray[np.float64] = S[0] - Om @ S[1] + Om @ Om @ S[2]
        return out

    def solve(self, omega_ip0: NDArray[np.float64], sample_sigma_mps2: float, offset_s: float = 0.0
              ) -> MovingLsqSolution | None:
        """The estimate with the Earth axis ``omega^{i_p0} = A^T omega_ie^n`` (rad/s), or None while the
        motion does not separate the biases from the force."""
        T = self.sums.total()
        S_M = T[_M].reshape(3, 3, 3)
        n = float(T[_ONE][0])  # sum of the weights
        if n < 10 or not sample_sigma_mps2 > 0.0:
            return None
        Om = skew(np.asarray(omega_ip0, dtype=float))
        N = np.zeros((8, 8))
        rhs = np.zeros(8)
        N[:3, :3] = n * np.eye(3)
        N[:3, 3:5] = self._expand(S_M, Om)[:, :2]
        N[:3, 5:8] = self._expand(T[_QK].reshape(3, 3, 3), Om)
        N[3:5, 3:5] = n * np.eye(2)
        N[3:5, 5:8] = T[_RK].reshape(3, 3)[:2, :]
        N[5:8, 5:8] = T[_KK].reshape(3, 3)
        N = np.triu(N) + np.triu(N, 1).T
        rhs[:3] = self._expand(T[_MF].reshape(3, 3), Om)
        rhs[3:5] = T[_F][:2]
        rhs[5:8] = T[_KRF]
        prior = (sample_sigma_mps2 / LEVER_ARM_PRIOR_M) ** 2
        Np = N.copy()
        Np[5:8, 5:8] += prior * np.eye(3)
        if np.linalg.eigvalsh(Np[:5, :5])[0] < MIN_CONDITION * n:
            return None
        Ninv = np.linalg.inv(Np)
        x = Ninv @ rhs
        rss = max(0.0, float(T[_FF][0]) - 2.0 * float(x @ rhs) + float(x @ N @ x))
        chi2_dof = rss / sample_sigma_mps2**2 / max(1.0, 3.0 * n - 8.0)
        P = self.reference_sums.reference(omega_ip0, offset_s)
        if P is None:  # not reached: the reference holds the samples the sums came from
            raise RuntimeError("MovingBaseLsq: no reference attitude for the samples")
        cov_y = sample_sigma_mps2**2 * Ninv[:3, :3]
        return MovingLsqSolution(
            f_bref=P.T @ x[:3], cov_f=P.T @ cov_y @ P, nabla_xy=x[3:5].copy(), lever_arm_m=x[5:8].copy(),
            lever_arm_sigma_m=sample_sigma_mps2 * np.sqrt(np.diag(Ninv)[5:8]), n_samples=int(round(n)),
            chi2_dof=chi2_dof, P=P, lf_ratio=self._lf_ratio(x, Om, sample_sigma_mps2))

    def _lf_ratio(self, x: NDArray[np.float64], Om: NDArray[np.float64], sigma: float) -> float:
        """:func:`~.tapered_sums.lf_variance_ratio` of the residuals in p."""
        B, sw, sw2 = self.sums.batches()
        if not len(sw):
            return math.nan
        SM = B[:, 0:27].reshape(-1, 3, 3, 3)  # (B, [1 a b], 3, 3) Hann-weighted sums of M
        SMt_E = (np.swapaxes(SM[:, 0], 1, 2) + np.swapaxes(SM[:, 1], 1, 2) @ Om
                 + np.swapaxes(SM[:, 2], 1, 2) @ Om @ Om)  # sum w M^T exp(t Omega)
        nab = np.array([x[3], x[4], 0.0])
        resid = (B[:, 27:30] - SMt_E @ x[:3] - sw[:, None] * nab - B[:, 30:39].reshape(-1, 3, 3) @ x[5:8])
        return lf_variance_ratio(resid / sw[:, None], sw, sw2, sigma)


def _matmul3(A: NDArray[np.float64], B: NDArray[np.float64]) -> NDArray[np.float64]:
    """``A B`` per sample, the samples last (3, 3, N): bit for bit ``np.einsum("kij,kjl->kil")`` on
    (N, 3, 3) (the products added in the order of the inner index to a zero, so no -0), with the samples
    as the inner loop."""
    out: NDArray[np.float64] = (A[:, 0, None] * B[None, 0] + A[:, 1, None] * B[None, 1]
                                + A[:, 2, None] * B[None, 2])
    out += 0.0
    return out


def _rows(d: _Block, alpha: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-sample terms (N, 89) of the normal equations (layout of the module's slices), bit for bit the
    per-sample einsums'. Formed with the samples last (each component a contiguous row over the samples:
    numpy's fast loops) and returned as its transpose (Fortran order; :class:`.TaperedSums` sums a column
    the same whatever the layout)."""
    M, Q, f, w3, c, s = d["M"], d["Q"], d["f"], d["w3"], d["c"], d["s"]
    n = len(f)
    wT, aT, w3T, fT = (np.ascontiguousarray(x.T) for x in (d["w"], alpha, w3, f))
    MT = np.ascontiguousarray(M.reshape(n, 9).T)
    QT = np.ascontiguousarray(Q.reshape(n, 9).T).reshape(3, 3, n)
    W = np.zeros((3, 3, n))  # [omega x]
    W[0, 1], W[0, 2], W[1, 2] = -wT[2], wT[1], -wT[0]
    W[1, 0], W[2, 0], W[2, 1] = wT[2], -wT[1], wT[0]
    K = _matmul3(W, W)
    K[0, 1] -= aT[2]
    K[0, 2] += aT[1]
    K[1, 2] -= aT[0]
    K[1, 0] += aT[2]
    K[2, 0] -= aT[1]
    K[2, 1] += aT[0]
    out = np.empty((_ROWS, n))
    RtK = out[_RK].reshape(3, 3, n)  # Rz^T K: rows 0, 1 mix
    RtK[0] = c * K[0] + s * K[1]
    RtK[1] = -s * K[0] + c * K[1]
    RtK[2] = K[2]
    np.multiply(w3T[:, None, :], MT[None], out=out[_M].reshape(3, 9, n))
    Mf = np.ascontiguousarray(np.einsum("kij,kj->ki", M, f).T)
    np.multiply(w3T[:, None, :], Mf[None], out=out[_MF].reshape(3, 3, n))
    out[_F] = fT
    out[_FF] = np.einsum("ki,ki->k", f, f)
    np.multiply(w3T[:, None, :], _matmul3(QT, K).reshape(1, 9, n), out=out[_QK].reshape(3, 9, n))
    out[_KK] = _matmul3(K.transpose(1, 0, 2), K).reshape(9, n)
    Rf0, Rf1 = c * fT[0] - s * fT[1], s * fT[0] + c * fT[1]  # Rz f
    out[_KRF] = K[0] * Rf0 + K[1] * Rf1 + K[2] * fT[2] + 0.0  # sum_j K_ji (Rz f)_j, as the einsum
    out[_ONE] = 1.0
    rows: NDArray[np.float64] = out.T
    return rows


def base_model(fig: MotionFigures) -> str:
    """``still`` (the base never moved beyond :data:`STILL_SWAY_RMS_RAD` / :data:`STILL_RMS_RAD` and no
    bump: the encoder least squares of :mod:`.dov_lsq` and the x/y-gyro heading apply, bit for bit as on
    a static base) or ``moving`` (the base's motion is tracked: :class:`MovingBaseLsq`, the Kalman
    filter's mean attitude). ``fig``: :class:`~.base_reference.MotionFigures`."""
    if (fig.bumps or fig.sway_rms_rad > STILL_SWAY_RMS_RAD or fig.rms_rad > STILL_RMS_RAD
            or fig.vibration_rms_rad > STILL_VIBRATION_RMS_RAD):
        return "moving"
    return "still"


def rotation_angle(C: NDArray[np.float64]) -> float:
    """Angle (rad) of a rotation matrix."""
    return math.acos(max(-1.0, min(1.0, 0.5 * (float(np.trace(C)) - 1.0))))
