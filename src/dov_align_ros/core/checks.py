"""Gyro against encoder: the z gyro must turn as far as the encoder says the table turned.

On a static base, ``omega^p_z = omega_ie . z_p + theta_dot + eps_z + noise``. Over a window of length
``T`` on a stamp grid, the trapezoid of ``omega_z`` minus the encoder's angle step is therefore
``(omega_ie . z_p + eps_z) T`` plus noise, whatever the table does. A window fails when
``|residual rate| > tol``, with

    tol = max(MIN_TOL_RPS, omega_ie + 3 sigma_eps + 6 ARW / sqrt(T) + SCALE_TOL |rate|
              + LATENCY_TOL_S |d rate| / T)

(the Earth rate's full size, since the z axis's direction is what is being estimated; the configured
drift 1-sigma; the ARW over the window; a z-gyro scale factor up to :data:`SCALE_TOL`; an encoder stamp
latency up to :data:`LATENCY_TOL_S` while the rate changes). A missing, stopped, stale or wrong
turntable stream, or a turning table reported static, leaves the whole table rate (0.2 rad/s at
12 deg/s, thousands of times ``tol``) in the residual.

On a moving base the residual also holds the base's own yaw rate (sway about the table axis): zero-mean
over tens of seconds, where an encoder fault is steady. Each window is therefore judged against the
median and the robust spread of the residuals of the :data:`SPAN_WINDOWS` windows either side (so its
verdict waits for them; the end of data judges the rest with what there is): it fails when it leaves
the median by more than ``tol`` plus :data:`SWAY_SIGMAS` robust sigmas, or when the span's mean (the
base's net yaw over it) exceeds ``tol`` plus :data:`SWAY_MEAN` robust sigmas. On a still base the spread
is the ARW's and nothing changes; a held or stale angle among sound windows leaves the median and fails;
a steady fault moves the mean and fails. ``tol`` never goes below :data:`MIN_TOL_RPS` (a bump).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .earth import OMEGA_IE
from .median import median

__all__ = [
    "GyroEncoderCheck", "GyroEncoderSummary", "LATENCY_TOL_S", "ROTATING_RPS", "SCALE_TOL", "SPAN_WINDOWS",
    "MIN_TOL_RPS", "SWAY_MEAN", "SWAY_SIGMAS", "WINDOW_S",
]

WINDOW_S = 1.0
SCALE_TOL = 2e-4
LATENCY_TOL_S = 0.01
ROTATING_RPS = 10.0 * OMEGA_IE
"""A window whose encoder or gyro rate exceeds this counts as turning."""
SPAN_WINDOWS = 15
"""Windows either side of a judged one whose residuals tell the base's own yaw from an encoder fault."""
SWAY_SIGMAS = 6.0
SWAY_MEAN = 0.5
"""A sway of period up to 30 s leaves at most ~0.3 of its rate amplitude (~ its robust sigma) as the mean of a
31-window span; an encoder fault in half the windows leaves half the table rate."""
MIN_TOL_RPS = 2e-3
"""Floor of the tolerance (0.11 deg/s): a bump of the base turns it by tens of arcseconds within a second;
a missing, held or wrong encoder leaves the table rate, a hundred times more at 12 deg/s."""
MAD_TO_SIGMA = 1.4826

_Window = tuple[float, float, float, float, bool]
"""A closed window: end (s), residual rate, tolerance, encoder rate (rad/s), turning."""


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
        self._windows: list[_Window] = []  # every closed window (5 numbers a second)
        self._judged = 0  # windows counted into the summary

    def add(self, stamp_ns: NDArray[np.int64], omega_z: NDArray[np.float64], theta: NDArray[np.float64]
            ) -> None:
        if not len(stamp_ns):
            return
        if self._t0 is None or self._prev is None:  # the first sample (both set together)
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
        """Judge the windows still waiting and the current (partial) one into ``s`` (a copy of the
        summary) without closing anything: the end of data."""
        windows = list(self._windows)
        w = self._window(self._acc, self._rate_prev)
        if w is not None:
            windows.append(w)
        resid = np.array([x[1] for x in windows])
        for k in range(self._judged, len(windows)):
            self._judge(s, windows[k], _span(resid, k))

    def _close(self) -> None:
        w = self._window(self._acc, self._rate_prev)
        self._acc = np.zeros(3)
        if w is None:
            return
        self._rate_prev = w[3]
        self._windows.append(w)
        n = len(self._windows)
        while self._judged < n and n >= max(self._judged + SPAN_WINDOWS + 1, 2 * SPAN_WINDOWS + 1):
            resid = np.array([x[1] for x in self._windows[-(3 * SPAN_WINDOWS + 2):]])
            k = self._judged - (n - len(resid))  # its index in ``resid``
            self._judge(self.summary, self._windows[self._judged], _span(resid, k))
            self._judged += 1

    def _window(self, acc: NDArray[np.float64], rate_prev: float | None) -> _Window | None:
        """(end s, residual rate, tolerance, encoder rate, turning) of a window, None when empty."""
        gyro, dtheta, T = (float(v) for v in acc)
        if T <= 0.0:
            return None
        rate = dtheta / T
        d_rate = 0.0 if rate_prev is None else abs(rate - rate_prev)
        tol = max(MIN_TOL_RPS, OMEGA_IE + 3.0 * self.drift + 6.0 * self.arw / math.sqrt(T)
                  + SCALE_TOL * abs(rate) + LATENCY_TOL_S * d_rate / T)
        turning = max(abs(rate), abs(gyro / T)) > ROTATING_RPS
        return ((self._win + 1) * WINDOW_S, (gyro - dtheta) / T, tol, rate, turning)

    @staticmethod
    def _judge(s: GyroEncoderSummary, w: _Window, span: NDArray[np.float64]) -> None:
        """Count one window into ``s``. The base's own yaw moves the residual too; it is zero-mean over the
        span (:data:`SPAN_WINDOWS` either side), an encoder fault is not: the window fails when its
        residual leaves the span's median by more than the tolerance plus :data:`SWAY_SIGMAS` robust
        sigmas of the span, or when the span's mean (the base's net yaw over it, bounded for a sway)
        exceeds the tolerance plus :data:`SWAY_MEAN` robust sigmas."""
        t_end, resid, tol, _, turning = w
        r = np.asarray(span, dtype=float)
        values = r.tolist()
        m = median(values)
        spread = MAD_TO_SIGMA * median([abs(v - m) for v in values])
        s.windows += 1
        s.last_end_s = max(s.last_end_s, t_end)
        if abs(resid - m) > tol + SWAY_SIGMAS * spread or abs(float(r.mean())) > tol + SWAY_MEAN * spread:
            s.bad += 1
            s.bad_turning += int(turning)
            s.worst_residual_rps = max(s.worst_residual_rps, abs(resid))
            s.last_bad_s = t_end if s.last_bad_s is None else max(s.last_bad_s, t_end)


def _span(resid: NDArray[np.float64], k: int) -> NDArray[np.float64]:
    """The residuals of the 2 :data:`SPAN_WINDOWS` + 1 windows about window ``k`` (shifted inside at the
    ends)."""
    width = 2 * SPAN_WINDOWS + 1
    lo = max(0, min(k - SPAN_WINDOWS, len(resid) - width))
    return resid[lo:lo + width]
