"""Input checks in front of the pipeline: nothing bad reaches the estimator, everything is counted.

Rules, applied per sample in stamp order:
- non-finite rate, specific force or angle: rejected (``nonfinite``);
- ``|omega| > gyro_saturation_rps`` or ``|f| > accel_saturation_mps2``: rejected (``saturated``);
- stamp equal to the last accepted one: rejected (``duplicate``);
- stamp earlier by less than ``BACKJUMP_RESTART_S``: rejected (``out_of_order``);
- stamp earlier by more (a bag loop, a restarted recorder): the alignment restarts;
- a step longer than ``gap_factor`` nominal periods is a gap: counted and bridged (the strapdown
  integrates over the longer interval); longer than ``max_gap_s``: the alignment restarts.
The nominal period is the median of the first intervals. A block is checked vectorised when it is
clean and per sample otherwise; both give the same decisions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["BACKJUMP_RESTART_S", "NOMINAL_FROM_INTERVALS", "GuardVerdict", "InputGuard", "InputStats"]

BACKJUMP_RESTART_S = 0.5
NOMINAL_FROM_INTERVALS = 10


@dataclass
class InputStats:
    """Counters reported on /diagnostics and in the replay JSON."""

    used: int = 0
    rejected: int = 0
    gaps: int = 0
    restarts: int = 0
    skipped: int = 0
    rejected_by_reason: dict[str, int] = field(default_factory=dict)

    def reject(self, reason: str, n: int = 1) -> None:
        self.rejected += n
        self.rejected_by_reason[reason] = self.rejected_by_reason.get(reason, 0) + n


@dataclass
class GuardVerdict:
    """Accepted samples of one pushed block, and whether a restart must happen before them."""

    accept: np.ndarray  # bool mask over the block
    restart_at: int | None = None  # index of the first sample of a new alignment
    restart_reason: str = ""


class InputGuard:
    def __init__(self, gyro_sat: float, accel_sat: float, gap_factor: float, max_gap_s: float):
        self.gyro_sat = gyro_sat
        self.accel_sat = accel_sat
        self.gap_factor = gap_factor
        self.max_gap_ns = int(max_gap_s * 1e9)
        self.reset()

    def reset(self) -> None:
        self.last_ns: int | None = None
        self._intervals: list[int] = []
        self.nominal_ns: int | None = None

    @property
    def nominal_dt(self) -> float | None:
        return None if self.nominal_ns is None else self.nominal_ns * 1e-9

    def check(self, stamp_ns: np.ndarray, w: np.ndarray, f: np.ndarray, theta: np.ndarray | None,
              stats: InputStats) -> GuardVerdict:
        """Decide per sample; updates the counters (rejects, gaps) but not ``used``."""
        finite = np.isfinite(w).all(axis=1) & np.isfinite(f).all(axis=1)
        if theta is not None:
            finite &= np.isfinite(theta)
        sane = finite & (np.einsum("ij,ij->i", w, w) <= self.gyro_sat**2) & (
            np.einsum("ij,ij->i", f, f) <= self.accel_sat**2)
        d = np.diff(stamp_ns)
        first_ok = self.last_ns is None or stamp_ns[0] > self.last_ns
        if sane.all() and first_ok and (d > 0).all() and self.nominal_ns is not None:
            steps = np.concatenate([[stamp_ns[0] - self.last_ns if self.last_ns is not None else 0], d])
            if (steps <= self.max_gap_ns).all():
                gap_limit = self.gap_factor * self.nominal_ns
                stats.gaps += int(np.count_nonzero(steps > gap_limit))
                self.last_ns = int(stamp_ns[-1])
                return GuardVerdict(np.ones(len(stamp_ns), dtype=bool))
        return self._check_each(stamp_ns, finite, sane, stats)

    def _check_each(self, stamp_ns, finite, sane, stats) -> GuardVerdict:
        accept = np.zeros(len(stamp_ns), dtype=bool)
        for k, t in enumerate(stamp_ns.tolist()):
            if not finite[k]:
                stats.reject("nonfinite")
                continue
            if not sane[k]:
                stats.reject("saturated")
                continue
            if self.last_ns is not None:
                step = t - self.last_ns
                if step == 0:
                    stats.reject("duplicate")
                    continue
                if step < 0:
                    if -step < BACKJUMP_RESTART_S * 1e9:
                        stats.reject("out_of_order")
                        continue
                    return self._restart(accept, k, t, "stamp jumped back")
                if step > self.max_gap_ns:
                    return self._restart(accept, k, t, f"gap of {step * 1e-9:.3f} s")
                self._learn(step)
                if self.nominal_ns is not None and step > self.gap_factor * self.nominal_ns:
                    stats.gaps += 1
            accept[k] = True
            self.last_ns = t
        return GuardVerdict(accept)

    def _restart(self, accept, k, t, reason) -> GuardVerdict:
        self.reset()
        self.last_ns = None
        return GuardVerdict(accept, restart_at=k, restart_reason=reason)

    def _learn(self, step: int) -> None:
        if self.nominal_ns is None:
            self._intervals.append(step)
            if len(self._intervals) >= NOMINAL_FROM_INTERVALS:
                self.nominal_ns = int(np.median(self._intervals))
