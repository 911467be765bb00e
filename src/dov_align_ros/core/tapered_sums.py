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

__all__ = ["BATCH_S", "MIN_BATCHES", "TAPER_S", "TaperedSums", "lf_variance_ratio", "taper_weight"]

TAPER_S = 2.0
BATCH_S = 10.0
MIN_BATCHES = 8
"""Fewer complete batches than this give no low-frequency ratio (the white chi-square serves)."""


def taper_weight(s: np.ndarray) -> np.ndarray:
    """Raised cosine ``(1 - cos(pi s / TAPER_S)) / 2`` for ``s`` in [0, TAPER_S] seconds from an end,
    1 beyond."""
    s = np.clip(np.asarray(s, dtype=float) / TAPER_S, 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(math.pi * s))


class TaperedSums:
    """Feed rows of per-sample terms with their times (s since the first sample, non-decreasing) and
    group ids (the filter step of each sample, non-decreasing); read :meth:`total` (end-tapered at the
    latest time) and :meth:`batches`. ``batch_cols``: the columns summed per batch (None: no batches).

    Rows are summed a whole group at a time, in group order, whatever blocks they came in: the sums are
    bit for bit the same for any split of the data (the node and ``dov-align replay`` agree exactly).
    """

    def __init__(self, width: int, batch_cols: np.ndarray | list[int] | None = None) -> None:
        self.width = int(width)
        self._committed = np.zeros(self.width)
        self._ring: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # closed groups: (t, rows, sum)
        self._open_g: int | None = None
        self._open: list[tuple[np.ndarray, np.ndarray]] = []
        self._t_last: float | None = None
        self._cols = None if batch_cols is None else np.asarray(batch_cols, dtype=np.int64)
        self._batch_rows: list[np.ndarray] = []  # completed batches: Hann-weighted column sums
        self._batch_w: list[tuple[float, float]] = []  # (sum w, sum w^2)
        self._cur_b: int | None = None
        self._cur = None if self._cols is None else np.zeros(len(self._cols))
        self._cur_w = [0.0, 0.0]

    def add(self, t_s: np.ndarray, rows: np.ndarray, groups: np.ndarray) -> None:
        t = np.asarray(t_s, dtype=float)
        if not len(t):
            return
        rows = np.asarray(rows, dtype=float)
        g = np.asarray(groups)
        starts = np.flatnonzero(np.concatenate([[True], g[1:] != g[:-1]]))
        ends = np.concatenate([starts[1:], [len(g)]])
        for lo, hi in zip(starts.tolist(), ends.tolist()):
            gi = int(g[lo])
            if self._open_g is not None and gi != self._open_g:
                self._close_group()
            self._open_g = gi
            self._open.append((t[lo:hi], rows[lo:hi]))
        self._t_last = float(t[-1])
        self._commit()

    def _close_group(self) -> None:
        if not self._open:
            return
        t = np.concatenate([a for a, _ in self._open])
        raw = np.concatenate([b for _, b in self._open])
        self._open = []
        rows = raw * taper_weight(t)[:, None]  # from the start
        self._ring.append((t, rows, rows.sum(axis=0)))
        if self._cols is not None:
            self._add_batches(t, raw[:, self._cols])

    def _commit(self) -> None:
        """Fold the closed groups ending TAPER_S or more before the latest sample into the sums."""
        limit = self._t_last - TAPER_S
        while self._ring and self._ring[0][0][-1] < limit:
            self._committed += self._ring.pop(0)[2]

    def total(self) -> np.ndarray:
        """The sums with both ends tapered (the end at the latest sample)."""
        out = self._committed.copy()
        for t, rows, _ in self._ring:
            out += taper_weight(self._t_last - t) @ rows
        if self._open:
            t = np.concatenate([a for a, _ in self._open])
            rows = np.concatenate([b for _, b in self._open]) * taper_weight(t)[:, None]
            out += taper_weight(self._t_last - t) @ rows
        return out

    # ------------------------------------------------------------------ batches
    def _add_batches(self, t: np.ndarray, rows: np.ndarray) -> None:
        """One closed group's rows into their Hann-weighted batches."""
        b = np.floor(t / BATCH_S).astype(np.int64)
        w = np.sin(math.pi * (t / BATCH_S - b)) ** 2
        starts = np.flatnonzero(np.concatenate([[True], b[1:] != b[:-1]]))
        ends = np.concatenate([starts[1:], [len(b)]])
        for lo, hi in zip(starts.tolist(), ends.tolist()):
            bi = int(b[lo])
            if self._cur_b is not None and bi != self._cur_b:
                self._close_batch()
            self._cur_b = bi
            self._cur = self._cur + w[lo:hi] @ rows[lo:hi]
            self._cur_w[0] += float(w[lo:hi].sum())
            self._cur_w[1] += float((w[lo:hi] ** 2).sum())

    def _close_batch(self) -> None:
        if self._cur_w[0] > 0.0:
            self._batch_rows.append(self._cur.copy())
            self._batch_w.append((self._cur_w[0], self._cur_w[1]))
        self._cur = np.zeros(len(self._cols))
        self._cur_w = [0.0, 0.0]

    def batches(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Completed batches: (column sums (B, k), sum of weights (B,), sum of squared weights (B,))."""
        if not self._batch_rows:
            k = 0 if self._cols is None else len(self._cols)
            return np.zeros((0, k)), np.zeros(0), np.zeros(0)
        w = np.array(self._batch_w)
        return np.array(self._batch_rows), w[:, 0], w[:, 1]


def lf_variance_ratio(batch_means: np.ndarray, sw: np.ndarray, sw2: np.ndarray, sample_sigma: float
                      ) -> float:
    """``rho``: the mean square of the weighted batch means of the residuals (B, m), each scaled to the
    variance a per-sample white noise would give it (``sum w^2 / (sum w)^2``), over ``sample_sigma^2``;
    NaN with fewer than :data:`MIN_BATCHES` batches."""
    if len(sw) < MIN_BATCHES or not sample_sigma > 0.0:
        return math.nan
    scale = sw2 / sw**2  # variance of a weighted mean of unit white noise
    z2 = batch_means**2 / scale[:, None]
    return float(z2.mean() / sample_sigma**2)
