"""Single-sample outliers, rejected against a robust model of the static base.

On a static base the specific force in the base frame, ``f^b = Rz(theta) f^p``, is constant (plus the
rotated bias and noise), and so are the horizontal components of ``Rz(theta) omega^p``; the z rate
follows the encoder: ``omega_z`` equals the encoder's last angle step over its length, up to the Earth
rate, the z drift and half the rate change within the step (each sample's own rate against the
encoder, so a neighbour's spike never rejects it). The six features (``f^b``, ``omega^b_x``,
``omega^b_y``, and the z-rate residual against the encoder) are compared with the median of the
previous :data:`WINDOW` samples; a sample is rejected (``outlier_accel`` / ``outlier_gyro``) when one
feature is further from it than ``K_MAD`` robust sigmas (1.4826 MAD of the window), and never for less
than the floor:

* accelerometer: ``K_MAD`` per-sample noise sigmas of the configured VRW (``VRW / sqrt(dt)``);
* gyro x/y: ``K_MAD`` per-sample ARW sigmas (``ARW / sqrt(dt)``);
* gyro z: also the rate change a turntable ramp of :data:`MAX_TABLE_ACCEL_RPS2` makes within one
  sample.

Effect bound: one accepted sample just under the accelerometer threshold moves a 36,000-sample
average by ``threshold / N``, i.e. 0.006" for Table 1 sensors; far larger spikes are what this removes.
The decision for a sample uses the previous samples whatever their verdict (the median does not care
about a few outliers), so it does not depend on how the stream is cut into blocks. A gyro sample flagged
the same way (feature and sign) as the one before it is not rejected: a spike is one sample, while a
bump of the base turns it over tenths of a second, and its rates must reach the strapdown (only the
first sample of such a run goes).
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

__all__ = ["K_MAD", "MAD_TO_SIGMA", "MAX_TABLE_ACCEL_RPS2", "SampleScreen", "WINDOW"]

WINDOW = 31
K_MAD = 10.0
MAD_TO_SIGMA = 1.4826
MAX_TABLE_ACCEL_RPS2 = 1.0


def _median(w: np.ndarray) -> np.ndarray:
    """The median over the last axis of odd length :data:`WINDOW`, of finite values: its middle order
    statistic, which is what ``np.median`` returns for an odd count (without its NaN check and mean)."""
    k = w.shape[-1] // 2
    out: np.ndarray = np.partition(w, k, axis=-1)[..., k]
    return out


def _np_median(w: np.ndarray) -> np.ndarray:
    out: np.ndarray = np.median(w, axis=-1)
    return out


def _flags(rows: np.ndarray, w: np.ndarray, floor: np.ndarray, finite: bool) -> tuple[np.ndarray, np.ndarray]:
    """(flagged, median) per row and feature: ``rows`` (R, 6) against their windows ``w`` (R, 6, WINDOW),
    further from the window's median than ``K_MAD`` robust sigmas and than ``floor`` (6,). ``finite``:
    every feature of the history is finite (else an inf feature: NaN in the MAD, as ``np.median``)."""
    median = _median if finite else _np_median
    med = median(w)
    mad = median(np.abs(w - med[:, :, None]))
    dev = np.abs(rows - med)
    out: np.ndarray = dev > np.maximum(K_MAD * MAD_TO_SIGMA * mad, floor)
    return out, med


def _sliding_extremes(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) over each run of :data:`WINDOW` consecutive rows of ``x`` (L, 6): (L - WINDOW + 1, 6),
    by doubling (runs of 2, 4, 8, 16 rows, then two runs of 16 overlapping by one)."""
    lo, hi, k = x, x, 1
    while 2 * k < WINDOW:
        lo = np.minimum(lo[:-k], lo[k:])
        hi = np.maximum(hi[:-k], hi[k:])
        k *= 2
    j = WINDOW - k
    return np.minimum(lo[:-j], lo[j:]), np.maximum(hi[:-j], hi[j:])


def _flags_bounded(rows: np.ndarray, w: np.ndarray, span: np.ndarray, floor: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_flags` of finite windows, the median and MAD computed only for the rows that can be flagged.

    The median is one of the window's values, so ``|row - median|`` is at most the larger of the row's
    distances to the window's minimum and maximum (also in floating point: rounding is monotonic); when
    that is within ``floor`` for every feature, the threshold (never below ``floor``) is not exceeded
    whatever the MAD, and the row is not flagged. ``span``: the rows the windows run over (R + WINDOW - 1,
    6). The median returned is 0 for the rows left out (no flag: their sign is never taken)."""
    lo, hi = _sliding_extremes(span)
    bound = np.maximum(np.abs(rows - lo), np.abs(rows - hi))
    cand = np.flatnonzero((bound > floor).any(axis=1))
    out = np.zeros(rows.shape, dtype=bool)
    med = np.zeros(rows.shape)
    if len(cand):
        out[cand], med[cand] = _flags(rows[cand], w[cand], floor, True)
    return out, med


class SampleScreen:
    """Feed :meth:`check` with consecutive released samples; it returns the mask of the sound ones."""

    fast = True
    """Compute the median and MAD only for the rows that can be flagged (:func:`_flags_bounded`): the same
    verdicts as computing them for every row (False: the plain computation, for the tests)."""

    def __init__(self, vrw_mps_rts: float, arw_rad_rts: float):
        self.vrw = vrw_mps_rts
        self.arw = arw_rad_rts
        self.reset()

    def reset(self) -> None:
        self._hist = np.empty((0, 6))
        self._prev_sign: np.ndarray | None = None  # gyro deviation signs of the last row, when flagged
        self._prev: tuple[int, float] | None = None  # stamp and theta of the last sample

    def check(self, stamp_ns: np.ndarray, omega_p: np.ndarray, f_p: np.ndarray, theta: np.ndarray,
              nominal_dt: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(sound, outlier_accel, outlier_gyro) masks over the block. Non-finite samples are let through
        (the pipeline's input guard rejects and counts them) and are left out of the history."""
        n = len(stamp_ns)
        finite = np.isfinite(omega_p).all(axis=1) & np.isfinite(f_p).all(axis=1) & np.isfinite(theta)
        bad_a = np.zeros(n, dtype=bool)
        bad_g = np.zeros(n, dtype=bool)
        idx = np.flatnonzero(finite)
        if len(idx) == 0:
            return ~bad_a, bad_a, bad_g
        feats = self._features(stamp_ns[idx], omega_p[idx], f_p[idx], theta[idx])
        hist = np.vstack([self._hist, feats])
        m = len(self._hist)
        if len(hist) > WINDOW and nominal_dt:
            win = sliding_window_view(hist[:-1], WINDOW, axis=0)  # (rows, 6, WINDOW)
            first = max(0, WINDOW - m)  # block rows with a full window behind them
            w = win[m + first - WINDOW:]
            sig_a = self.vrw / np.sqrt(nominal_dt)
            sig_g = self.arw / np.sqrt(nominal_dt)
            floor = np.array([K_MAD * sig_a] * 3 + [K_MAD * sig_g] * 2
                             + [max(K_MAD * sig_g, MAX_TABLE_ACCEL_RPS2 * nominal_dt)])
            rows = feats[first:]
            finite_hist = bool(np.isfinite(hist).all())
            if self.fast and finite_hist:
                out, med = _flags_bounded(rows, w, hist[m + first - WINDOW:-1], floor)
            else:
                out, med = _flags(rows, w, floor, finite_hist)
            bad_a[idx[first:]] = out[:, :3].any(axis=1)
            g_out = out[:, 3:] & ~bad_a[idx[first:], None]
            sign = np.where(g_out, np.sign(rows[:, 3:] - med[:, 3:]), 0.0)
            bad_g[idx[first:]] = self._spikes(sign)
        self._hist = hist[-WINDOW:]
        return ~(bad_a | bad_g), bad_a, bad_g

    def _spikes(self, sign: np.ndarray) -> np.ndarray:
        """Gyro outliers among the flagged rows (``sign``: +-1 per flagged feature, 0 elsewhere): a row
        flagged the same way as the row before it is motion, not a spike (a bump turns the base over a
        few tenths of a second; a spike is one sample), and is kept."""
        n = len(sign)
        bad = np.zeros(n, dtype=bool)
        if not n:
            return bad
        flagged = np.asarray(sign.any(axis=1), dtype=bool)
        # The row before each (the last row of the previous block before the first), None: not flagged.
        last = np.zeros((1, sign.shape[1])) if self._prev_sign is None else self._prev_sign[None]
        before = np.vstack([last, sign[:-1]])
        before_flagged = np.concatenate([[self._prev_sign is not None], flagged[:-1]])
        same = ((sign != 0) & (sign == before)).any(axis=1) & before_flagged
        bad = flagged & ~same
        self._prev_sign = sign[-1].copy() if flagged[-1] else None
        out: np.ndarray = bad
        return out

    def _features(self, t: np.ndarray, w: np.ndarray, f: np.ndarray, th: np.ndarray) -> np.ndarray:
        c, s = np.cos(th), np.sin(th)
        out = np.empty((len(t), 6))
        out[:, 0] = c * f[:, 0] - s * f[:, 1]
        out[:, 1] = s * f[:, 0] + c * f[:, 1]
        out[:, 2] = f[:, 2]
        out[:, 3] = c * w[:, 0] - s * w[:, 1]
        out[:, 4] = s * w[:, 0] + c * w[:, 1]
        pt, pth = (t[0], th[0]) if self._prev is None else self._prev
        t_prev = np.concatenate([[pt], t[:-1]])
        th_prev = np.concatenate([[pth], th[:-1]])
        dt = (t - t_prev) * 1e-9
        safe = np.where(dt > 0, dt, 1.0)
        out[:, 5] = np.where(dt > 0, w[:, 2] - (th - th_prev) / safe, 0.0)
        self._prev = (int(t[-1]), float(th[-1]))
        return out
