"""Bumps under sway: lasting steps of the base attitude told from a sway that is modelled, not
thresholded (beyond the paper; used by :mod:`.base_reference` for the final result).

The local line-plus-step fit of :mod:`.base_reference` takes the sway for noise, so its threshold is the
sway's wander: a 30" bump under a 36" sway at 8 s went unnoticed (detection limit 177"), and the reference
then included the data after it (the DOV 5.4"/10.1" off, reported valid). Sway is periodic, a bump is
not. Here the per-second attitude trace ``rv(t)`` (rotation vectors from the first sample, three axes)
is modelled over the whole run as

    rv(t) = c0 + c1 t + sum_k (a_k cos(2 pi f_k t) + b_k sin(2 pi f_k t)) + sum_j s_j H(t - t_j),

the sway frequencies ``f_k`` found as the peaks of the trace's periodogram (periods between
:data:`MIN_PERIOD_S` and :data:`MAX_PERIOD_S`, each at least :data:`PEAK_RATIO` times the spectrum's
level from half to twice its frequency, so that a random walk's red spectrum is no sway), re-found once
the steps are taken out. Steps are added greedily: for every candidate second the step's
least-squares size and its 1-sigma from the residuals are computed (all candidates at once through the
projection onto the model's complement), and the largest step beyond ``max(min_rad, sigmas x sigma)``
is kept; then the next, up to :data:`MAX_STEPS`. A sway whose amplitude or period drifts leaves residuals
that raise the 1-sigma, so it makes the detector less sensitive, not trigger-happy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .median import median

__all__ = ["MAX_PERIOD_S", "MIN_PERIOD_S", "PEAK_RATIO", "SwayStep", "find_sway_steps", "sway_frequencies"]

MIN_PERIOD_S = 2.5
MAX_PERIOD_S = 40.0
PEAK_RATIO = 50.0
"""A periodogram peak counts as sway when its power is this many times the spectrum's level about it."""
MAX_FREQS = 4
MAX_STEPS = 5
PAD = 8
"""Zero padding of the periodogram (frequency grid 1/(PAD T))."""


@dataclass(frozen=True)
class SwayStep:
    """A step found at second index ``c`` (it lies between the means ``c - 1`` and ``c``): its size
    (rad, rotation-vector components), its 1-sigma (rad, per component), and the model before it (line,
    sway and earlier steps: ``coef`` for :func:`_sinusoids` about ``t_center``, earlier steps at
    ``t_steps`` of sizes ``earlier``) that the ramp is located against."""

    c: int
    step: NDArray[np.float64]
    sigma: float
    freqs: NDArray[np.float64]
    coef: NDArray[np.float64]
    t_center: float
    t_steps: tuple[float, ...] = ()
    earlier: tuple[NDArray[np.float64], ...] = ()
    drift_t: NDArray[np.float64] | None = None  # the trace's times and its drift columns there, which
    drift: NDArray[np.float64] | None = None  # follow ``coef``'s line and sinusoids (interpolated)

    def mean_over(self, a: float, b: float) -> NDArray[np.float64]:
        """The sway part of the model (its sinusoids, not the line) averaged over ``[a, b]`` (rad, 3)."""
        out = np.zeros(3)
        if b <= a:
            return out
        for k, f in enumerate(self.freqs):
            w = 2 * math.pi * f
            mc = (math.sin(w * b) - math.sin(w * a)) / (w * (b - a))  # mean of cos
            ms = (math.cos(w * a) - math.cos(w * b)) / (w * (b - a))  # mean of sin
            out = out + mc * self.coef[2 + 2 * k] + ms * self.coef[3 + 2 * k]
        return out

    def baseline_at(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """The model without this step (and later ones) at times ``t``, (len(t), 3)."""
        H = _sinusoids(t, self.freqs, self.t_center)
        out: NDArray[np.float64] = H @ self.coef[:H.shape[1]]
        if self.drift is not None and self.drift_t is not None:
            D = np.column_stack([np.interp(t, self.drift_t, col) for col in self.drift.T])
            out = out + D @ self.coef[H.shape[1]:]
        for ts, s in zip(self.t_steps, self.earlier):
            out = out + (t >= ts)[:, None] * s[None]
        return out


def _sinusoids(t: NDArray[np.float64], freqs: NDArray[np.float64], t_center: float | None = None
               ) -> NDArray[np.float64]:
    tc = float(t.mean()) if t_center is None else t_center
    cols = [np.ones(len(t)), t - tc]
    for f in freqs:
        cols += [np.cos(2 * math.pi * f * t), np.sin(2 * math.pi * f * t)]
    return np.column_stack(cols)


def sway_frequencies(t: NDArray[np.float64], y: NDArray[np.float64], max_k: int = MAX_FREQS
                     ) -> NDArray[np.float64]:
    """Up to ``max_k`` sway frequencies (Hz) of the trace ``y`` (m, 3) at times ``t`` (s, about 1 s
    apart): one at a time, the highest periodogram peak (summed over the axes) of what the line and the
    sinusoids found so far leave, all frequencies then refined together (so that a peak's sidelobes are
    never taken for sway of their own)."""
    m = len(t)
    span = float(t[-1] - t[0]) if m > 1 else 0.0
    if m < 16 or span < 2 * MIN_PERIOD_S:
        return np.zeros(0)
    dt = span / (m - 1)
    n = PAD * m
    freq = np.fft.rfftfreq(n, dt)
    band = (freq >= 1.0 / MAX_PERIOD_S) & (freq <= 1.0 / MIN_PERIOD_S) & (freq >= 1.5 / span)
    if not band.any():
        return np.zeros(0)
    bin_hz = float(freq[1] - freq[0])
    found = np.zeros(0)
    for _ in range(max_k):
        H = _sinusoids(t, found)
        coef, *_ = np.linalg.lstsq(H, y, rcond=None)
        r = y - H @ coef
        power = (np.abs(np.fft.rfft(r, n=n, axis=0)) ** 2).sum(axis=1)
        p = np.where(band, power, 0.0)
        k = int(np.argmax(p))
        if p[k] <= 0.0 or p[k] <= PEAK_RATIO * _background(power, k, PAD):
            break
        off = 0.0
        if 0 < k < len(p) - 1 and p[k - 1] > 0 and p[k + 1] > 0:  # parabolic refinement of the peak
            a, b, c = math.log(p[k - 1]), math.log(p[k]), math.log(p[k + 1])
            den = a - 2 * b + c
            off = 0.5 * (a - c) / den if den < 0 else 0.0
        found = _refine(t, y, np.append(found, freq[k] + off * bin_hz), 2.0 * bin_hz)
    return found


def _background(power: NDArray[np.float64], k: int, cell: int) -> float:
    """The periodogram's level about bin ``k``: the median over half to twice its frequency, the peak's
    own cells (and first sidelobes) left out. A random walk's (or any smooth) spectrum is its own
    background; a sinusoid stands above it."""
    lo, hi = max(1, k // 2), min(len(power), 2 * k + 1)
    near = np.r_[lo:max(lo, k - 3 * cell), min(hi, k + 3 * cell + 1):hi]
    return median(power[near]) if len(near) >= 4 else median(power[1:])


def _rss(t: NDArray[np.float64], y: NDArray[np.float64], freqs: NDArray[np.float64]) -> float:
    H = _sinusoids(t, freqs)
    coef, *_ = np.linalg.lstsq(H, y, rcond=None)
    r = y - H @ coef
    return float((r * r).sum())


def _refine(t: NDArray[np.float64], y: NDArray[np.float64], freqs: NDArray[np.float64], cell: float
            ) -> NDArray[np.float64]:
    """The frequencies that fit ``y`` best, each searched (golden section) within a grid cell of its
    peak, the others held: a large sway leaves residuals of its amplitude times the frequency error."""
    f = freqs.copy()
    g = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(2):
        for k in range(len(f)):
            def cost(x: float, k: int = k) -> float:
                trial = f.copy()
                trial[k] = x
                return _rss(t, y, trial)
            a, b = f[k] - cell, f[k] + cell
            x1, x2 = b - g * (b - a), a + g * (b - a)
            c1, c2 = cost(x1), cost(x2)
            for _ in range(30):
                if c1 < c2:
                    b, x2, c2 = x2, x1, c1
                    x1 = b - g * (b - a)
                    c1 = cost(x1)
                else:
                    a, x1, c1 = x1, x2, c2
                    x2 = a + g * (b - a)
                    c2 = cost(x2)
            f[k] = 0.5 * (a + b)
    return np.array(sorted(f))


def _best_step(y: NDArray[np.float64], H: NDArray[np.float64], allowed: NDArray[np.bool_]
               ) -> tuple[int, NDArray[np.float64], float] | None:
    """The candidate row (a step from it on) among the ``allowed`` ones whose step explains most of
    ``y`` beside the model ``H``: (row, step, its 1-sigma per component from the residuals)."""
    m, p = H.shape
    if m - p - 1 < 3 or not allowed.any():
        return None
    Q, _ = np.linalg.qr(H)
    r = y - Q @ (Q.T @ y)  # residual of the model alone (m, 3)
    # the step column u_c = H(t - t_c) (ones from row c on) of every candidate, against the model's
    # complement: |u_c - Q Q^T u_c|^2 = (m - c) - |Q^T u_c|^2, and its product with r is sum_{i>=c} r_i
    G = np.cumsum(Q[::-1], axis=0)[::-1]  # row c: Q^T u_c
    R = np.cumsum(r[::-1], axis=0)[::-1]  # row c: u_c^T r
    c = np.flatnonzero(allowed)
    ss = (m - c) - np.einsum("ij,ij->i", G[c], G[c])
    ok = ss > 1e-9
    if not ok.any():
        return None
    proj = R[c]
    size = np.where(ok[:, None], proj / np.where(ok, ss, 1.0)[:, None], 0.0)
    gain = np.where(ok, np.einsum("ij,ij->i", proj, proj) / np.where(ok, ss, 1.0), 0.0)
    j = int(np.argmax(gain))
    rss = float((r * r).sum()) - float(gain[j])
    sigma_y = math.sqrt(max(rss, 0.0) / (3 * (m - p - 1)))
    return int(c[j]), size[j], sigma_y / math.sqrt(float(ss[j]))


def _design(t: NDArray[np.float64], freqs: NDArray[np.float64], t_center: float,
            at: list[float], drift: NDArray[np.float64]) -> NDArray[np.float64]:
    """Line, sinusoids, the drift columns (m, k) and a step at each time of ``at``."""
    return np.column_stack([_sinusoids(t, freqs, t_center), drift] + [(t > x).astype(float) for x in at])


def _drift_columns(t: NDArray[np.float64], drift: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """The columns of ``drift`` (m, k) that a line does not already hold (a column the line explains
    to within 1e-6 of its own size, as a bias's drift while the table never turns, is left out: it
    would make the fit singular)."""
    if drift is None or not drift.size:
        return np.zeros((len(t), 0))
    L = np.column_stack([np.ones(len(t)), t - t.mean()])
    coef, *_ = np.linalg.lstsq(L, drift, rcond=None)
    rest = drift - L @ coef
    keep = np.linalg.norm(rest, axis=0) > 1e-6 * np.maximum(np.linalg.norm(drift, axis=0), 1e-300)
    return np.asarray(drift[:, keep], dtype=np.float64)


def find_sway_steps(t: NDArray[np.float64], y: NDArray[np.float64], min_rad: float, sigmas: float,
                    margin: int = 2, drift: NDArray[np.float64] | None = None
                    ) -> tuple[list[SwayStep], float, NDArray[np.float64]]:
    """Steps of the trace ``y`` (m, 3) at times ``t`` under a modelled sway (module docstring), at least
    ``margin`` seconds from either end and from each other: (steps in time order, the detection threshold
    of the last search (rad), the sway frequencies). ``drift`` (m, k): more columns beside the line, such
    as a gyro bias's drift where the table starts turning. The two means either side of a step found
    hold its ramp and are left out of the fits after it. No sway found: no steps, threshold NaN (the
    caller's detector applies)."""
    freqs = sway_frequencies(t, y)
    if not len(freqs):
        return [], math.nan, freqs
    D = _drift_columns(t, drift)
    m = len(t)
    t_c = float(t.mean())
    use = np.ones(m, dtype=bool)
    at: list[float] = []  # step times (between two means)
    rows: list[int] = []
    limit = math.nan
    for _ in range(MAX_STEPS):
        idx = np.flatnonzero(use)
        allowed = (idx >= margin) & (idx < m - margin)
        for c in rows:
            allowed &= np.abs(idx - c) > margin
        got = _best_step(y[idx], _design(t[idx], freqs, t_c, at, D[idx]), allowed)
        if got is None:
            break
        k, step, sigma = got
        limit = max(min_rad, sigmas * sigma)
        if float(np.linalg.norm(step)) <= limit:
            break
        c = int(idx[k])
        rows.append(c)
        at.append(0.5 * float(t[c - 1] + t[c]))
        use[c - 1:c + 1] = False
        # the frequencies again with the steps taken out (a step leaks into the low frequencies)
        Hs = _design(t, np.zeros(0), t_c, at, np.zeros((m, 0)))
        coef, *_ = np.linalg.lstsq(Hs[use], y[use], rcond=None)
        freqs = sway_frequencies(t, y - Hs[:, 2:] @ coef[2:])
        if not len(freqs):
            break
    if not rows:
        return [], limit, freqs
    order = np.argsort(at)
    at = [at[i] for i in order]
    rows = [rows[i] for i in order]
    H = _design(t, freqs, t_c, at, D)
    coef, *_ = np.linalg.lstsq(H[use], y[use], rcond=None)
    r = y[use] - H[use] @ coef
    p = H.shape[1]
    sigma_y = math.sqrt(float((r * r).sum()) / (3 * max(1, int(use.sum()) - p)))
    cov = np.linalg.pinv(H[use].T @ H[use])
    n0 = p - len(at)
    out = []
    for j, c in enumerate(rows):
        sigma = sigma_y * math.sqrt(float(cov[n0 + j, n0 + j]))
        earlier = tuple(np.asarray(coef[n0 + i], dtype=np.float64) for i in range(j))
        out.append(SwayStep(c, np.asarray(coef[n0 + j], dtype=np.float64), sigma, freqs,
                            np.asarray(coef[:n0], dtype=np.float64), t_c, tuple(at[:j]), earlier,
                            t if D.shape[1] else None, D if D.shape[1] else None))
    return out, limit, freqs
