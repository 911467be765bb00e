"""How far the strapdown's attitude may be off across the gaps it bridged (beyond the paper: a base that
moves while samples are missing).

Over a gap of length ``T`` between two used samples ``a`` and ``b`` the strapdown (:mod:`.strapdown`)
integrates the trapezoid of the two bounding rates, ``(w_a + w_b) T / 2``. The true rotation is the
integral of the rate over the gap, so the attitude after it is off by

    e = int_a^b w dt - (w_a + w_b) T / 2,

``-w'' T^3 / 12`` for a smooth rate: nothing on a still base or a table turning at a steady rate,
hundreds of arcseconds for a 1-s gap in degrees of sway, tens of arcseconds for a single lost sample
under angular vibration at tens of hertz. The gyros cannot say what happened inside the gap, but the
samples either side of it can say what bridging a gap of that length does to this motion: every window
of ``T`` in the :func:`context_s` seconds before and after the gap is bridged in the same way against
the trapezoid of all its samples, and the RMS of those errors (norm of the vector) is the gap's
**bridging error** ``e_emp``. White rate noise alone gives, per axis,

    sigma_w^2 ((n - 1) dt^2 + (T - dt)^2 / 2),   sigma_w = ARW / sqrt(dt),  n = T / dt,

(the configured ARW, the nominal period ``dt``) for the three axes together ``e_noise``; what the base's
motion adds is ``e_emp^2 - e_noise^2``, summed over the gaps and clipped at zero only as a sum, so
the scatter of the empirical RMS about the noise (tens of percent for a short context) averages out over
many gaps instead of adding up: ``e_motion = sqrt(max(0, sum(e_emp^2 - e_noise^2)))``.

The accelerometers' specific force is bridged the same way (the Kalman filter's velocity, eq. 70's
measurement, integrates it): its **velocity bridging error** ``v_emp`` against ``v_noise`` from the
configured VRW. A sample sum (the least squares) bridges nothing but misses the gap's samples: under
linear vibration their integral does not cancel (a 1-s gap in 0.05 g at 10 Hz: up to ``A / (pi f)``,
0.015 m/s). Its size, the **missing impulse** ``J``, is the RMS integral of the horizontal (x/y) force
about its running mean over :data:`HIGH_PASS_S` over the same windows (slower motion, such as the
sway the moving-base fit follows, misses nothing from a sum), less white noise's ``VRW sqrt(2 T)``.
The fit's horizontal force is twice the mean of ``f cos(theta)`` over the ``T_data`` seconds, so the
DOV moves by up to ``2 J / (g T_data)``.

What each estimator does with it (measured, docs/moving-base.md "A gap during motion"):
- the Kalman filter runs on the strapdown's attitude and velocity: an attitude bridging error is a jump
  of its misalignment that it takes for the horizontal error the DOV comes from (a 0.5-s gap in the
  PSINS demo's sway: the Kalman DOV 17 sigma off, reported valid before this check), a velocity one a
  jump it takes for tilt (a 1-s gap in 0.05 g vibration: 31" off). :func:`.health.judge` spoils it when
  the attitude error exceeds its 1-sigma and twice the gyro noise's share, or the velocity error twice
  the accelerometer noise's share;
- the moving-base lsq refers the specific force and the reference to the same tracked attitude, so an
  attitude jump cancels between them to first order and what remains shows in its residuals, which its
  own check judges; the missing impulse widens its 1-sigma (in quadrature, :class:`.stream.AlignmentStream`),
  since it is a zero-mean disturbance of known size, not a model error.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .median import median
from .units import G_STANDARD

__all__ = ["BridgeSummary", "GapBridgeCheck", "context_s", "half_box", "noise_floor", "window_figures"]

CONTEXT_MIN_S = 2.0
CONTEXT_GAPS = 5.0
"""Seconds of data each side of a gap that judge it: ``max(CONTEXT_MIN_S, CONTEXT_GAPS T)``, at most
:data:`CONTEXT_MAX_S`."""
CONTEXT_MAX_S = 5.0
CONTEXT_MAX_SAMPLES = 600
"""A short gap's context is cut to this many samples either side (0.6 s at 1 kHz, still hundreds of
windows; the full 2 s at 100 Hz), so that a lossy 1-kHz stream costs no more per gap than a 100-Hz one."""
HIGH_PASS_S = 0.5
"""The missing impulse is taken about the force's running mean over this many seconds: motion slower than
that (sway, which the moving-base fit follows through the tracked attitude) misses nothing from a sum;
vibration (10 Hz and up) is kept."""


def context_s(T: float) -> float:
    """Seconds of data each side of a gap of ``T`` s that judge its bridging."""
    return min(CONTEXT_MAX_S, max(CONTEXT_MIN_S, CONTEXT_GAPS * T))


def _context_end(t_a: float, t_b: float) -> float:
    return t_b + context_s(t_b - t_a)


def _windows_valid(t: NDArray[np.float64], n: int, max_step: float) -> NDArray[np.bool_]:
    """Of the windows ``[i, i + n]`` of ``t``, those that contain no step longer than ``max_step``."""
    bad = np.concatenate([[0], np.cumsum(np.diff(t) > max_step)])
    return np.asarray(bad[n:] == bad[:-n])


def _window_integrals(t: NDArray[np.float64], x: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """Trapezoid integrals of ``x`` (N, m) over every window of ``n`` sample intervals."""
    incr = 0.5 * (x[1:] + x[:-1]) * np.diff(t)[:, None]
    integral = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(incr, axis=0)])
    return np.asarray(integral[n:] - integral[:-n])


def half_box(period_s: float) -> int:
    """Samples each side of the running mean over :data:`HIGH_PASS_S` at the sample period ``period_s``."""
    return max(1, int(round(0.5 * HIGH_PASS_S / period_s)))


def window_figures(t: NDArray[np.float64], w: NDArray[np.float64], f: NDArray[np.float64], n: int,
                   max_step: float = math.inf, box: int | None = None
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Over every window of ``n`` sample intervals of samples ``t`` (s) that holds no step longer than
    ``max_step``, the norms of: the bridging error of the rates ``w`` (N, 3) and of the force ``f``
    (N, 3), i.e. the trapezoid of the window's samples minus that of its two end samples alone; and the
    integral of the horizontal force ``f[:, :2]`` about its running mean over :data:`HIGH_PASS_S`
    (``box`` samples each side, default from the median step): what a gap of that length takes out of
    a sample sum, less what a fit that follows the slow motion (the tracked sway's tilt, a bias turning
    with the table) accounts for. All three integrated at once. Empty if there is no window."""
    m = len(t)
    if n < 1 or m < n + 1:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    h = half_box(median(np.diff(t))) if box is None else box
    S = np.concatenate([np.zeros((1, 2)), np.cumsum(f[:, :2], axis=0)])
    kk = np.arange(m)
    lo, hi = np.maximum(kk - h, 0), np.minimum(kk + h + 1, m)
    x = np.concatenate([w, f, f[:, :2] - (S[hi] - S[lo]) / (hi - lo)[:, None]], axis=1)
    win = _window_integrals(t, x, n)
    bridge = win[:, :6] - 0.5 * (x[n:, :6] + x[:-n, :6]) * (t[n:] - t[:-n])[:, None]
    ok = _windows_valid(t, n, max_step)
    if not ok.all():
        bridge, win = bridge[ok], win[ok]
    return _norms(bridge[:, :3]), _norms(bridge[:, 3:6]), _norms(win[:, 6:8])


def noise_floor(T: float, dt: float, arw_rad_rts: float) -> float:
    """The RMS bridging error (norm over three axes, rad) that white rate noise of ``arw_rad_rts``
    leaves across a gap of ``T`` s at the sample period ``dt`` s (module docstring)."""
    if dt <= 0.0 or T <= 0.0:
        return 0.0
    n = max(1.0, T / dt)
    var_axis = arw_rad_rts**2 / dt * ((n - 1.0) * dt * dt + 0.5 * (T - dt) ** 2)
    return math.sqrt(3.0 * var_axis)


@dataclass
class BridgeSummary:
    """The gaps bridged so far and what bridging them did (root sum of squares over the gaps)."""

    gaps: int = 0
    motion_rad: float = 0.0  # attitude: what the base's motion adds (gyros)
    noise_rad: float = 0.0  # attitude: what white rate noise alone would give
    velocity_mps: float = 0.0  # velocity in the strapdown's frame: what the motion adds (accelerometers)
    velocity_noise_mps: float = 0.0  # velocity: what white accelerometer noise alone would give
    impulse_mps: float = 0.0  # horizontal specific force missing from the sample sums (x/y, motion part)
    span_s: float = 0.0  # seconds of data the alignment has had
    worst: tuple[float, float, float] | None = None  # (time s, duration s, attitude error rad), worst gap

    def lsq_sigma_rad(self) -> float:
        """What the missing impulse does to a least-squares DOV on the table (module docstring): the
        fit's horizontal force is twice the sample mean of ``f cos(theta)``, so ``2 J / (g T)``."""
        if self.span_s <= 0.0:
            return 0.0
        return 2.0 * self.impulse_mps / (G_STANDARD * self.span_s)


@dataclass
class _Judged:
    """Sums over gaps: of ``rms^2 - noise^2`` per figure (not clipped per gap, so the noise's scatter
    averages out over many gaps), of ``noise^2``, and the worst gap."""

    rot2: float = 0.0
    noise2: float = 0.0
    vel2: float = 0.0
    vel_noise2: float = 0.0
    imp2: float = 0.0
    count: int = 0
    worst: tuple[float, float, float] | None = None  # (t_a, T, attitude error)

    def add(self, o: _Judged) -> None:
        self.rot2 += o.rot2
        self.noise2 += o.noise2
        self.vel2 += o.vel2
        self.vel_noise2 += o.vel_noise2
        self.imp2 += o.imp2
        self.count += o.count
        if o.worst is not None and (self.worst is None or o.worst[2] > self.worst[2]):
            self.worst = o.worst


KEEP_JUDGED_S = 2.0
"""Gaps judged within this many seconds of the latest sample keep their own figures: if the alignment's
end turns out to lie before the end of their context (the pipeline ends a step it had buffered), they are
judged again on the samples it used, so that the figures do not depend on how the samples came in."""


class _Prefix:
    """The recent samples, from which every gap's windows follow by differences of running sums taken
    over that gap's context alone (so that a figure depends on the context's samples only, not on where
    the recent samples happen to start): the trapezoid integrals of the rates and of the force, and the
    horizontal force about its running mean (:func:`window_figures`)."""

    def __init__(self, t: NDArray[np.float64], w: NDArray[np.float64], f: NDArray[np.float64],
                 max_step: float, period_s: float):
        self.t, self.w, self.f = t, w, f
        self.max_step = max_step
        self.half_box = half_box(period_s)

    def errors(self, t_a: float, t_b: float, k: float, n: int
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """:func:`window_figures` over the windows of ``n`` intervals within ``k`` s of the gap
        ``(t_a, t_b)``, on the context's samples alone."""
        i0 = int(np.searchsorted(self.t, t_a - k - 1e-9))
        i1 = int(np.searchsorted(self.t, t_b + k + 1e-9, side="right"))
        return window_figures(self.t[i0:i1], self.w[i0:i1], self.f[i0:i1], n, self.max_step, self.half_box)


def _norms(e: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray(np.sqrt(np.einsum("ij,ij->i", e, e)), dtype=np.float64)


class GapBridgeCheck:
    """Fed the samples the alignment uses (stamps ns, rates rad/s) in order; judges every gap longer
    than ``gap_factor`` nominal periods once the context after it is in (the rest at :meth:`close`)."""

    def __init__(self, arw_rad_rts: float, vrw_mps_rts: float, gap_factor: float):
        self.arw = float(arw_rad_rts)
        self.vrw = float(vrw_mps_rts)
        self.gap_factor = float(gap_factor)
        self.reset()

    def reset(self) -> None:
        self._t0: int | None = None
        # recent samples: t (s), rates (N, 3), specific force in b (N, 3)
        self._chunks: deque[tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]] = deque()
        self._pending: deque[tuple[float, float]] = deque()  # (t_a, t_b) of gaps not judged yet
        self._old = _Judged()  # gaps judged long enough ago
        self._recent_judged: deque[tuple[float, float, _Judged]] = deque()  # (t_a, t_b, figures)
        self._dt = math.nan
        self._span = 0.0
        self.closed = False

    def add(self, stamp_ns: NDArray[np.int64], w: NDArray[np.float64], f: NDArray[np.float64],
            theta: NDArray[np.float64], nominal_ns: int | None) -> None:
        """Samples in stamp order (the ones after the last call's): rates ``w`` rad/s and specific force
        ``f`` m/s^2 (N, 3) in p, the table angle ``theta`` rad; ``nominal_ns`` the sample period. The
        force is judged in the base frame, ``Rz(theta) f``, where a still base's is constant. Nothing
        after :meth:`close`."""
        if not len(stamp_ns) or nominal_ns is None or self.closed:
            return
        if self._t0 is None:
            self._t0 = int(stamp_ns[0])
        self._dt = nominal_ns * 1e-9
        t = np.asarray((stamp_ns - self._t0) * 1e-9, dtype=np.float64)
        w = np.asarray(w, dtype=np.float64)
        f = np.asarray(f, dtype=np.float64)
        th = np.asarray(theta, dtype=np.float64)
        c, sn = np.cos(th), np.sin(th)
        f = np.column_stack([c * f[:, 0] - sn * f[:, 1], sn * f[:, 0] + c * f[:, 1], f[:, 2]])
        self._span = float(t[-1])
        tt = t if not self._chunks else np.concatenate([[self._chunks[-1][0][-1]], t])
        steps = np.diff(tt)
        for c in np.flatnonzero(steps > self.gap_factor * self._dt).tolist():
            self._pending.append((float(tt[c]), float(tt[c + 1])))
        self._chunks.append((t, w, f))
        if self._pending and _context_end(*self._pending[0]) <= t[-1]:
            recent = self._recent()
            while self._pending and _context_end(*self._pending[0]) <= t[-1]:
                t_a, t_b = self._pending.popleft()
                self._recent_judged.append((t_a, t_b, self._score(t_a, t_b, recent)))
        while self._recent_judged and _context_end(*self._recent_judged[0][:2]) < t[-1] - KEEP_JUDGED_S:
            self._old.add(self._recent_judged.popleft()[2])
        keep_from = t[-1] - 2.0 * CONTEXT_MAX_S
        first = [g[0] for g in (self._recent_judged[0][:2] if self._recent_judged else None,
                                self._pending[0] if self._pending else None) if g is not None]
        if first:
            keep_from = min(keep_from, min(first) - CONTEXT_MAX_S)
        keep_from -= 1.0  # (a margin: a context's edge is found with a tolerance, chunks are dropped whole)
        while len(self._chunks) > 1 and self._chunks[0][0][-1] < keep_from:
            self._chunks.popleft()

    def _recent(self) -> _Prefix:
        c = self._chunks
        if len(c) == 1:
            return _Prefix(*c[0], self.gap_factor * self._dt, self._dt)
        return _Prefix(np.concatenate([x[0] for x in c]), np.concatenate([x[1] for x in c]),
                       np.concatenate([x[2] for x in c]), self.gap_factor * self._dt, self._dt)

    def _score(self, t_a: float, t_b: float, recent: _Prefix) -> _Judged:
        """The figures of the gap ``(t_a, t_b)`` from the ``recent`` samples within its context."""
        T = t_b - t_a
        n = max(1, int(round(T / self._dt)))
        noise = noise_floor(T, self._dt, self.arw)
        vel_noise = noise_floor(T, self._dt, self.vrw)
        k = min(context_s(T), max(CONTEXT_GAPS * T, CONTEXT_MAX_SAMPLES * self._dt))
        e_w, e_f, e_j = recent.errors(t_a, t_b, k, n)
        rot2 = _excess(e_w, noise)
        return _Judged(rot2, noise * noise, _excess(e_f, vel_noise), vel_noise * vel_noise,
                       _excess(e_j, math.sqrt(2.0 * T) * self.vrw), 1, (t_a, T, math.sqrt(max(0.0, rot2))))

    def close(self, end_ns: int | None = None) -> None:
        """End of the alignment's data (at the sample stamped ``end_ns`` when given: later ones are not
        the alignment's): the waiting gaps are judged with the context there is, and the recent ones
        whose context reached past the end again on the samples up to it."""
        if self.closed:
            return
        self.closed = True
        if self._t0 is None:
            return
        if end_ns is not None:
            end = (end_ns - self._t0) * 1e-9 + 1e-7
            chunks = [(t[t <= end], w[t <= end], f[t <= end]) for t, w, f in self._chunks]
            self._chunks = deque(c for c in chunks if len(c[0]))
            again = [(a, b) for a, b, _ in self._recent_judged if _context_end(a, b) > end and b <= end]
            kept = [(a, b, j) for a, b, j in self._recent_judged if _context_end(a, b) <= end]
            self._recent_judged = deque(kept)
            self._pending = deque([(a, b) for a, b in again] + [(a, b) for a, b in self._pending if b <= end])
            self._span = min(self._span, float(self._chunks[-1][0][-1])) if self._chunks else 0.0
        if self._pending and self._chunks:
            recent = self._recent()
            while self._pending:
                t_a, t_b = self._pending.popleft()
                self._recent_judged.append((t_a, t_b, self._score(t_a, t_b, recent)))

    def summary(self) -> BridgeSummary:
        """The gaps judged so far (a gap is judged once the context after it is in, or at :meth:`close`);
        reads the state, changes it not."""
        j = _Judged()
        j.add(self._old)
        for _, _, g in self._recent_judged:
            j.add(g)

        def root(x: float) -> float:
            return math.sqrt(max(0.0, x))

        return BridgeSummary(j.count, root(j.rot2), root(j.noise2), root(j.vel2), root(j.vel_noise2),
                             root(j.imp2), self._span, j.worst)


def _excess(e: NDArray[np.float64], noise: float) -> float:
    """Mean square of ``e`` less the noise's share (0 without any window: no context to judge by)."""
    return float(np.mean(e * e)) - noise * noise if len(e) else 0.0
