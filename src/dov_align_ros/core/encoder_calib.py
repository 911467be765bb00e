"""Encoder time offset, z-gyro scale factor and z drift from the gyro/encoder pair (beyond the paper).

The turntable axis is the z axis of both b and p, so the z gyro reads, exactly,
``omega_z = (1 + s) theta_dot + c + noise`` with ``c = eps_z + omega_ie^n . u`` (``u`` the table axis
in n): the Earth rate along the axis plus the z drift, constant on a static base. An encoder stamped
``d`` late reports ``theta_enc(t) = theta(t - d) ~ theta(t) - d theta_dot(t)``. The integrated gyro
``A(t)`` minus the encoder angle is therefore

    r(t) = A(t) - theta_enc(t) = s theta(t) + d theta_dot(t) + c t + const,

and, between consecutive filter-step ends ``j-1, j``, the increments obey the linear model
``dr_j = s dtheta_j + d dtheta_dot_j + c dt_j + e_j`` with white ``e_j`` (gyro ARW over the step;
encoder noise adds a small MA(1) part). The table rate ``theta_dot`` is taken from the z gyro sample.
``d`` is observable only where the rate changes (start, stop, dual-position flips), ``s`` only where
two different rates (rest and rotation) are seen, ``c`` always; each parameter has a broad prior so
the normal matrix is never singular, and a parameter whose posterior 1-sigma is not much below its
prior is reported as not observable (and not compensated).

Compensation (see :class:`~dov_align_ros.core.pipeline.AlignmentPipeline`): the encoder angle at
sample time is ``theta + d theta_dot``. For the encoder least squares that enters its normal
equations through the derivative sums kept here (:class:`OffsetLsqSums`, exact to second order in
``d theta_dot``); for the Kalman estimator it enters the output ``C_b^n = C_p^n Rz(theta)^T`` only.
The drift the filter's ``eps_z`` state sees during the fine window is ``c + s theta_dot_mean`` minus
the Earth rate along the axis; :func:`eps_z_observation` turns it into a scalar observation of the
filter state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import NDArray

from .dov_lsq import EncoderLsq
from .tapered_sums import TaperedSums

__all__ = [
    "EncoderCalibration", "EncoderCompensation", "GyroEncoderPair", "OBSERVABLE_RATIO", "OffsetLsqSums",
    "PRIOR_SIGMA", "SIGNIFICANCE", "eps_z_initial", "eps_z_observation",
]

PRIOR_SIGMA = np.array([1e-2, 0.1, 1e-4])
"""Priors of [s, d (s), c (rad/s)]: 10^4 ppm, 100 ms, ~20 deg/h (broad: they only keep N regular)."""
OBSERVABLE_RATIO = 0.01
"""A parameter counts as observable when its posterior 1-sigma is below this fraction of its prior."""
SIGNIFICANCE = 3.0
"""An observable offset is compensated only when it exceeds this many sigma."""
_FIRST = np.zeros(1, dtype=np.intp)  # reduceat's one segment from the start


@dataclass(frozen=True)
class EncoderCalibration:
    """Estimates with 1-sigma; ``*_observable`` says whether the data determined each one."""

    scale_z: float
    scale_z_sigma: float
    offset_s: float
    offset_sigma_s: float
    drift_z_rps: float  # c: z drift plus the Earth rate along the table axis
    drift_z_sigma_rps: float
    scale_observable: bool
    offset_observable: bool
    cov: NDArray[np.float64]  # (3, 3) of [s, d, c]
    n_steps: int

    @property
    def applied_offset_s(self) -> float:
        """The offset to compensate: the estimate where observable and significant (beyond
        ``SIGNIFICANCE`` sigma), else 0, so that an encoder without offset is left alone."""
        significant = abs(self.offset_s) > SIGNIFICANCE * self.offset_sigma_s
        return self.offset_s if self.offset_observable and significant else 0.0

    @property
    def applied_scale_z(self) -> float:
        return self.scale_z if self.scale_observable else 0.0

    def drift_during(self, mean_rate_rps: float) -> tuple[float, float]:
        """The z-gyro excess over the encoder rate at a mean table rate: ``c + s rate`` and its 1-sigma.

        Where ``s`` is not observable the data only ever saw one rate, which is then this one, and the
        estimate of ``c`` already holds ``s rate``."""
        g = np.array([mean_rate_rps if self.scale_observable else 0.0, 0.0, 1.0])
        return float(self.drift_z_rps + g[0] * self.scale_z), float(math.sqrt(g @ self.cov @ g))

    def as_dict(self) -> dict[str, float | bool | int]:
        return {
            "encoder_offset_ms": self.offset_s * 1e3,
            "encoder_offset_sigma_ms": self.offset_sigma_s * 1e3,
            "encoder_offset_observable": self.offset_observable,
            "z_gyro_scale_ppm": self.scale_z * 1e6,
            "z_gyro_scale_sigma_ppm": self.scale_z_sigma * 1e6,
            "z_gyro_scale_observable": self.scale_observable,
            "z_rate_excess_dph": self.drift_z_rps / (math.pi / 180 / 3600),
            "z_rate_excess_sigma_dph": self.drift_z_sigma_rps / (math.pi / 180 / 3600),
            "steps": self.n_steps,
        }


class GyroEncoderPair:
    """Streams samples (``t`` s, z gyro rad/s, encoder angle rad) cut at filter-step ends.

    Each step is one node: the means over its samples of ``r = A - theta_enc``, ``theta``, ``omega_z``
    and ``t`` (the model is linear, so it holds for the means). Averaging the samples of a step brings
    encoder noise and quantization down by ``sqrt(samples per step)`` while the table turns."""

    def __init__(self, gyro_arw_rad_rts: float) -> None:
        self._arw = float(gyro_arw_rad_rts)
        self._last: tuple[float, float, float] | None = None  # t, omega_z, theta of the last sample
        self._A = 0.0  # integrated z gyro since the first sample (trapezoid)
        self._carry = np.zeros(5)  # sums of r, theta, omega_z, t and the count of an unfinished step
        self._node: NDArray[np.float64] | None = None  # mean r, theta, omega_z, t of the last finished step
        self.XtX = np.zeros((3, 3))
        self.Xty = np.zeros(3)
        self.yty = 0.0
        self.sum_dt = 0.0
        self.n = 0

    def copy_state(self, other: GyroEncoderPair) -> None:
        """Continue from ``other``'s last sample and step (not its sums)."""
        self._last, self._A, self._carry = other._last, other._A, other._carry.copy()
        self._node = None if other._node is None else other._node.copy()

    def add(self, t: NDArray[np.float64], omega_z: NDArray[np.float64], theta: NDArray[np.float64],
            ends: np.ndarray) -> None:
        """Samples in time order; ``ends`` the indices of the filter-step ends among them."""
        t, wz, th = (np.asarray(a, dtype=float) for a in (t, omega_z, theta))
        if not len(t):
            return
        prev = self._last if self._last is not None else (t[0], wz[0], th[0])
        tt = np.concatenate([[prev[0]], t])
        ww = np.concatenate([[prev[1]], wz])
        A = self._A + np.cumsum(0.5 * (ww[1:] + ww[:-1]) * np.diff(tt))
        self._A = float(A[-1])
        self._last = (t[-1], wz[-1], th[-1])
        vals = np.column_stack([A - th, th, wz, t, np.ones_like(t)])
        ends = np.asarray(ends, dtype=int)
        if not len(ends):
            self._carry += vals.sum(axis=0)
            return
        starts = np.concatenate([[0], ends[:-1] + 1])
        sums = np.add.reduceat(vals[: ends[-1] + 1], starts, axis=0)
        sums[0] += self._carry
        self._carry = vals[ends[-1] + 1:].sum(axis=0)
        nodes = sums[:, :4] / sums[:, 4:5]
        if self._node is not None:
            nodes = np.vstack([self._node[None], nodes])
        self._node = nodes[-1].copy()
        if len(nodes) < 2:
            return
        d = np.diff(nodes, axis=0)
        y, X = d[:, 0], d[:, 1:4]
        keep = X[:, 2] > 0.0
        X, y = X[keep], y[keep]
        self.XtX += X.T @ X
        self.Xty += X.T @ y
        self.yty += float(y @ y)
        self.sum_dt += float(X[:, 2].sum())
        self.n += len(y)

    def add_step(self, t: NDArray[np.float64], omega_z: NDArray[np.float64], theta: NDArray[np.float64]
                 ) -> None:
        """``add(t, omega_z, theta, [len(t) - 1])``: one step's samples, the last ending it. The same
        arithmetic on the same arrays, without the generality (several ends, a carry, the first node);
        those cases, and a step that does not move forward in time, take :meth:`add`."""
        n = len(t)
        node0 = self._node
        if not n or node0 is None or self._last is None:
            self.add(t, omega_z, theta, np.array([n - 1]))
            return
        last = self._last
        tt, ww = _after_last(last, t, omega_z)
        A = self._A + np.cumsum(0.5 * (ww[1:] + ww[:-1]) * (tt[1:] - tt[:-1]))
        vals = _node_rows(A, theta, omega_z, t)
        sums = np.add.reduceat(vals, _FIRST, axis=0)[0]
        sums += self._carry
        node = sums[:4] / sums[4]
        d = node - node0
        x = d[1:4]
        if not x[2] > 0.0:
            self.add(t, omega_z, theta, np.array([n - 1]))
            return
        self._A = float(A[-1])
        self._last = (t[-1], omega_z[-1], theta[-1])
        self._carry = np.zeros(5)
        self._node = node
        y = d[0]
        self.XtX += x[:, None] * x
        self.Xty += x * y
        self.yty += float(y * y)
        self.sum_dt += float(x[2])
        self.n += 1

    def add_steps(self, t: NDArray[np.float64], omega_z: NDArray[np.float64], theta: NDArray[np.float64],
                  ends: NDArray[np.intp]) -> None:
        """:meth:`add_step` of each step in turn, the steps consecutive and ending at ``ends`` (the last
        one at ``len(t) - 1``), bit for bit: every value is the same float operation on the same
        operands (the trapezoid and a step's means elementwise or per step, each running sum added to in
        the same order, by cumulative sums, which add in sequence); a first step (no node yet), an empty
        one or one that does not move forward in time takes the one-step path."""
        m = len(ends)
        if m and (self._node is None or self._last is None):
            e = int(ends[0]) + 1
            self.add_step(t[:e], omega_z[:e], theta[:e])
            t, omega_z, theta, ends = t[e:], omega_z[e:], theta[e:], ends[1:] - e
            m -= 1
        if m < 2:
            if m:
                self.add_step(t, omega_z, theta)
            return
        starts = np.empty(m, dtype=np.intp)
        starts[0] = 0
        starts[1:] = ends[:-1] + 1
        lens = ends - starts + 1
        node0, last = self._node, self._last
        assert node0 is not None and last is not None
        if not lens.all():
            self._add_steps_one_by_one(t, omega_z, theta, ends)
            return
        n = len(t)
        tt, ww = _after_last(last, t, omega_z)
        inc = 0.5 * (ww[1:] + ww[:-1]) * (tt[1:] - tt[:-1])
        # each step's running integral from its start, one row a step (cumsum adds along a row in order)
        row = np.repeat(np.arange(m), lens)
        col = np.arange(n) - starts[row]
        grid = np.zeros((m, int(lens.max())))
        grid[row, col] = inc
        run = np.cumsum(grid, axis=1)
        bases = np.empty(m + 1)
        bases[0] = self._A
        bases[1:] = run[np.arange(m), lens - 1]
        bases = np.cumsum(bases)  # the integral at each step's start: the previous step's end
        A = bases[row] + run[row, col]
        vals = _node_rows(A, theta, omega_z, t)
        sums = np.add.reduceat(vals, starts, axis=0)
        sums[0] += self._carry
        nodes = sums[:, :4] / sums[:, 4:5]
        d = np.empty((m, 4))
        d[0] = nodes[0] - node0
        d[1:] = nodes[1:] - nodes[:-1]
        x = d[:, 1:4]
        if not (x[:, 2] > 0.0).all():
            self._add_steps_one_by_one(t, omega_z, theta, ends)
            return
        y = d[:, 0]
        XtX = np.empty((m + 1, 3, 3))
        XtX[0] = self.XtX
        XtX[1:] = x[:, :, None] * x[:, None, :]
        Xty = np.empty((m + 1, 3))
        Xty[0] = self.Xty
        Xty[1:] = x * y[:, None]
        acc = np.empty((m + 1, 2))
        acc[0] = (self.yty, self.sum_dt)
        acc[1:, 0] = y * y
        acc[1:, 1] = x[:, 2]
        self.XtX = np.cumsum(XtX, axis=0)[-1]
        self.Xty = np.cumsum(Xty, axis=0)[-1]
        yty, sum_dt = np.cumsum(acc, axis=0)[-1].tolist()
        self.yty, self.sum_dt = yty, sum_dt
        self.n += m
        self._A = float(bases[-1])
        self._last = (t[-1], omega_z[-1], theta[-1])
        self._carry = np.zeros(5)
        self._node = nodes[-1].copy()

    def _add_steps_one_by_one(self, t: NDArray[np.float64], omega_z: NDArray[np.float64],
                              theta: NDArray[np.float64], ends: NDArray[np.intp]) -> None:
        a = 0
        for e in ends.tolist():
            self.add_step(t[a:e + 1], omega_z[a:e + 1], theta[a:e + 1])
            a = e + 1

    def solve(self) -> EncoderCalibration | None:
        """The estimate over everything so far (None before 10 steps)."""
        if self.n < 10:
            return None
        model_var = self._arw**2 * self.sum_dt / self.n  # ARW over a mean step
        prior_info = np.diag(1.0 / PRIOR_SIGMA**2)
        u = np.linalg.solve(self.XtX / max(model_var, 1e-30) + prior_info,
                            self.Xty / max(model_var, 1e-30))
        rss = float(self.yty - 2.0 * u @ self.Xty + u @ self.XtX @ u)
        var = max(model_var, rss / max(self.n - 3, 1), 1e-30)
        # the inverse of a float64 matrix (the stubs say floating[Any])
        cov = cast(NDArray[np.float64], np.linalg.inv(self.XtX / var + prior_info))
        u = cov @ (self.Xty / var)
        sig = np.sqrt(np.diag(cov))
        obs = sig < OBSERVABLE_RATIO * PRIOR_SIGMA
        return EncoderCalibration(
            scale_z=float(u[0]), scale_z_sigma=float(sig[0]),
            offset_s=float(u[1]), offset_sigma_s=float(sig[1]),
            drift_z_rps=float(u[2]), drift_z_sigma_rps=float(sig[2]),
            scale_observable=bool(obs[0]), offset_observable=bool(obs[1]),
            cov=cov, n_steps=self.n,
        )


def _node_rows(A: NDArray[np.float64], theta: NDArray[np.float64], omega_z: NDArray[np.float64],
               t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per sample ``[A - theta, theta, omega_z, t, 1]``: the rows whose per-step sums give a node."""
    vals = np.empty((len(t), 5))
    vals[:, 0] = A - theta
    vals[:, 1] = theta
    vals[:, 2] = omega_z
    vals[:, 3] = t
    vals[:, 4] = 1.0
    return vals


def _after_last(last: tuple[float, float, float], t: NDArray[np.float64], omega_z: NDArray[np.float64]
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Times and rates of a block with the previous sample (``last``: time, rate, angle) in front."""
    n = len(t)
    tt = np.empty(n + 1)
    tt[0] = last[0]
    tt[1:] = t
    ww = np.empty(n + 1)
    ww[0] = last[1]
    ww[1:] = omega_z
    return tt, ww


def _terms_d1(theta: NDArray[np.float64], f_p: NDArray[np.float64]) -> NDArray[np.float64]:
    """d/dtheta of :meth:`EncoderLsq.terms` (the constant, fx, fy, fz and |f_xy|^2 columns have none)."""
    c, s = np.cos(theta), np.sin(theta)
    fx, fy = f_p[:, 0], f_p[:, 1]
    z = np.zeros_like(c)
    return np.column_stack([z, -s, c, -s * fx - c * fy, c * fx - s * fy, z, z, z, z])


def _terms_d2(theta: NDArray[np.float64], f_p: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = np.cos(theta), np.sin(theta)
    fx, fy = f_p[:, 0], f_p[:, 1]
    z = np.zeros_like(c)
    return np.column_stack([z, -c, -s, -(c * fx - s * fy), -(s * fx + c * fy), z, z, z, z])


class OffsetLsqSums:
    """Derivative sums that move :class:`EncoderLsq` to the angle ``theta + d theta_dot``:
    ``sums(d) = sums(0) + d S1 + d^2 / 2 S2`` with ``S1 = sum T' theta_dot``, ``S2 = sum T'' theta_dot^2``."""

    def __init__(self) -> None:
        self.d1 = EncoderLsq()
        self.d2 = EncoderLsq()

    @staticmethod
    def terms(theta: NDArray[np.float64], f_p: NDArray[np.float64], rate: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return _terms_d1(theta, f_p) * rate[:, None], _terms_d2(theta, f_p) * (rate * rate)[:, None]

    def add_sums(self, s1: NDArray[np.float64], s2: NDArray[np.float64]) -> None:
        self.d1.add_sums(s1)
        self.d2.add_sums(s2)

    @classmethod
    def from_sums(cls, sums18: NDArray[np.float64]) -> OffsetLsqSums:
        out = cls()
        out.add_sums(sums18[:9], sums18[9:])
        return out

    def shifted(self, base: EncoderLsq, d_s: float) -> EncoderLsq:
        """A copy of ``base`` whose sums are those of the angles shifted by ``d theta_dot``."""
        out = EncoderLsq()
        out.N = base.N + d_s * self.d1.N + 0.5 * d_s**2 * self.d2.N
        out.b = base.b + d_s * self.d1.b + 0.5 * d_s**2 * self.d2.b
        out.sum_fz, out.sum_fxy2, out.n = base.sum_fz, base.sum_fxy2, base.n
        return out


def eps_z_observation(x: NDArray[np.float64], P: NDArray[np.float64], u_n: NDArray[np.float64],
                      omega_ie_n: NDArray[np.float64],
                      excess_rps: float, excess_sigma_rps: float, phi: slice, eps_z: int
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Kalman update of the fine-alignment state with the z-gyro excess over the encoder rate.

    The excess is ``eps_z + omega_ie^n . u_true``; with the computed axis ``u' = C_p^n' e_z`` and
    ``C_p^n' = (I - [phi x]) C_p^n`` it is ``eps_z + omega_ie . u' + (u' x omega_ie) . phi``, so the
    observation ``z = excess - omega_ie . u'`` has ``H = [(u' x omega_ie) on phi, 1 on eps_z]``.
    Returns the updated ``(x, P)`` (Joseph form)."""
    n = len(x)
    H = np.zeros(n)
    H[phi] = np.cross(u_n, omega_ie_n)
    H[eps_z] = 1.0
    z = excess_rps - float(omega_ie_n @ u_n)
    R = excess_sigma_rps**2
    PHt = P @ H
    S = float(H @ PHt) + R
    K = PHt / S
    x = x + K * (z - float(H @ x))
    IKH = np.eye(n) - np.outer(K, H)
    P = IKH @ P @ IKH.T + R * np.outer(K, K)
    return x, 0.5 * (P + P.T)


def eps_z_initial(x: NDArray[np.float64], P: NDArray[np.float64], u_n: NDArray[np.float64],
                  omega_ie_n: NDArray[np.float64],
                  excess_rps: float, excess_sigma_rps: float, phi: slice, eps_z: int
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Start the filter's ``eps_z`` from the measurement instead of its prior: ``eps_z = excess -
    omega_ie . u'``, uncorrelated, with the measurement's variance plus that of the initial attitude
    error through ``(u' x omega_ie) . phi``. (A Bayesian update would be wrong here: a z-gyro scale
    error makes the excess hundreds of prior sigmas, which the update would put into the heading.)"""
    x, P = x.copy(), P.copy()
    h_phi = np.cross(u_n, omega_ie_n)
    var = excess_sigma_rps**2 + float(h_phi @ P[phi, phi] @ h_phi)
    x[eps_z] = excess_rps - float(omega_ie_n @ u_n)
    P[eps_z, :] = 0.0
    P[:, eps_z] = 0.0
    P[eps_z, eps_z] = var
    return x, P


class EncoderCompensation:
    """What the pipeline keeps for the pair: the calibration sums and the lsq derivative sums.

    A block's filter steps come one by one (:meth:`queue_steps`, then :meth:`next_step` for each) and are
    added to the pair when it is read (:attr:`pair`, :attr:`pair_post`, :meth:`solve`, ...) or at the
    block's end (:meth:`end_steps`), all at once (:meth:`GyroEncoderPair.add_steps`): the same sums as
    one step at a time."""

    def __init__(self, gyro_arw_rad_rts: float) -> None:
        self._pair = GyroEncoderPair(gyro_arw_rad_rts)
        self.offset_rows = TaperedSums(18)  # derivative terms, with the lsq's tapered ends
        self.calibration: EncoderCalibration | None = None
        self._pair_post: GyroEncoderPair | None = None  # the same, from the end of the coarse alignment on
        self.post_mark: tuple[float, float] | None = None  # (t, theta) where pair_post starts
        self._queue: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]] \
            | None = None
        self._queued = 0  # steps of the queued block announced (next_step)
        self._fed = 0  # of those, added to the pair

    @property
    def pair(self) -> GyroEncoderPair:
        self.flush()
        return self._pair

    @property
    def pair_post(self) -> GyroEncoderPair | None:
        self.flush()
        return self._pair_post

    def start_post(self) -> None:
        """Open a second accumulator from the last sample on (data independent of what came before)."""
        pair = self.pair
        post = GyroEncoderPair(pair._arw)
        post.copy_state(pair)
        self._pair_post = post
        self.post_mark = None if pair._last is None else (pair._last[0], pair._last[2])

    def add_first(self, t: float, omega_z: float, theta: float) -> None:
        self.pair.add(np.array([t]), np.array([omega_z]), np.array([theta]), np.zeros(0, dtype=int))

    def add_samples(self, t: NDArray[np.float64], theta: NDArray[np.float64], f_p: NDArray[np.float64],
                    omega_z: NDArray[np.float64], groups: np.ndarray) -> None:
        """Samples' derivative terms (rate from the z gyro), weighted and grouped as the lsq's own terms."""
        s1, s2 = OffsetLsqSums.terms(theta, f_p, omega_z)
        self.offset_rows.add(t, np.hstack([s1, s2]), groups)

    def add_chunk(self, t: NDArray[np.float64], omega_z: NDArray[np.float64], theta: NDArray[np.float64]
                  ) -> None:
        """One filter step's samples (its last sample ends the step), for the pair."""
        self.pair.add_step(t, omega_z, theta)
        if self._pair_post is not None:
            self._pair_post.add_step(t, omega_z, theta)

    def queue_steps(self, t: NDArray[np.float64], omega_z: NDArray[np.float64], theta: NDArray[np.float64],
                    ends: NDArray[np.intp]) -> None:
        """A block of consecutive filter steps (ending at ``ends``), each to be announced by
        :meth:`next_step` before anything reads the pair; as :meth:`add_chunk` of each in turn."""
        self.end_steps()
        self._queue = (t, omega_z, theta, np.asarray(ends, dtype=np.intp))
        self._queued = self._fed = 0

    def next_step(self) -> None:
        """The next step of the queued block ends now (:meth:`add_chunk` of it, when next needed)."""
        self._queued += 1

    def flush(self) -> None:
        """Add the announced steps not yet added."""
        q = self._queue
        if q is None or self._queued == self._fed:
            return
        t, wz, th, ends = q
        a = 0 if self._fed == 0 else int(ends[self._fed - 1]) + 1
        b = int(ends[self._queued - 1]) + 1
        e = ends[self._fed:self._queued] - a
        self._pair.add_steps(t[a:b], wz[a:b], th[a:b], e)
        if self._pair_post is not None:
            self._pair_post.add_steps(t[a:b], wz[a:b], th[a:b], e)
        self._fed = self._queued

    def end_steps(self) -> None:
        """The queued block is over: add what was announced, forget the rest."""
        self.flush()
        self._queue = None
        self._queued = self._fed = 0

    def solve(self) -> EncoderCalibration | None:
        self.calibration = self.pair.solve()
        return self.calibration

    def lsq(self, base: EncoderLsq) -> EncoderLsq:
        """``base`` with the observed encoder offset compensated (``base`` itself when there is none)."""
        cal = self.calibration
        if cal is None or cal.applied_offset_s == 0.0:
            return base
        return OffsetLsqSums.from_sums(self.offset_rows.total()).shifted(base, cal.applied_offset_s)

    @property
    def last_rate_rps(self) -> float:
        """The z-gyro rate of the last sample (the table rate to within the Earth rate and drift)."""
        last = self.pair._last
        return 0.0 if last is None else float(last[1])
