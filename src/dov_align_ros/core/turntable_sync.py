"""Pairs IMU samples with the turntable angle, interpolated to each IMU stamp.

The turntable encoder may come at another rate than the IMU, late or not at all. An IMU sample is
released once a joint sample at or after its stamp exists (so it is interpolated), or when the
turntable stream is absent or stale for longer than ``timeout_s`` of IMU time (then the last angle
is held). Samples outside the joint stream's span (before its first sample, or held) take the
nearest angle and are counted in ``held``. The node and ``dov-align replay`` both feed
their messages through this class in arrival order, so the same data gives the same angles.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["SampleBatch", "TurntableSync"]


@dataclass
class SampleBatch:
    """IMU samples ready for the pipeline: stamps (N,) int64 ns, omega_p (N, 3), f_p (N, 3), theta (N,)."""

    stamp_ns: np.ndarray
    omega_p: np.ndarray
    f_p: np.ndarray
    theta: np.ndarray | None

    def __len__(self) -> int:
        return len(self.stamp_ns)


class TurntableSync:
    """Buffer IMU samples until the turntable angle at their stamp is known.

    ``expect_turntable``: True (a turntable stream exists: wait for it), False (static: release
    at once with ``theta=None``), None (decide: if no joint sample arrives within ``timeout_s`` of
    IMU time, the run is static). Buffers are plain lists, so feeding one message at a time is cheap.
    """

    def __init__(self, expect_turntable: bool | None = None, timeout_s: float = 1.0):
        self.expect = expect_turntable
        self.timeout_ns = int(timeout_s * 1e9)
        self.held = 0
        self._imu_t: list[int] = []
        self._imu_w: list = []
        self._imu_f: list = []
        self._jt: list[int] = []
        self._jtheta: list[float] = []
        self._j_last_theta_raw = math.nan
        self._j_offset = 0.0

    # -- input ---------------------------------------------------------------------------------
    def add_imu(self, stamp_ns, omega_p, f_p) -> None:
        """One sample (int, 3-vectors) or a block (arrays)."""
        if np.ndim(stamp_ns) == 0:
            self._imu_t.append(int(stamp_ns))
            self._imu_w.append(tuple(omega_p))
            self._imu_f.append(tuple(f_p))
            return
        t = np.asarray(stamp_ns, dtype=np.int64)
        self._imu_t.extend(t.tolist())
        self._imu_w.extend(map(tuple, np.asarray(omega_p, dtype=float).reshape(len(t), 3).tolist()))
        self._imu_f.extend(map(tuple, np.asarray(f_p, dtype=float).reshape(len(t), 3).tolist()))

    def add_joint(self, stamp_ns, theta) -> None:
        """Encoder samples (one or a block); angles are unwrapped, older stamps are ignored."""
        if np.ndim(stamp_ns) == 0:
            self._add_joint_one(int(stamp_ns), float(theta))
        else:
            for ti, raw in zip(np.asarray(stamp_ns, dtype=np.int64).tolist(),
                               np.asarray(theta, dtype=float).tolist()):
                self._add_joint_one(ti, raw)

    def _add_joint_one(self, t: int, raw: float) -> None:
        if not math.isfinite(raw) or (self._jt and t <= self._jt[-1]):
            return
        if math.isfinite(self._j_last_theta_raw):
            step = raw - self._j_last_theta_raw
            if step > math.pi:
                self._j_offset -= 2.0 * math.pi
            elif step < -math.pi:
                self._j_offset += 2.0 * math.pi
        self._j_last_theta_raw = raw
        self._jt.append(t)
        self._jtheta.append(raw + self._j_offset)
        if self.expect is None:
            self.expect = True

    def reset(self) -> None:
        """Forget everything (alignment restart)."""
        self.__init__(self.expect, self.timeout_ns / 1e9)

    # -- output --------------------------------------------------------------------------------
    def ready(self) -> SampleBatch | None:
        """Samples whose angle is known now (in stamp order as received), or None."""
        return self._release(flush=False)

    def flush(self) -> SampleBatch | None:
        """End of data: release everything, holding the last angle where needed."""
        return self._release(flush=True)

    def _release(self, flush: bool) -> SampleBatch | None:
        t = self._imu_t
        if not t:
            return None
        if self.expect is False:
            return self._emit(len(t), None)
        timed_out = t[-1] - t[0] >= self.timeout_ns
        if not self._jt:
            if not (flush or timed_out):
                return None
            if self.expect is None:
                self.expect = False
                return self._emit(len(t), None)
            self.held += len(t)
            return self._emit(len(t), np.zeros(len(t)))
        last_joint = self._jt[-1]
        if flush:
            n = len(t)
        else:
            # The leading run of covered samples; a stale stream releases everything by timeout.
            n = 0
            while n < len(t) and t[n] <= last_joint:
                n += 1
            if n < len(t) and t[-1] - max(last_joint, t[n]) >= self.timeout_ns:
                n = len(t)
        if n == 0:
            return None
        tn = np.array(t[:n], dtype=np.int64)
        j0 = max(0, bisect.bisect_right(self._jt, t[0]) - 1)
        j1 = min(len(self._jt), bisect.bisect_left(self._jt, t[n - 1]) + 1)
        jt = np.array(self._jt[j0:j1], dtype=np.int64)
        ref = int(jt[0])  # interpolate in ns relative to a joint stamp: exact in float64
        theta = np.interp((tn - ref).astype(float), (jt - ref).astype(float),
                          np.array(self._jtheta[j0:j1]))
        self.held += int(np.count_nonzero((tn > last_joint) | (tn < self._jt[0])))
        batch = self._emit(n, theta)
        # Keep the last joint sample at or before the released stamp: the next bracket needs it.
        keep = bisect.bisect_right(self._jt, int(tn[-1])) - 1
        if keep > 1000:
            del self._jt[:keep]
            del self._jtheta[:keep]
        return batch

    def _emit(self, n: int, theta: np.ndarray | None) -> SampleBatch:
        batch = SampleBatch(np.array(self._imu_t[:n], dtype=np.int64),
                            np.array(self._imu_w[:n], dtype=float).reshape(n, 3),
                            np.array(self._imu_f[:n], dtype=float).reshape(n, 3), theta)
        del self._imu_t[:n], self._imu_w[:n], self._imu_f[:n]
        return batch
