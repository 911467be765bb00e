"""The reference base attitude: the chordal mean of the gyro-tracked base attitude, its motion figures,
and bumps (beyond the paper; the reference semantics are those of ../shared/spec/interfaces.md).

The base attitude in ``i_p0`` is ``Q_k = C_b^{i_p0}(t_k)`` (:mod:`.base_motion`); with the Earth's
rotation taken out, ``G_k = exp(-t_k Omega) Q_k`` and ``C_b^n(t_k) = A G_k``. Sums of ``Q_k``
weighted by ``[1, a_k, b_k]`` (``exp(-t Omega) = I - a Omega + b Omega^2``) are kept per second, so
the Earth axis ``Omega`` (from the attitude) enters only when the reference is formed.

**Bumps.** A bump is a lasting change of the base attitude within a few seconds. Each completed second
gives the mean attitude ``Qbar_s``; its rotation vector from the first second is a straight line for a
still base (the Earth's rotation about a fixed axis, the drift of the gyros over seconds), with
zero-mean sway and vibration about it. For every candidate second ``c`` a line plus a step at ``c`` is
fitted to the :data:`WINDOW_S` seconds before ``c - GAP_S`` and after ``c + GAP_S``; a step larger
than ``max(BUMP_MIN, BUMP_SIGMAS`` times its 1-sigma from the fit's residuals``)`` that is the largest
nearby is a bump. Sway makes the residuals, hence the threshold, large: under degrees of sway only
bumps far beyond the sway's own wander are told apart. The ramp is then located on the 0.1-s means of
``Q`` around ``c``, and the bump's rotation is what the gyros tracked across it,
``Lambda = G(t_after) G(t_before)^T`` (Earth's rotation removed once ``Omega`` is known): a 1-s span
of gyro random walk, not the seconds-long windows of the detector.

**Bumps under sway** (at the end of data, :meth:`BaseReference.close`): when the whole trace shows sway
(:mod:`.sway_steps`: periodogram peaks above their surroundings), the bumps are found again with the sway
modelled as sinusoids over the whole run, so the threshold is the noise's, not the sway's wander (a 30"
bump under a 36" sway: found; the local fits' limit there was 177"). Such a bump's ``Lambda`` is the
fitted lasting step (across the ramp the gyros also tracked the sway, which is no bump), and the
reference, the mean before the first bump, is the mean of all the carried data corrected by the sway
model's mean over the two spans (a mean over the first span alone would bring in the gyros' drift).
Provisional results before the end use the local fits.

**Reference.** Data after a bump are carried back to the attitude before it by ``Lambda^T`` (the
spec: "later data are carried over to it by the gyros"), and the reference is the chordal mean of
them all: ``P = polar(sum_j Lambda_j^T sum_{k in segment j} G_k)``, ``R = A P``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .earth import OMEGA_IE
from .median import median
from .rotations import (
    dcm_to_rotvec,
    dcm_to_rotvec_many,
    orthonormalize,
    orthonormalize_many,
    rotvec_to_dcm,
    skew,
)
from .sway_steps import SwayStep, find_sway_steps

__all__ = ["BUMP_MIN_RAD", "BUMP_SIGMAS", "GAP_S", "WINDOW_S", "BaseReference", "Bump", "MotionFigures"]

WINDOW_S = 10
"""Seconds of data each side of a candidate bump."""
GAP_S = 2
"""Seconds left out each side of a candidate bump (its ramp)."""
BUMP_MIN_RAD = math.radians(2.0 / 3600.0)
"""No step below 2" counts as a bump."""
BUMP_SIGMAS = 10.0
RAMP_MARGIN = 2
"""0.1-s means added on each side of a located ramp."""
OFFSET_QUANTUM_S = 1e-5
"""The encoder offset the bump detector compensates, rounded to this (s): the estimate moves by
microseconds as data come in, which turns the tracked trace by well under 1" where the table rate
changes (10 us at 12 deg/s: 0.4"), far below any bump threshold; rounded, the trace and the detector's
fits are kept from second to second instead of found again over the whole run."""


@dataclass(frozen=True)
class Bump:
    """A detected bump: ramp ``[t_before_s, t_after_s]`` (s since the alignment's first sample), the
    base attitudes ``Q`` (0.1-s means) on both sides, and the detector's step (rad, in ``i_p0``)."""

    t_before_s: float
    t_after_s: float
    Q_before: NDArray[np.float64]
    Q_after: NDArray[np.float64]
    step_rad: float
    step_rv: NDArray[np.float64] | None = None  # the lasting step of a bump found under sway (i_p0)

    def rotation(self, Om: NDArray[np.float64]) -> NDArray[np.float64]:
        """``Lambda = G(t_after) G(t_before)^T`` with ``G = exp(-t Omega) Q``; for a bump found under
        sway (:mod:`.sway_steps`) the fitted lasting step instead, ``E R(step) E^T`` with
        ``E = exp(-t_before Omega)``: across the ramp the gyros also tracked the sway, which is no bump."""
        if self.step_rv is not None:
            E = _earth_removed(self.t_before_s, np.eye(3), Om)
            S: NDArray[np.float64] = E @ rotvec_to_dcm(self.step_rv) @ E.T
            return S
        L: NDArray[np.float64] = _earth_removed(self.t_after_s, self.Q_after, Om) @ _earth_removed(
            self.t_before_s, self.Q_before, Om).T
        return L


@dataclass
class MotionFigures:
    """The base's motion over the alignment's data, about the reference (rad)."""

    rms_rad: float = 0.0  # rotation about the reference, RMS over the samples (sway and vibration)
    sway_rms_rad: float = 0.0  # of the 1-s means (sway band), after a straight line per segment
    vibration_rms_rad: float = 0.0  # within each second, RMS
    peak_rad: float = 0.0  # largest 1-s mean rotation (after the line) plus its within-second spread
    bumps: list[dict[str, float]] = field(default_factory=list)  # time_s, duration_s, size_arcsec
    bump_limit_rad: float = math.nan  # the median detection threshold: smaller lasting steps go unnoticed

    def as_dict(self) -> dict[str, float | list[dict[str, float]]]:
        arcsec = 180.0 / math.pi * 3600.0
        return {"rms_arcsec": self.rms_rad * arcsec, "sway_rms_arcsec": self.sway_rms_rad * arcsec,
                "vibration_rms_arcsec": self.vibration_rms_rad * arcsec,
                "peak_arcsec": self.peak_rad * arcsec, "bumps": [dict(b) for b in self.bumps],
                "bump_detection_limit_arcsec": self.bump_limit_rad * arcsec}


_Z = skew(np.array([0.0, 0.0, 1.0]))
_Line = tuple[float, NDArray[np.float64], NDArray[np.float64]]
"""A fitted line of rotation vectors: (t_mean, intercept, slope)."""
_Fits = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
              NDArray[np.float64]]
"""Fitted steps per candidate second: (steps (m, 3), their white-noise 1-sigmas (m,), and the lines before
them: t_means (m,), intercepts (m, 3), slopes (m, 3)); no fit: zeros, ``inf``."""
_Rows = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
"""A block of samples: times, attitudes ``Q`` and their weights (or encoder rates)."""


def _expand(S: NDArray[np.float64], Om: NDArray[np.float64], offset_s: float) -> NDArray[np.float64]:
    """``sum_k exp(-t_k Omega) Q_k Rz(d theta_dot_k)^T`` from sums (6, 3, 3) of ``Q`` weighted
    ``[1, a, b]`` and ``theta_dot [1, a, b]`` (first order in ``d theta_dot``)."""
    Om2 = Om @ Om
    out: NDArray[np.float64] = S[0] - Om @ S[1] + Om2 @ S[2] - offset_s * (S[3] - Om @ S[4] + Om2 @ S[5]) @ _Z
    return out


def _earth_removed(t: float, Q: NDArray[np.float64], Om: NDArray[np.float64]) -> NDArray[np.float64]:
    w = float(np.linalg.norm(Om[[2, 0, 1], [1, 2, 0]]))
    if w == 0.0:
        return Q
    a, b = math.sin(w * t) / w, (1.0 - math.cos(w * t)) / w**2
    G: NDArray[np.float64] = (np.eye(3) - a * Om + b * Om @ Om) @ Q
    return G


def _step_fits(t: NDArray[np.float64], rv: NDArray[np.float64], cs: NDArray[np.int64]) -> _Fits:
    """Line + step at each candidate second ``c`` of ``cs`` (K,), fitted to the rotation vectors ``rv``
    (m, 3) at the times ``t`` (m,) of the :data:`WINDOW_S` seconds before ``c - GAP_S`` and after
    ``c + GAP_S`` (truncated at the ends of the data): (steps (K, 3), their white-noise 1-sigmas (K,),
    and the line before each as t_means (K,), intercepts at the t_mean (K, 3), slopes (K, 3)); fewer
    than one second on a side or five in all: zeros and ``inf``.

    The least squares of ``[1, t - t_mean, 0 before | 1 after]`` in closed form, all candidates at once
    (windows of fixed size with 0/1 weights): a mean per side and the slope common to both, from the
    times and values centred per side; the step is the difference of the two lines at one time, its
    1-sigma ``sigma sqrt(1/n_before + 1/n_after + (tbar_after - tbar_before)^2 / Sxx)`` (the step's
    element of ``(H^T H)^-1``) with ``sigma^2`` the residuals' sum of squares over ``3 (n - 3)``."""
    m = len(t)
    k = np.arange(WINDOW_S)
    out = []
    for first in (cs[:, None] - GAP_S - WINDOW_S + k, cs[:, None] + GAP_S + k):  # before, after
        w = ((first >= 0) & (first < m)).astype(np.float64)
        i = np.clip(first, 0, m - 1)
        n = w.sum(axis=1)
        nn = np.maximum(n, 1.0)
        tt, y = t[i], rv[i]
        tbar = (w * tt).sum(axis=1) / nn
        ybar = (w[:, :, None] * y).sum(axis=1) / nn[:, None]
        x = w * (tt - tbar[:, None])
        dy = w[:, :, None] * (y - ybar[:, None])
        out.append((w, n, tt, tbar, ybar, x, dy))
    (wb, nb, tb, tbar_b, ybar_b, xb, dyb), (wa, na, ta, tbar_a, ybar_a, xa, dya) = out
    n = nb + na
    ok = (nb >= 1) & (na >= 1) & (n >= 5)
    sxx = np.where(ok, (xb**2).sum(axis=1) + (xa**2).sum(axis=1), 1.0)
    slope = ((xb[:, :, None] * dyb).sum(axis=1) + (xa[:, :, None] * dya).sum(axis=1)) / sxx[:, None]
    step = ybar_a - ybar_b - slope * (tbar_a - tbar_b)[:, None]
    t_mean = ((wb * tb).sum(axis=1) + (wa * ta).sum(axis=1)) / np.where(ok, n, 1.0)
    c0 = ybar_b + slope * (t_mean - tbar_b)[:, None]
    rss = ((dyb - xb[:, :, None] * slope[:, None]) ** 2).sum(axis=(1, 2)) + (
        (dya - xa[:, :, None] * slope[:, None]) ** 2).sum(axis=(1, 2))
    sigma = np.sqrt(rss / (3.0 * np.maximum(1.0, n - 3.0)))
    white = sigma * np.sqrt(1.0 / np.maximum(nb, 1.0) + 1.0 / np.maximum(na, 1.0)
                            + (tbar_a - tbar_b) ** 2 / sxx)
    bad = ~ok
    for a in (step, t_mean, c0, slope):
        a[bad] = 0.0
    white[bad] = np.inf
    return step, white, t_mean, c0, slope


class BaseReference:
    """Per-second sums of the base attitude, bump detection, the reference and the motion figures.

    Memory grows with the data: per second 135 numbers (the reference sums and the within-second
    spread's) and per 0.1 s four (the attitude trace that locates a bump's ramp), about 5 MB per hour of
    data."""

    def __init__(self) -> None:
        # per second: (6, 3, 3) sums of Q weighted [1, a, b] and theta_dot [1, a, b]
        self._sec: list[NDArray[np.float64]] = []
        self._sec_dev: list[NDArray[np.float64]] = []  # per second: (9, 3, 3) spread sums (_spread_sums)
        self._sec_n: list[float] = []  # the seconds' weights (s, ~1)
        self._sec_t: list[float] = []  # mean time of each second's samples
        self._sec_cs: list[NDArray[np.float64]] = []  # mean [cos, sin] of the encoder angle per second
        self._cur_s: int | None = None
        self._cur_ref: tuple[NDArray[np.float64], float] | None = None  # the open second's first Q and t
        self._cur_buf: list[tuple[NDArray[np.float64], ...]] = []  # the open second's rows
        self._t_before: float | None = None  # the last sample before the open second
        self._ten_t: list[float] = []  # per 0.1 s: mean time, sums [1, theta_dot] of Q, count
        self._ten_S: list[NDArray[np.float64]] = []
        self._ten_nn: list[int] = []
        self._ten_i: int | None = None
        self._ten_buf: list[_Rows] = []  # the open tenth's rows
        self._P0: NDArray[np.float64] | None = None
        self._bumps: list[Bump] = []
        self._bumps_at: tuple[int, float] | None = None  # (seconds, offset) the bump list was found from
        self._bump_limit = math.nan  # median detection threshold of the last search (rad)
        self._closed = False  # end of data: bumps are then looked for under a modelled sway too
        self._sway: SwayStep | None = None  # the sway model of the first bump found under sway
        # (offset, seconds, rotvecs (seconds, 3))
        self._rv_cache: tuple[float, int, NDArray[np.float64]] | None = None
        # the fits of the first seconds, as far as their windows are complete (for _rv_cache's offset)
        self._steps: _Fits | None = None

    # ------------------------------------------------------------------ input
    def add(self, t_s: NDArray[np.float64], Q: NDArray[np.float64], w3: NDArray[np.float64],
            theta_dot: NDArray[np.float64], cos_sin: NDArray[np.float64]) -> None:
        """Samples: times (s since the first sample), base attitudes ``Q`` (N, 3, 3), Earth weights
        ``[1, a, b]`` (N, 3), encoder rates (N,), ``[cos, sin]`` of the encoder angle (N, 2). A second's
        (and a tenth's) samples are summed at once when it closes, so the sums do not depend on how the
        samples were split into blocks."""
        if not len(t_s):
            return
        if self._P0 is None:
            self._P0 = orthonormalize(Q[0])
        sec = np.floor(t_s).astype(np.int64)
        ten = np.floor(t_s * 10.0).astype(np.int64)
        w6 = np.column_stack([w3, w3 * theta_dot[:, None]])
        self._add_tenths(t_s, Q, theta_dot, ten)
        runs = _runs(sec)
        # each sample's second's first sample (the spread's reference, _spread_terms)
        first = np.repeat(np.array([lo for lo, _ in runs]), [hi - lo for lo, hi in runs])
        Q_r, t_r = Q[first], t_s[first]
        ref = self._cur_ref
        goes_on = ref is not None and int(sec[0]) == self._cur_s  # the open second goes on
        if ref is not None and goes_on:
            Q_r[:runs[0][1]], t_r[:runs[0][1]] = ref
        U, f = _spread_terms(t_s, Q, theta_dot, Q_r, t_r)
        rows = (t_s, Q, w6, cos_sin, U, f)
        if goes_on:
            self._cur_buf.append(tuple(a[:runs[0][1]] for a in rows))
            runs = runs[1:]
            if not runs:
                return
        self._close_second(float(t_s[runs[0][0]]))
        lo, hi = runs[0][0], runs[-1][0]  # the seconds complete within the block: [lo, hi)
        if hi > lo:
            w = _time_weights(t_s[lo:hi], self._t_before, float(t_s[hi]))
            starts = np.array([a for a, _ in runs[:-1]]) - lo
            self._add_seconds(tuple(a[lo:hi] for a in rows), w, starts, Q_r[lo + starts])
            self._t_before = float(t_s[hi - 1])
        self._cur_s = int(sec[hi])
        self._cur_ref = (Q_r[hi].copy(), float(t_r[hi]))
        self._cur_buf = [tuple(a[hi:] for a in rows)]

    def _add_tenths(self, t: NDArray[np.float64], Q: NDArray[np.float64], d: NDArray[np.float64],
                    ten: NDArray[np.int64]) -> None:
        """The block's samples into their tenths (runs of equal ``ten``): the open tenth goes on or
        closes, the tenths complete within the block are summed at once, the last stays open."""
        n = len(t)
        starts = np.flatnonzero(np.concatenate([[True], ten[1:] != ten[:-1]]))
        lo = 0
        if self._ten_i is not None and int(ten[0]) == self._ten_i:  # the open tenth goes on
            lo = int(starts[1]) if len(starts) > 1 else n
            self._ten_buf.append((t[:lo], Q[:lo], d[:lo]))
            starts = starts[1:]
            if not len(starts):
                return
        self._close_tenth()
        last = int(starts[-1])
        if last > lo:
            m, nn, S = _tenth_sums(t[lo:last], Q[lo:last], d[lo:last], starts[:-1] - lo)
            self._ten_t.extend(m)
            self._ten_S.extend(S)
            self._ten_nn.extend(nn)
        self._ten_i = int(ten[last])
        self._ten_buf = [(t[last:], Q[last:], d[last:])]

    def _close_tenth(self) -> None:
        rows, self._ten_buf = self._ten_buf, []
        if not rows:
            return
        t = np.concatenate([r[0] for r in rows])
        Q = np.concatenate([r[1] for r in rows])
        d = np.concatenate([r[2] for r in rows])
        self._ten_t.append(float(t.mean()))
        self._ten_S.append(np.stack([Q.sum(axis=0), np.einsum("k,kij->ij", d, Q)]))
        self._ten_nn.append(len(t))

    def _open_second(self, t_next: float | None = None) -> tuple[NDArray[np.float64], ...]:
        """The open second's samples: times, ``Q``, their ``[1, a, b, theta_dot [1, a, b]]`` weights and
        the time each stands for (half the intervals to its neighbours; ``t_next``: the first sample
        after the second, None at the end of data)."""
        t = np.concatenate([r[0] for r in self._cur_buf])
        Q = np.concatenate([r[1] for r in self._cur_buf])
        w6 = np.concatenate([r[2] for r in self._cur_buf])
        return t, Q, w6, _time_weights(t, self._t_before, t_next)

    def _second_sums(self, t_next: float | None = None) -> tuple[NDArray[np.float64], float, float]:
        """(sums (6, 3, 3), their weight (s), mean time) of the second still open, each sample weighted by
        the time it stands for (:meth:`_open_second`): a lost or rejected sample is bridged by its
        neighbours, so the mean is the base's mean over time as the truth's over the sample instants of a
        complete run, not moved by a sample's absence (5 deg of sway over 36,000 samples: 0.5" per
        missing sample)."""
        if not self._cur_buf:
            return np.zeros((6, 3, 3)), 0.0, 0.0
        t, Q, w6, w = self._open_second(t_next)
        S = _group_outer_sums(w6 * w[:, None], Q.reshape(len(t), 9), np.zeros(1, dtype=np.intp))
        return S.reshape(6, 3, 3), float(w.sum()), float(t.mean())

    def _close_second(self, t_next: float | None = None) -> None:
        if not self._cur_buf:
            return
        rows, self._cur_buf = self._cur_buf, []
        block = tuple(np.concatenate([r[k] for r in rows]) for k in range(6))
        w = _time_weights(block[0], self._t_before, t_next)
        self._t_before = float(block[0][-1])
        assert self._cur_ref is not None
        self._add_seconds(block, w, np.zeros(1, dtype=np.intp), self._cur_ref[0][None])

    def _add_seconds(self, rows: tuple[NDArray[np.float64], ...], w: NDArray[np.float64],
                     starts: NDArray[np.intp], Q_r: NDArray[np.float64]) -> None:
        """Seconds closed: their samples ``rows`` (t, Q, [1, a, b, theta_dot [1, a, b]], [cos, sin], and
        the spread's terms U, f), the time each stands for ``w``, where each second starts and its first
        attitude. Every sum runs over a second's samples alone (``np.add.reduceat``,
        :func:`_group_outer_sums`), the same whether it closed alone or with others in a block, so the
        sums do not depend on the block split."""
        t, Q, w6, cs, U, f = rows
        count = np.diff(np.append(starts, len(t)))
        n = np.add.reduceat(w, starts)
        keep = n != 0.0  # (a second of no weight is left out, as it always was)
        S = _group_outer_sums(w6 * w[:, None], Q.reshape(len(t), 9), starts).reshape(-1, 6, 3, 3)
        W = f * w[:, None]
        dev = _spread_sums(_group_outer_sums(W, U, starts), np.add.reduceat(W, starts, axis=0), Q_r)
        t_mean = np.add.reduceat(t, starts) / count
        cs_mean = np.add.reduceat(cs, starts, axis=0) / count[:, None]
        for k in np.flatnonzero(keep).tolist():
            self._sec.append(S[k])
            self._sec_dev.append(dev[k])
            self._sec_n.append(float(n[k]))
            self._sec_t.append(float(t_mean[k]))
            self._sec_cs.append(cs_mean[k])

    def close(self) -> None:
        """End of data: the last partial second and tenth count, and the bumps are looked for again
        with the sway modelled (:mod:`.sway_steps`; once, where the local fits ran every second)."""
        self._close_tenth()
        self._close_second()
        self._closed = True
        self._bumps_at = None

    @property
    def seconds(self) -> int:
        """Completed seconds of data."""
        return len(self._sec)

    # ------------------------------------------------------------------ bumps
    @staticmethod
    def _mean_Q(S: NDArray[np.float64], n: float, offset_s: float) -> NDArray[np.float64]:
        """Mean attitude (in i_p0, Earth's rotation in it) from sums weighted ``1`` and ``theta_dot`` (the
        first and the middle of the per-second or per-tenth sums) with the encoder ``offset_s`` late:
        ``Q Rz(d theta_dot)^T ~ Q (I - d theta_dot [e_z x])``."""
        return orthonormalize((S[0] - offset_s * S[len(S) // 2] @ _Z) / n)

    def _first(self) -> NDArray[np.float64]:
        """``P0``: the first sample's attitude (set by the first :meth:`add`, before any second or tenth)."""
        if self._P0 is None:
            raise RuntimeError("BaseReference: no samples yet")
        return self._P0

    def _sec_rv(self, offset_s: float) -> NDArray[np.float64]:
        """Per second, the rotation vector of the mean attitude (:meth:`_mean_Q`) from the first
        sample's (m, 3); the seconds not yet converted all at once."""
        c = self._rv_cache
        if c is None or c[0] != offset_s:
            c = (offset_s, 0, np.zeros((0, 3)))
            self._steps = None
        rv, m = c[2], len(self._sec)
        if m > c[1]:
            S = np.array(self._sec[c[1]:])
            M = (S[:, 0] - offset_s * S[:, 3] @ _Z) / np.array(self._sec_n[c[1]:])[:, None, None]
            rv = np.concatenate([rv, dcm_to_rotvec_many(orthonormalize_many(M) @ self._first().T)])
        self._rv_cache = (offset_s, m, rv)
        return rv

    def bumps(self, offset_s: float = 0.0) -> list[Bump]:
        """The bumps in the data so far (found again whenever a second has been added), with the encoder
        ``offset_s`` late compensated first: a late encoder turns the tracked base wherever the table
        rate changes, which is no bump."""
        offset_s = round(float(offset_s) / OFFSET_QUANTUM_S) * OFFSET_QUANTUM_S
        key = (len(self._sec), offset_s)
        if self._bumps_at != key:
            self._bumps = self._find_bumps(offset_s)
            self._bumps_at = key
        return self._bumps

    def _find_bumps(self, offset_s: float) -> list[Bump]:
        rv = self._sec_rv(offset_s)
        m = len(rv)
        if m < 2 * GAP_S + 5:
            return []
        if self._closed:
            found = self._find_bumps_in_sway(rv, offset_s)
            if found is not None:
                return found
        steps, white, t_mean, c0, c1 = self._fits(rv)
        size = np.linalg.norm(steps, axis=1)
        scored = size[GAP_S + 1:m - GAP_S]
        robust = median(scored) if len(scored) else 0.0
        limit = np.maximum(max(BUMP_MIN_RAD, BUMP_SIGMAS * robust), BUMP_SIGMAS * white)
        judged = limit[GAP_S + 1:m - GAP_S]
        judged = judged[np.isfinite(judged)]
        self._bump_limit = median(judged) if len(judged) else math.nan
        out: list[Bump] = []
        last = -10**9
        for c in range(GAP_S + 1, m - GAP_S):
            if size[c] <= limit[c] or c <= last + 2 * GAP_S:
                continue
            if size[c] < size[max(0, c - GAP_S):c + GAP_S + 1].max():
                continue  # not the largest step about here
            out.append(self._locate(c, steps[c], (float(t_mean[c]), c0[c], c1[c]), offset_s))
            last = c
        return out

    def _find_bumps_in_sway(self, rv: NDArray[np.float64], offset_s: float) -> list[Bump] | None:
        """Bumps under a modelled sway (None when the trace shows no sway: the local fits apply)."""
        t = np.array(self._sec_t)
        steps, limit, freqs = find_sway_steps(t, np.array(rv), BUMP_MIN_RAD, BUMP_SIGMAS, margin=GAP_S + 1,
                                              drift=self._bias_drift())
        if not len(freqs):
            return None
        self._bump_limit = limit
        self._sway = steps[0] if steps else None
        out = []
        for st in steps:
            def baseline(tt: NDArray[np.float64], st_: SwayStep = st) -> NDArray[np.float64]:
                return st_.baseline_at(tt)
            b = self._locate(st.c, st.step, baseline, offset_s)
            out.append(Bump(b.t_before_s, b.t_after_s, b.Q_before, b.Q_after, b.step_rad, st.step.copy()))
        return out

    def _bias_drift(self) -> NDArray[np.float64]:
        """Per second, ``int cos(theta) dt`` and ``int sin(theta) dt`` from the start (m, 2): with ``t``,
        what constant gyro biases in the IMU frame add to the tracked trace, axis by axis (the table
        turns them about z; at rest they drift like the Earth's rotation, turning they average out, so
        where the table starts or stops the drift bends, which a single line takes for a step)."""
        cs = np.array(self._sec_cs) * np.array(self._sec_n)[:, None]
        return np.asarray(np.cumsum(cs, axis=0) - 0.5 * cs, dtype=np.float64)

    def _fits(self, rv: NDArray[np.float64]) -> _Fits:
        """The fits (:func:`_step_fits`) at every candidate second ``GAP_S < c < m - GAP_S`` of the
        seconds' rotation vectors ``rv`` (m, 3); those whose windows are complete (``c + GAP_S + WINDOW_S
        <= m``) are kept and not fitted again."""
        m = len(rv)
        kept = self._steps
        k = 0 if kept is None else len(kept[1])
        lo, hi = max(k, GAP_S + 1), m - GAP_S
        out: _Fits = (np.zeros((m, 3)), np.full(m, np.inf), np.zeros(m), np.zeros((m, 3)), np.zeros((m, 3)))
        if kept is not None:
            for a, b in zip(out, kept):
                a[:k] = b
        if hi > lo:
            base = max(0, lo - GAP_S - WINDOW_S)
            new = _step_fits(np.array(self._sec_t[base:m]), rv[base:], np.arange(lo - base, hi - base))
            for a, b in zip(out, new):
                a[lo:hi] = b
        done = m - GAP_S - WINDOW_S + 1  # both windows complete below this: those fits stay as they are
        if done > k:
            self._steps = (out[0][:done], out[1][:done], out[2][:done], out[3][:done], out[4][:done])
        return out

    def _locate(self, c: int, step: NDArray[np.float64],
                line: _Line | Callable[[NDArray[np.float64]], NDArray[np.float64]], offset_s: float) -> Bump:
        """The ramp on the 0.1-s means within ``c -+ (GAP_S + 1)``: from the last one before the
        attitude leaves the fitted line (10 % of the step along it) to the first one past 90 %, each
        widened by :data:`RAMP_MARGIN` means."""
        size = float(np.linalg.norm(step))
        u = step / size
        tt = np.array(self._ten_t)
        sel = np.flatnonzero((tt >= c - GAP_S - 1) & (tt < c + GAP_S + 1))
        if len(sel) < 4:
            k0 = max(0, c - GAP_S)
            k1 = min(len(self._sec) - 1, c + GAP_S)
            Qb = self._mean_Q(self._sec[k0], self._sec_n[k0], offset_s)
            Qa = self._mean_Q(self._sec[k1], self._sec_n[k1], offset_s)
            return Bump(self._sec_t[k0], self._sec_t[k1], Qb, Qa, size)
        t = tt[sel]
        # the tenths' mean attitudes (_mean_Q), all at once
        S = np.array([self._ten_S[i] for i in sel])
        nn = np.array([self._ten_nn[i] for i in sel], dtype=np.float64)
        Qs = orthonormalize_many((S[:, 0] - offset_s * S[:, 1] @ _Z) / nn[:, None, None])
        rv = dcm_to_rotvec_many(Qs @ self._first().T)
        if callable(line):
            base = line(t)
        else:
            t_mean, c0, c1 = line
            base = c0[None] + (t - t_mean)[:, None] * c1[None]
        prog = (rv - base) @ u / size
        above = np.flatnonzero(prog > 0.9)
        first_above = int(above[0]) if len(above) else len(t) - 1
        below = np.flatnonzero(prog[:first_above] < 0.1)
        i0 = max(0, (int(below[-1]) if len(below) else 0) - RAMP_MARGIN)
        i1 = min(len(t) - 1, max(first_above, i0 + 1) + RAMP_MARGIN)
        return Bump(float(t[i0]), float(t[i1]), Qs[i0].copy(), Qs[i1].copy(), size)

    # ------------------------------------------------------------------ output
    def _segments(self, bumps: list[Bump]) -> list[tuple[int, int]]:
        """Second index ranges between bumps (a bump's ramp second goes with the data before it)."""
        m = len(self._sec)
        cuts = [0] + [min(m, int(math.floor(b.t_before_s)) + 1) for b in bumps] + [m]
        return [(cuts[j], cuts[j + 1]) for j in range(len(cuts) - 1)]

    def carried(self, Om: NDArray[np.float64], offset_s: float = 0.0) -> list[NDArray[np.float64]]:
        """Per segment, the rotation that carries its attitudes back to before the first bump."""
        out, L = [np.eye(3)], np.eye(3)
        for b in self.bumps(offset_s):
            L = b.rotation(Om) @ L
            out.append(L)
        return out

    def reference(self, omega_ip0: NDArray[np.float64], offset_s: float = 0.0) -> NDArray[np.float64] | None:
        """``P``: the mean base attitude with the Earth's rotation removed, so that ``R = A P``."""
        S_open, n_open, _ = self._second_sums()
        if not self._sec and not n_open:
            return None
        Om = skew(np.asarray(omega_ip0, dtype=float))

        def expand(S: NDArray[np.float64]) -> NDArray[np.float64]:
            return _expand(S, Om, offset_s)

        total = np.zeros((3, 3))
        Ls = self.carried(Om, offset_s)
        for L, (lo, hi) in zip(Ls, self._segments(self.bumps(offset_s))):
            if hi > lo:
                total += L.T @ expand(np.sum(self._sec[lo:hi], axis=0))
        if n_open:  # the second not yet closed belongs to the last segment
            total += Ls[-1].T @ expand(S_open)
        P = orthonormalize(total)
        bumps = self.bumps(offset_s)
        if bumps and bumps[0].step_rv is not None and self._sway is not None and self._sec_t:
            # The reference is the mean before the first bump (the spec). The carried data after it
            # still sway, so their mean differs from that by the sway's mean over the two spans; the
            # sway model gives that difference without the gyros' drift (which a mean over the first
            # span alone would bring in).
            t0, t1 = self._sec_t[0] - 0.5, self._sec_t[-1] + 0.5
            d = self._sway.mean_over(t0, bumps[0].t_before_s) - self._sway.mean_over(t0, t1)
            E = _earth_removed(0.5 * (t0 + bumps[0].t_before_s), np.eye(3), Om)
            P = orthonormalize(E @ rotvec_to_dcm(d) @ E.T @ P)
        return P

    def figures(self, omega_ip0: NDArray[np.float64], offset_s: float = 0.0) -> MotionFigures:
        """Motion figures about the reference (see :class:`MotionFigures`)."""
        fig = MotionFigures()
        P = self.reference(omega_ip0, offset_s)
        if P is None or not self._sec:
            return fig
        Om = skew(np.asarray(omega_ip0, dtype=float))
        Ls = self.carried(Om, offset_s)
        bumps = self.bumps(offset_s)
        m = len(self._sec)
        S = np.array(self._sec)  # (m, 6, 3, 3)
        Om2 = Om @ Om
        E = S[:, 0] - Om @ S[:, 1] + Om2 @ S[:, 2] - offset_s * (S[:, 3] - Om @ S[:, 4] + Om2 @ S[:, 5]) @ _Z
        seg = np.zeros(m, dtype=np.int64)
        for j, (lo, hi) in enumerate(self._segments(bumps)):
            seg[lo:hi] = j
        LT = np.array([L.T for L in Ls])[seg]  # each second's carry-back
        w = np.array(self._sec_n, dtype=float)
        mean = LT @ E / w[:, None, None]
        Pm = orthonormalize_many(mean)
        sp = _spread(np.array(self._sec_dev), Om, offset_s, w)
        rv = dcm_to_rotvec_many(Pm @ P.T)
        fig.vibration_rms_rad = math.sqrt(float(np.average(sp, weights=w)))
        resid = np.zeros_like(rv)
        tt = np.array(self._sec_t[:len(rv)])
        for j in sorted(set(seg.tolist())):
            sel = seg == j
            if sel.sum() >= 3:
                H = np.column_stack([np.ones(sel.sum()), tt[sel] - tt[sel].mean()])
                coef, *_ = np.linalg.lstsq(H, rv[sel], rcond=None)
                resid[sel] = rv[sel] - H @ coef
        fig.sway_rms_rad = math.sqrt(float(np.average((resid**2).sum(axis=1), weights=w)))
        # About the reference, less the straight line per segment (the Earth's rotation about a slightly
        # wrong axis and the gyros' drift look like a slow steady turn, which no base makes for long).
        fig.rms_rad = math.hypot(fig.sway_rms_rad, fig.vibration_rms_rad)
        fig.peak_rad = float(np.max(np.linalg.norm(resid, axis=1) + np.sqrt(sp)))
        arcsec = 180.0 / math.pi * 3600.0
        fig.bumps = [{"time_s": b.t_before_s, "duration_s": b.t_after_s - b.t_before_s,
                      "size_arcsec": float(np.linalg.norm(dcm_to_rotvec(b.rotation(Om)))) * arcsec}
                     for b in bumps]
        fig.bump_limit_rad = self._bump_limit
        return fig


def _spread_terms(t: NDArray[np.float64], Q: NDArray[np.float64], theta_dot: NDArray[np.float64],
                  Q_r: NDArray[np.float64], t_r: NDArray[np.float64]
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per sample, the terms (:func:`_spread_sums` sums them) of its second's spread about its mean,
    relative to the second's first sample ``Q_r``, ``t_r`` (given per sample): ``U = [s, s s^T h, |s|^2 h]``
    (13) with ``s`` the axial vector of ``R - I = (Q - Q_r) Q_r^T`` and ``h = 1 / (1 + cos)``, so that
    ``R - I = [s x] + [s x]^2 h`` (Rodrigues, ``sin = |s|``, ``[s x]^2 = s s^T - |s|^2 I``), and the weights
    ``f = theta_dot^[0, 1, 2] [1, a, b]`` (9) with ``exp(-tau Omega) = I - a Omega + b Omega^2`` over
    ``tau = t - t_r`` (``b = 2 sin^2(w tau / 2) / w^2``).

    Every term is the small deviation itself, not a difference of numbers near 1, so the spread (1e-14
    rad^2 for a still base, where sums of ``Q`` resolve 1e-16) keeps its digits; and the attitudes' own
    round-off (orthonormal to 1e-16) stays out of it, where through the trace it would be 0.2 % of a
    0.04" vibration."""
    n = len(t)
    x = OMEGA_IE * (t - t_r)
    a = np.sin(x) / OMEGA_IE
    b = 2.0 * np.sin(0.5 * x) ** 2 / OMEGA_IE**2
    D = np.matmul(Q - Q_r, np.swapaxes(Q_r, 1, 2))
    sv = 0.5 * np.column_stack([D[:, 2, 1] - D[:, 1, 2], D[:, 0, 2] - D[:, 2, 0], D[:, 1, 0] - D[:, 0, 1]])
    s2 = np.einsum("ki,ki->k", sv, sv)
    half = 1.0 / (1.0 + np.sqrt(np.maximum(0.0, 1.0 - s2)))
    U = np.empty((n, 13))
    U[:, :3] = sv
    U[:, 3:12] = (sv[:, :, None] * sv[:, None, :]).reshape(n, 9) * half[:, None]
    U[:, 12] = s2 * half
    d2 = theta_dot * theta_dot
    f = np.column_stack([np.ones(n), a, b, theta_dot, theta_dot * a, theta_dot * b, d2, d2 * a, d2 * b])
    return U, f


def _spread_sums(M: NDArray[np.float64], W_sum: NDArray[np.float64], Q_r: NDArray[np.float64]
                 ) -> NDArray[np.float64]:
    """Seconds' sums (m, 9, 3, 3) for their spread (:func:`_spread`), from the sums over each second's
    samples of ``w f U^T`` (``M``, (m, 9, 13), :func:`_spread_terms`; ``w`` the time each sample stands
    for) and of ``w f`` (``W_sum``, (m, 9)), and each second's first attitude ``Q_r``: with
    ``R_k = Q_k Q_r^T`` and ``Z_r = Q_r [e_z x] Q_r^T``, ``sum w (R_k - I)``, ``sum w [a_k, b_k] R_k``, then
    ``sum w theta_dot [1, a_k, b_k] R_k Z_r`` and ``sum w theta_dot^2 [1, a_k, b_k] R_k Z_r^2 / 2``, the
    encoder offset's terms to second order (``Q_k Rz(d theta_dot)^T = R_k (I - d theta_dot Z_r +
    (d theta_dot)^2 Z_r^2 / 2) Q_r``: an offset of 0.3 us on a turning table is a 6e-8 rad turn, whose
    square is a 0.04" vibration's size)."""
    m = len(M)
    lin = _skew_many(M[:, :, :3].reshape(-1, 3)).reshape(m, 9, 3, 3)
    out: NDArray[np.float64] = M[:, :, 3:12].reshape(m, 9, 3, 3) + lin
    diag = -M[:, :, 12]  # -|s|^2 h, and for all but the first the terms of R_k, not R_k - I
    diag[:, 1:] += W_sum[:, 1:]
    out += diag[:, :, None, None] * np.eye(3)
    Zr = _skew_many(Q_r[:, :, 2])
    out[:, 3:6] = out[:, 3:6] @ Zr[:, None]
    out[:, 6:9] = out[:, 6:9] @ (0.5 * Zr @ Zr)[:, None]
    return out


def _skew_many(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``[v_k x]`` (N, 3, 3) of rows ``v`` (N, 3)."""
    K = np.zeros((len(v), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return K


def _spread(D: NDArray[np.float64], Om: NDArray[np.float64], offset_s: float, n: NDArray[np.float64]
            ) -> NDArray[np.float64]:
    """Per second, ``3 - tr(polar(M)^T M)`` of the mean ``M`` of ``exp(-t_k Omega) Q_k Rz(d theta_dot_k)^T``
    (Earth's rotation removed, the encoder ``d = offset_s`` late compensated): the mean square angle
    about the second's mean attitude (rad^2). From the sums ``D`` (m, 9, 3, 3) of :func:`_spread_sums`
    and the seconds' weights ``n``: ``M = U (I + Y) V`` with ``U``, ``V`` rotations and ``Y`` small, so
    with ``Z = Y + Y^T + Y^T Y``, ``M^T M = V^T (I + Z) V`` and
    ``3 - tr sqrt(I + Z) = -sum lambda / (1 + sqrt(1 + lambda))`` over the eigenvalues of ``Z``, without
    cancellation."""
    Om2 = Om @ Om

    def earth(j: int) -> NDArray[np.float64]:
        out: NDArray[np.float64] = D[:, j] - Om @ D[:, j + 1] + Om2 @ D[:, j + 2]
        return out

    Y = (D[:, 0] - Om @ D[:, 1] + Om2 @ D[:, 2] - offset_s * earth(3) + offset_s**2 * earth(6)
         ) / n[:, None, None]
    Yt = np.swapaxes(Y, 1, 2)
    lam = np.linalg.eigvalsh(Y + Yt + Yt @ Y)
    sp: NDArray[np.float64] = np.maximum(0.0, -(lam / (1.0 + np.sqrt(1.0 + lam))).sum(axis=1))
    return sp


def _time_weights(t: NDArray[np.float64], t_before: float | None, t_after: float | None
                  ) -> NDArray[np.float64]:
    """Half the intervals to each sample's neighbours (s); a missing neighbour at the ends of the data
    mirrors the interval on the other side (so a uniform run weighs every sample by its period)."""
    if len(t) == 1 and t_before is None and t_after is None:
        return np.ones(1)
    first = t_before if t_before is not None else 2 * t[0] - (t[1] if len(t) > 1 else t_after)
    prev = np.concatenate([[first], t[:-1]])
    nxt = np.concatenate([t[1:], [t_after if t_after is not None else 2 * t[-1] - prev[-1]]])
    w: NDArray[np.float64] = 0.5 * (nxt - prev)
    return w


def _tenth_sums(t: NDArray[np.float64], Q: NDArray[np.float64], d: NDArray[np.float64],
                starts: NDArray[np.intp]) -> tuple[list[float], list[int], list[NDArray[np.float64]]]:
    """Per group of consecutive samples (from ``starts`` on): mean time, count, ``[sum Q, sum d Q]``
    (2, 3, 3); bit for bit what :meth:`BaseReference._close_tenth` gives each group alone (``Q.sum(axis=0)``
    and the einsum add the samples one after the other, the mean is numpy's sum of the times over the
    count), groups of equal length at once."""
    n_g = len(starts)
    lens = np.diff(np.append(starts, len(t)))
    tm = np.empty(n_g)
    S = np.empty((n_g, 2, 9))
    Q9 = Q.reshape(len(t), 9)
    for sel, idx in _by_length(starts, len(t)):
        L = idx.shape[1]
        tm[sel] = t[idx].sum(axis=1) / L
        Qg = Q9[idx.T]  # (L, g, 9): the j-th sample of each group
        Pg = d[idx.T][:, :, None] * Qg
        s0, s1 = Qg[0].copy(), Pg[0].copy()
        for j in range(1, L):  # in sample order
            s0 += Qg[j]
            s1 += Pg[j]
        S[sel, 0], S[sel, 1] = s0, s1
    return tm.tolist(), lens.tolist(), list(S.reshape(n_g, 2, 3, 3))


def _group_outer_sums(X: NDArray[np.float64], Y: NDArray[np.float64], starts: NDArray[np.intp]
                      ) -> NDArray[np.float64]:
    """Per group of consecutive rows (from ``starts`` on), ``sum_k X_k^T Y_k`` (m, a, b) of rows ``X``
    (n, a) and ``Y`` (n, b): one matrix product per group, groups of equal length in one call. A group's
    sums are those of its rows alone, whatever other groups share the call (BLAS multiplies each matrix
    of the stack by itself), so they do not depend on how samples were split into blocks; a quarter of
    the time of forming every ``X_k Y_k^T`` and summing them in order."""
    out = np.empty((len(starts), X.shape[1], Y.shape[1]))
    for sel, idx in _by_length(starts, len(X)):
        out[sel] = np.matmul(np.swapaxes(X[idx], 1, 2), Y[idx])
    return out


def _by_length(starts: NDArray[np.intp], n: int) -> Iterator[tuple[NDArray[np.intp], NDArray[np.intp]]]:
    """The groups of consecutive rows (of ``n``, from ``starts`` on) by length: for each length, which
    groups have it and their rows' indexes (groups, length). (Lengths sorted by ``set``: ``np.unique``
    imports numpy.ma, 25 ms of a start.)"""
    lens = np.diff(np.append(starts, n))
    for L in sorted(set(lens.tolist())):
        sel = np.flatnonzero(lens == L)
        yield sel, starts[sel][:, None] + np.arange(L)


def _runs(idx: NDArray[np.int64]) -> list[tuple[int, int]]:
    """[lo, hi) ranges of equal consecutive values."""
    if not len(idx):
        return []
    starts = np.flatnonzero(np.concatenate([[True], idx[1:] != idx[:-1]]))
    ends = np.concatenate([starts[1:], [len(idx)]])
    return list(zip(starts.tolist(), ends.tolist()))

