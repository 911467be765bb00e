"""Sums of per-sample least-squares terms with tapered ends, and tapered batch sums for the residuals'
low-frequency content (beyond the paper: vibration and other zero-mean motion of the base).

**Tapered ends.** A zero-mean acceleration with bounded velocity (vibration, the base's translational
motion) does not average out exactly over a finite run: its plain mean is ``(v(T) - v(0)) / T``, up
to 4 ug (0.9" of DOV) for 0.05 g at 10 Hz over 6 minutes. Weighting the samples with a raised cosine
over the first and last :data:`TAPER_S` seconds turns that into ``-int w' v dt / int w``, which is
``2 a / (w^2 tau T)`` for a sinusoid: 0.07 ug at 10 Hz. The cost on white noise is a few tenths of a
percent of variance. The start weight is known when a sample arrives; the end weight only once the
data stop, so the last :data:`TAPER_S` seconds of rows are kept and weighted when the sums are read.

**Residual spectrum near zero frequency.** The 1-sigma of an average is set by the noise's spectral
density at low frequency, not by the residuals' variance: a centi-g vibration is hundreds of times
the white noise per sample and still averages out. Rows are therefore also summed per batch of
:data:`BATCH_S` seconds under a Hann window (leakage from 10 Hz below 1e-6 of the amplitude); from the
weighted batch means of the residuals an estimator forms ``rho`` (:func:`lf_variance_ratio`): the
residuals' low-frequency variance per sample over the configured white noise, 1 for white noise.
Vibration leaves it at 1; a model error, a drift or wave-period motion of the base raise it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["BATCH_S", "MIN_BATCHES", "TAPER_S", "TaperedSums", "lf_variance_ratio", "taper_weight"]

TAPER_S = 2.0
BATCH_S = 10.0
MIN_BATCHES = 8
"""Fewer complete batches than this give no low-frequency ratio (the white chi-square serves)."""


def taper_weight(s: ArrayLike) -> NDArray[np.float64]:
    """Raised cosine ``(1 - cos(pi s / TAPER_S)) / 2`` for ``s`` in [0, TAPER_S] seconds from an end,
    1 beyond."""
    x = np.clip(np.asarray(s, dtype=float) / TAPER_S, 0.0, 1.0)
    w: NDArray[np.float64] = 0.5 * (1.0 - np.cos(math.pi * x))
    return w


class TaperedSums:
    """Feed rows of per-sample terms with their times (s since the first sample, non-decreasing) and
    group ids (the filter step of each sample, non-decreasing); read :meth:`total` (end-tapered at the
    latest time) and :meth:`batches`. ``batch_cols``: the columns summed per batch (None: no batches).

    Every group is summed from all its rows at once and the group sums are added in order, whatever
    blocks the rows came in: the sums are bit for bit the same for any split of the data (the node and
    ``dov-align replay`` agree exactly).
    """

    def __init__(self, width: int, batch_cols: np.ndarray | list[int] | None = None) -> None:
        self.width = int(width)
        self._committed = np.zeros(self.width)
        # closed groups not yet committed, per block: (times, start-tapered rows, group starts (row index),
        # group ends (time), group sums)
        self._ring: list[tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp],
                               NDArray[np.float64], NDArray[np.float64]]] = []
        self._open_g: int | None = None
        self._open_t = np.zeros(0)
        self._open_raw = np.zeros((0, self.width))
        self._t_last = 0.0  # the latest sample's time (nothing is read before the first)
        self._cols = None if batch_cols is None else np.asarray(batch_cols, dtype=np.int64)
        # the batch columns as runs of consecutive columns: (first, end, first column in the batch sums)
        self._col_runs: list[tuple[int, int, int]] | None = None
        if self._cols is not None:
            cuts = np.flatnonzero(np.diff(self._cols) != 1) + 1
            self._col_runs = [(int(r[0]), int(r[-1]) + 1, int(e)) for r, e in zip(
                np.split(self._cols, cuts), np.concatenate([[0], cuts]))]
        # batch index -> Hann-weighted column sums, w, w^2
        self._batch_sums: dict[int, NDArray[np.float64]] = {}
        self._batch_open: int | None = None

    def add(self, t_s: np.ndarray, rows: np.ndarray, groups: np.ndarray) -> None:
        t = np.asarray(t_s, dtype=float)
        if not len(t):
            return
        raw = np.asarray(rows, dtype=float)
        g = np.asarray(groups)
        if self._open_g is not None and g[0] == self._open_g:  # the open group goes on
            k = int(np.searchsorted(g, g[0], side="right"))  # where it ends in this block
            head_t = np.concatenate([self._open_t, t[:k]])
            head_raw = np.concatenate([self._open_raw, raw[:k]])
            if k == len(t):  # and on into the next block
                self._open_t, self._open_raw = head_t, head_raw
                self._t_last = float(t[-1])
                self._commit()
                return
            self._close(head_t, head_raw, np.full(len(head_t), self._open_g))
            t, raw, g = t[k:], raw[k:], g[k:]
        elif self._open_g is not None:
            self._close(self._open_t, self._open_raw, np.full(len(self._open_t), self._open_g))
        last = int(np.searchsorted(g, g[-1]))  # the last group may go on in the next block
        self._open_g = int(g[-1])
        self._open_t, self._open_raw = t[last:], raw[last:]
        if last:
            self._close(t[:last], raw[:last], g[:last])
        self._t_last = float(t[-1])
        self._commit()

    def _close(self, t: NDArray[np.float64], raw: NDArray[np.float64], g: np.ndarray) -> None:
        """Complete groups (whole, in order): their start-tapered sums into the ring, their rows into the
        batches. (Closing them in several calls, split between groups, gives the same sums.)"""
        starts = np.flatnonzero(np.concatenate([[True], g[1:] != g[:-1]]))
        w = taper_weight(t)  # from the start
        rows = raw if bool((w == 1.0).all()) else raw * w[:, None]  # all 1 past TAPER_S (x 1.0: exact)
        sums = np.add.reduceat(rows, starts, axis=0)
        ends = t[np.concatenate([starts[1:], [len(t)]]) - 1]
        self._ring.append((t, rows, starts, ends, sums))
        if self._cols is not None:
            self._add_batches(t, raw, g)

    def _commit(self) -> None:
        """Fold the closed groups ending TAPER_S or more before the latest sample into the sums, one group
        after the other."""
        limit = self._t_last - TAPER_S
        while self._ring:
            t, rows, starts, ends, sums = self._ring[0]
            k = int(np.searchsorted(ends, limit))  # groups ending before the limit
            if k:  # added one after the other (accumulate: sequential by definition)
                self._committed = np.add.accumulate(np.concatenate([self._committed[None], sums[:k]]),
                                                    axis=0)[-1].copy()
            if k < len(ends):
                cut = int(starts[k])
                self._ring[0] = (t[cut:], rows[cut:], starts[k:] - cut, ends[k:], sums[k:])
                break
            self._ring.pop(0)

    def total(self) -> NDArray[np.float64]:
        """The sums with both ends tapered (the end at the latest sample), group by group in order."""
        out: NDArray[np.float64] = self._committed.copy()
        for t, rows, starts, _, _ in self._ring:
            for gs in np.add.reduceat(rows * taper_weight(self._t_last - t)[:, None], starts, axis=0):
                out += gs
        if len(self._open_t):
            w = taper_weight(self._open_t) * taper_weight(self._t_last - self._open_t)
            out += np.add.reduceat(self._open_raw * w[:, None], [0], axis=0)[0]
        return out

    # ------------------------------------------------------------------ batches
    def _add_batches(self, t: NDArray[np.float64], raw: NDArray[np.float64], g: np.ndarray) -> None:
        """Complete groups' rows (the batch columns of ``raw``) into their Hann-weighted batches: per
        (group, batch) piece, then the pieces added in order."""
        assert self._cols is not None and self._col_runs is not None
        b = np.floor(t / BATCH_S).astype(np.int64)
        w = np.sin(math.pi * (t / BATCH_S - b)) ** 2
        key = np.concatenate([[True], (b[1:] != b[:-1]) | (g[1:] != g[:-1])])
        starts = np.flatnonzero(key)
        k = len(self._cols)
        ext = np.empty((k + 2, len(t))).T  # columns: rows * w, w, w^2 (each contiguous)
        for c0, c1, e0 in self._col_runs:
            np.multiply(raw[:, c0:c1], w[:, None], out=ext[:, e0:e0 + c1 - c0])
        ext[:, k] = w
        ext[:, k + 1] = w * w
        sums = np.add.reduceat(ext, starts, axis=0)
        bs = b[starts]
        runs = np.flatnonzero(np.concatenate([[True], bs[1:] != bs[:-1]])).tolist() + [len(bs)]
        for r0, r1 in zip(runs[:-1], runs[1:]):  # a batch's pieces, added in order to what it holds
            bi = int(bs[r0])
            acc = self._batch_sums.get(bi)
            seq = sums[r0:r1] if acc is None else np.concatenate([acc[None], sums[r0:r1]])
            self._batch_sums[bi] = np.add.accumulate(seq, axis=0)[-1].copy()
        self._batch_open = int(b[-1])

    def batches(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Completed batches (the one still filling left out): (column sums (B, k), sum of weights (B,),
        sum of squared weights (B,))."""
        done = [self._batch_sums[k] for k in sorted(self._batch_sums) if k != self._batch_open]
        k = 0 if self._cols is None else len(self._cols)
        if not done:
            return np.zeros((0, k)), np.zeros(0), np.zeros(0)
        arr = np.array(done)
        return arr[:, :k], arr[:, k], arr[:, k + 1]


def lf_variance_ratio(batch_means: NDArray[np.float64], sw: NDArray[np.float64], sw2: NDArray[np.float64],
                      sample_sigma: float) -> float:
    """``rho``: the mean square of the weighted batch means of the residuals (B, m), each scaled to the
    variance a per-sample white noise would give it (``sum w^2 / (sum w)^2``), over ``sample_sigma^2``;
    NaN with fewer than :data:`MIN_BATCHES` batches."""
    if len(sw) < MIN_BATCHES or not sample_sigma > 0.0:
        return math.nan
    scale = sw2 / sw**2  # variance of a weighted mean of unit white noise
    z2 = batch_means**2 / scale[:, None]
    return float(z2.mean() / sample_sigma**2)
