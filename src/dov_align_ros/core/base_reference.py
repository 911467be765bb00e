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
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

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
_Step = tuple[NDArray[np.float64], float, _Line]
"""A fitted step at a second: (step, its white-noise 1-sigma, the line before it)."""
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


class BaseReference:
    """Per-second sums of the base attitude, bump detection, the reference and the motion figures.

    Memory grows with the data: per second 36 numbers (the reference sums) and per 0.1 s four (the
    attitude trace that locates a bump's ramp), about 1.6 MB per hour of data."""

    def __init__(self) -> None:
        # per second: (6, 3, 3) sums of Q weighted [1, a, b] and theta_dot [1, a, b]
        self._sec: list[NDArray[np.float64]] = []
        self._sec_n: list[float] = []  # the seconds' weights (s, ~1)
        self._sec_t: list[float] = []  # mean time of each second's samples
        self._sec_cs: list[NDArray[np.float64]] = []  # mean [cos, sin] of the encoder angle per second
        self._cur_s: int | None = None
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
        # (offset, seconds, rotvecs)
        self._rv_cache: tuple[float, int, list[NDArray[np.float64]]] | None = None
        # second -> _step_at, once its windows are complete (for _rv_cache's offset)
        self._steps: dict[int, _Step] = {}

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
        for lo, hi in _runs(sec):
            s = int(sec[lo])
            if self._cur_s is not None and s != self._cur_s:
                self._close_second(float(t_s[lo]))
            self._cur_s = s
            self._cur_buf.append((t_s[lo:hi], Q[lo:hi], w6[lo:hi], cos_sin[lo:hi]))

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

    def _second_sums(self, t_next: float | None = None) -> tuple[NDArray[np.float64], float, float]:
        """(sums (6, 3, 3), their weight (s), mean time) of the second still open, each sample weighted by
        the time it stands for (half the intervals to its neighbours; ``t_next``: the first sample after
        the second, None at the end of data): a lost or rejected sample is bridged by its neighbours, so
        the mean is the base's mean over time as the truth's over the sample instants of a complete run,
        not moved by a sample's absence (5 deg of sway over 36,000 samples: 0.5" per missing sample)."""
        if not self._cur_buf:
            return np.zeros((6, 3, 3)), 0.0, 0.0
        t = np.concatenate([r[0] for r in self._cur_buf])
        Q = np.concatenate([r[1] for r in self._cur_buf])
        w6 = np.concatenate([r[2] for r in self._cur_buf])
        w = _time_weights(t, self._t_before, t_next)
        return np.einsum("kw,kij->wij", w6 * w[:, None], Q), float(w.sum()), float(t.mean())

    def _close_second(self, t_next: float | None = None) -> None:
        S, n, t_mean = self._second_sums(t_next)
        if self._cur_buf:
            self._t_before = float(self._cur_buf[-1][0][-1])
            cs = np.concatenate([r[3] for r in self._cur_buf]).mean(axis=0)
        self._cur_buf = []
        if not n:
            return
        self._sec.append(S)
        self._sec_n.append(n)
        self._sec_t.append(t_mean)
        self._sec_cs.append(cs)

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

    def _sec_rv(self, offset_s: float) -> list[NDArray[np.float64]]:
        """Per second, the rotation vector of the mean attitude from the first sample's."""
        c = self._rv_cache
        if c is None or c[0] != offset_s:
            c = (offset_s, 0, [])
            self._steps = {}
        rv = c[2]
        for i in range(c[1], len(self._sec)):
            rv.append(dcm_to_rotvec(self._mean_Q(self._sec[i], self._sec_n[i], offset_s) @ self._first().T))
        self._rv_cache = (offset_s, len(self._sec), rv)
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
        steps = np.zeros((m, 3))
        white = np.full(m, np.inf)
        lines: dict[int, _Line] = {}
        for c in range(GAP_S + 1, m - GAP_S):
            got = self._steps.get(c)
            if got is None:
                got = self._step_at(c, rv)
                if c + GAP_S + WINDOW_S <= m:  # both windows complete: this fit stays as it is
                    self._steps[c] = got
            steps[c], white[c], lines[c] = got
        size = np.linalg.norm(steps, axis=1)
        scored = size[GAP_S + 1:m - GAP_S]
        robust = float(np.median(scored)) if len(scored) else 0.0
        limit = np.maximum(max(BUMP_MIN_RAD, BUMP_SIGMAS * robust), BUMP_SIGMAS * white)
        judged = limit[GAP_S + 1:m - GAP_S]
        judged = judged[np.isfinite(judged)]
        self._bump_limit = float(np.median(judged)) if len(judged) else math.nan
        out: list[Bump] = []
        last = -10**9
        for c in range(GAP_S + 1, m - GAP_S):
            if size[c] <= limit[c] or c <= last + 2 * GAP_S:
                continue
            if size[c] < size[max(0, c - GAP_S):c + GAP_S + 1].max():
                continue  # not the largest step about here
            out.append(self._locate(c, steps[c], lines[c], offset_s))
            last = c
        return out

    def _find_bumps_in_sway(self, rv: list[NDArray[np.float64]], offset_s: float) -> list[Bump] | None:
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

    def _step_at(self, c: int, rv: list[NDArray[np.float64]]) -> _Step:
        """(step, its white-noise 1-sigma, the line before it as (t_mean, intercept, slope)): line + step
        at second ``c`` fitted to the windows either side."""
        m = len(rv)
        left = list(range(max(0, c - GAP_S - WINDOW_S), max(0, c - GAP_S)))
        right = list(range(min(m, c + GAP_S), min(m, c + GAP_S + WINDOW_S)))
        idx = left + right
        if len(left) < 1 or len(right) < 1 or len(idx) < 5:
            return np.zeros(3), math.inf, (0.0, np.zeros(3), np.zeros(3))
        t = np.array([self._sec_t[i] for i in idx])
        t_mean = float(t.mean())
        H = np.column_stack([np.ones(len(idx)), t - t_mean, [0.0] * len(left) + [1.0] * len(right)])
        Y = np.array([rv[i] for i in idx])
        coef, *_ = np.linalg.lstsq(H, Y, rcond=None)
        res = Y - H @ coef
        sigma = math.sqrt(float((res**2).sum()) / (3 * max(1, len(idx) - 3)))
        return coef[2], sigma * math.sqrt(float(np.linalg.inv(H.T @ H)[2, 2])), (t_mean, coef[0], coef[1])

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
        Qs = [self._mean_Q(self._ten_S[i], self._ten_nn[i], offset_s) for i in sel]
        P0 = self._first()
        rv = np.array([dcm_to_rotvec(Q @ P0.T) for Q in Qs])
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
        return Bump(float(t[i0]), float(t[i1]), Qs[i0], Qs[i1], size)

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
        sp = np.maximum(0.0, 3.0 - np.einsum("kij,kij->k", Pm, mean))  # trace(Pm^T mean)
        rv = dcm_to_rotvec_many(Pm @ P.T)
        fig.vibration_rms_rad = math.sqrt(float(np.average(sp, weights=w)))
        resid = np.zeros_like(rv)
        tt = np.array(self._sec_t[:len(rv)])
        for j in np.unique(seg):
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
    for L in np.unique(lens).tolist():
        sel = np.flatnonzero(lens == L)
        idx = starts[sel][:, None] + np.arange(L)
        tm[sel] = t[idx].sum(axis=1) / L
        Qg = Q9[idx.T]  # (L, g, 9): the j-th sample of each group
        Pg = d[idx.T][:, :, None] * Qg
        s0, s1 = Qg[0].copy(), Pg[0].copy()
        for j in range(1, L):  # in sample order
            s0 += Qg[j]
            s1 += Pg[j]
        S[sel, 0], S[sel, 1] = s0, s1
    return tm.tolist(), lens.tolist(), list(S.reshape(n_g, 2, 3, 3))


def _runs(idx: NDArray[np.int64]) -> list[tuple[int, int]]:
    """[lo, hi) ranges of equal consecutive values."""
    if not len(idx):
        return []
    starts = np.flatnonzero(np.concatenate([[True], idx[1:] != idx[:-1]]))
    ends = np.concatenate([starts[1:], [len(idx)]])
    return list(zip(starts.tolist(), ends.tolist()))

