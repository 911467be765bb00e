"""Pairs IMU samples with the turntable angle, interpolated to each IMU stamp.

The turntable encoder may come at another rate than the IMU, late or not at all. An IMU sample is
released once a joint sample at or after its stamp exists (so it is interpolated), or when the
turntable stream is absent or stale for longer than ``timeout_s`` of IMU time (then the last angle
is held). Samples outside the joint stream's span (before its first sample, or held) take the
nearest angle and are counted in ``held``. The node and ``dov-align replay`` both feed
their messages through this class in arrival order, so the same data gives the same angles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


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
    IMU time, the run is static).
    """

    def __init__(self, expect_turntable: bool | None = None, timeout_s: float = 1.0):
        self.expect = expect_turntable
        self.timeout_ns = int(timeout_s * 1e9)
        self.held = 0
        self._imu_t: list[np.ndarray] = []
        self._imu_w: list[np.ndarray] = []
        self._imu_f: list[np.ndarray] = []
        self._jt = np.empty(0, dtype=np.int64)
        self._jtheta = np.empty(0)
        self._j_last_theta_raw = math.nan
        self._j_offset = 0.0

    # -- input ---------------------------------------------------------------------------------
    def add_imu(self, stamp_ns, omega_p, f_p) -> None:
        """One sample (int, 3-vectors) or a block (arrays)."""
        t = np.atleast_1d(np.asarray(stamp_ns, dtype=np.int64))
        self._imu_t.append(t)
        self._imu_w.append(np.asarray(omega_p, dtype=float).reshape(len(t), 3))
        self._imu_f.append(np.asarray(f_p, dtype=float).reshape(len(t), 3))

    def add_joint(self, stamp_ns, theta) -> None:
        """Encoder samples (one or a block); angles are unwrapped, older stamps are ignored."""
        t = np.atleast_1d(np.asarray(stamp_ns, dtype=np.int64))
        th = np.atleast_1d(np.asarray(theta, dtype=float))
        keep_t, keep_th = [], []
        last_t = self._jt[-1] if len(self._jt) else None
        for ti, raw in zip(t.tolist(), th.tolist()):
            if not math.isfinite(raw) or (last_t is not None and ti <= last_t):
                continue
            if math.isfinite(self._j_last_theta_raw):
                step = raw - self._j_last_theta_raw
                if step > math.pi:
                    self._j_offset -= 2.0 * math.pi
                elif step < -math.pi:
                    self._j_offset += 2.0 * math.pi
            self._j_last_theta_raw = raw
            keep_t.append(ti)
            keep_th.append(raw + self._j_offset)
            last_t = ti
        if keep_t:
            self._jt = np.concatenate([self._jt, np.array(keep_t, dtype=np.int64)])
            self._jtheta = np.concatenate([self._jtheta, np.array(keep_th)])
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
        if not self._imu_t:
            return None
        if not flush and self.expect is not False and self._nothing_to_release():
            return None
        t = np.concatenate(self._imu_t) if len(self._imu_t) > 1 else self._imu_t[0]
        w = np.concatenate(self._imu_w) if len(self._imu_w) > 1 else self._imu_w[0]
        f = np.concatenate(self._imu_f) if len(self._imu_f) > 1 else self._imu_f[0]
        if self.expect is False:
            return self._emit(t, w, f, None, len(t))
        n_joint = len(self._jt)
        newest_imu = int(t.max())
        if n_joint == 0:
            if not (flush or newest_imu - int(t[0]) >= self.timeout_ns):
                return self._keep(t, w, f, 0)
            if self.expect is None:
                self.expect = False
                return self._emit(t, w, f, None, len(t))
            self.held += len(t)
            return self._emit(t, w, f, np.zeros(len(t)), len(t))
        last_joint = int(self._jt[-1])
        covered = t <= last_joint
        if flush:
            n = len(t)
        else:
            # Release the leading run of covered samples; a stale stream releases by timeout.
            n = len(t) if covered.all() else int(np.argmin(covered))
            if n < len(t) and newest_imu - max(last_joint, int(t[n])) >= self.timeout_ns:
                n = len(t)
        if n == 0:
            return self._keep(t, w, f, 0)
        ref = int(self._jt[0])  # interpolate in ns relative to a joint stamp: exact in float64
        theta = np.interp((t[:n] - ref).astype(float), (self._jt - ref).astype(float), self._jtheta)
        self.held += int(np.count_nonzero((t[:n] > last_joint) | (t[:n] < int(self._jt[0]))))
        batch = self._emit(t, w, f, theta, n)
        self._trim_joints(int(t[n - 1]))
        return batch

    def _nothing_to_release(self) -> bool:
        """Cheap test before concatenating the buffer: the oldest pending sample is not covered by
        the joint stream and has not timed out."""
        oldest = int(self._imu_t[0][0])
        newest = int(self._imu_t[-1][-1])
        if len(self._jt):
            last_joint = int(self._jt[-1])
            return oldest > last_joint and newest - max(last_joint, oldest) < self.timeout_ns
        return newest - oldest < self.timeout_ns

    def _emit(self, t, w, f, theta, n) -> SampleBatch:
        batch = SampleBatch(t[:n], w[:n], f[:n], theta)
        self._keep(t, w, f, n)
        return batch

    def _keep(self, t, w, f, n) -> None:
        if n >= len(t):
            self._imu_t, self._imu_w, self._imu_f = [], [], []
        else:
            self._imu_t, self._imu_w, self._imu_f = [t[n:]], [w[n:]], [f[n:]]
        return None

    def _trim_joints(self, released_up_to_ns: int) -> None:
        # Keep the last joint sample at or before the released stamp: the next bracket needs it.
        idx = int(np.searchsorted(self._jt, released_up_to_ns, side="right")) - 1
        if idx > 1000:
            self._jt = self._jt[idx:]
            self._jtheta = self._jtheta[idx:]
