"""Gyro against encoder: the z gyro must turn as far as the encoder says the table turned.

On a static base, ``omega^p_z = omega_ie . z_p + theta_dot + eps_z + noise``. Over a window of length
``T`` on a stamp grid, the trapezoid of ``omega_z`` minus the encoder's angle step is therefore
``(omega_ie . z_p + eps_z) T`` plus noise, whatever the table does. A window fails when
``|residual rate| > tol``, with

    tol = omega_ie + 3 sigma_eps + 6 ARW / sqrt(T) + SCALE_TOL |rate| + LATENCY_TOL_S |d rate| / T

(the Earth rate's full size, since the z axis's direction is what is being estimated; the configured
drift 1-sigma; the ARW over the window; a z-gyro scale factor up to :data:`SCALE_TOL`; an encoder stamp
latency up to :data:`LATENCY_TOL_S` while the rate changes). A missing, stopped, stale or wrong
turntable stream, or a turning table reported static, leaves the whole table rate (0.2 rad/s at
12 deg/s, thousands of times ``tol``) in the residual.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .earth import OMEGA_IE

__all__ = [
    "GyroEncoderCheck", "GyroEncoderSummary", "LATENCY_TOL_S", "ROTATING_RPS", "SCALE_TOL", "WINDOW_S"
]

WINDOW_S = 1.0
SCALE_TOL = 2e-4
LATENCY_TOL_S = 0.01
ROTATING_RPS = 10.0 * OMEGA_IE
"""A window whose encoder or gyro rate exceeds this counts as turning."""


@dataclass
class GyroEncoderSummary:
    windows: int = 0
    bad: int = 0
    bad_turning: int = 0
    worst_residual_rps: float = 0.0
    last_bad_s: float | None = None  # window end, s since the epoch's first sample
    last_end_s: float = 0.0  # end of the last closed window, s since the epoch's first sample


class GyroEncoderCheck:
    """Feed accepted samples in order with :meth:`add`; read :attr:`summary`."""

    def __init__(self, arw_rad_rts: float, drift_sigma_rps: float):
        self.arw = arw_rad_rts
        self.drift = drift_sigma_rps
        self.reset()

    def reset(self) -> None:
        self.summary = GyroEncoderSummary()
        self._t0: int | None = None
        self._prev: tuple[int, float, float] | None = None  # stamp, omega_z, theta
        self._win = -1
        self._acc = np.zeros(3)  # int omega_z dt, d theta, T
        self._rate_prev: float | None = None

    def add(self, stamp_ns: np.ndarray, omega_z: np.ndarray, theta: np.ndarray) -> None:
        if not len(stamp_ns):
            return
        if self._t0 is None:
            self._t0 = int(stamp_ns[0])
            self._win = 0
            self._prev = (int(stamp_ns[0]), float(omega_z[0]), float(theta[0]))
            stamp_ns, omega_z, theta = stamp_ns[1:], omega_z[1:], theta[1:]
            if not len(stamp_ns):
                return
        pt, pw, pth = self._prev
        t = np.concatenate([[pt], stamp_ns])
        w = np.concatenate([[pw], omega_z])
        th = np.concatenate([[pth], theta])
        dt = np.diff(t) * 1e-9
        terms = np.column_stack([0.5 * (w[1:] + w[:-1]) * dt, np.diff(th), dt])
        win = ((stamp_ns - self._t0 - 1) // int(WINDOW_S * 1e9)).astype(np.int64)
        starts = np.flatnonzero(np.concatenate([[True], win[1:] != win[:-1]]))
        sums = np.add.reduceat(terms, starts, axis=0)
        for k, s in zip(win[starts].tolist(), sums):
            if k != self._win:
                self._close()
                self._win = k
            self._acc += s
        self._prev = (int(stamp_ns[-1]), float(omega_z[-1]), float(theta[-1]))

    def close_into(self, s: GyroEncoderSummary) -> None:
        """Judge the current (partial) window into ``s`` (a copy of the summary) without closing it."""
        self._judge(s, self._acc, self._rate_prev)

    def _close(self) -> None:
        self._rate_prev = self._judge(self.summary, self._acc, self._rate_prev)
        self._acc = np.zeros(3)

    def _judge(self, s: GyroEncoderSummary, acc: np.ndarray, rate_prev: float | None) -> float | None:
        """Count one window into ``s``; returns its encoder rate (None for an empty window)."""
        gyro, dtheta, T = (float(v) for v in acc)
        if T <= 0.0:
            return rate_prev
        s.windows += 1
        s.last_end_s = (self._win + 1) * WINDOW_S
        rate = dtheta / T
        d_rate = 0.0 if rate_prev is None else abs(rate - rate_prev)
        tol = (OMEGA_IE + 3.0 * self.drift + 6.0 * self.arw / math.sqrt(T) + SCALE_TOL * abs(rate)
               + LATENCY_TOL_S * d_rate / T)
        resid = (gyro - dtheta) / T
        if abs(resid) > tol:
            s.bad += 1
            turning = max(abs(rate), abs(gyro / T)) > ROTATING_RPS
            s.bad_turning += int(turning)
            s.worst_residual_rps = max(s.worst_residual_rps, abs(resid))
            t_end = (self._win + 1) * WINDOW_S
            s.last_bad_s = t_end
        return rate
