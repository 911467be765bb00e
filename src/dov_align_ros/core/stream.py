"""The one streaming path that the node and ``dov-align replay`` both drive: serialized messages in, a
result with its validity out.

    messages --> cdr (decode) --> Ingest (stamps, joints, epochs, pairing) --> values (non-finite,
             saturated) --> SampleScreen (single-sample outliers) --> gaps (bridged, or a restart past
             max_gap_s) --> GyroEncoderCheck + AlignmentPipeline --> result() --> health.assess

The adapters call :meth:`add_imu_cdr` / :meth:`add_joint_cdr` with the message bytes (or :meth:`add_imu` /
:meth:`add_joint` with decoded values), :meth:`process` and, at the end of data, :meth:`finish`.
Nothing here depends on how messages are grouped or interleaved; every count goes into one
:class:`~dov_align_ros.core.ingest.Counts` (:attr:`counts`, copied into ``result().stats``).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from .checks import GyroEncoderCheck
from .config import AlignmentConfig
from .gap_bridge import GapBridgeCheck
from .health import Evidence, assess
from .ingest import Counts, Ingest, Released
from .pipeline import AlignmentPipeline
from .result import AlignmentResult
from .screen import SampleScreen
from .units import ARCSEC, DPH, DPSH, UG

__all__ = ["AlignmentStream"]


class AlignmentStream:
    def __init__(self, cfg: AlignmentConfig | None = None, turntable_joint: str = "turntable",
                 hold_wall_s: float = 0.0, counts: Counts | None = None):
        """``counts``: carry on the counts of an earlier stream of the same run (the node's restart with
        new parameters)."""
        cfg = cfg or AlignmentConfig()
        self.cfg = cfg
        self.counts = counts if counts is not None else Counts()
        self.pipeline = AlignmentPipeline(cfg, self.counts)
        self.ingest = Ingest(self.counts, turntable_joint, cfg.turntable_timeout_s, cfg.max_gap_s,
                             hold_wall_s)
        vrw, arw = cfg.accel_vrw_ug_rthz * UG, cfg.gyro_arw_dpsh * DPSH
        self.screen = SampleScreen(vrw, arw)
        self.gyro_encoder = GyroEncoderCheck(arw, cfg.gyro_drift_sigma_dph * DPH)
        self.gap_bridge = GapBridgeCheck(arw, vrw, cfg.gap_factor)
        self._max_gap_ns = int(round(cfg.max_gap_s * 1e9))
        self._last_pushed: int | None = None  # stamp of the last sample pushed into this alignment
        self._last_usable: int | None = None  # of the last one with an angle and sane values
        self._deferred = Counts()  # counts of the samples after the last usable one (see _push_part)
        self.skipped_after_done = 0
        self.last_restart_reason = ""

    # ---------------------------------------------------------------- set-up
    def set_site(self, latitude_deg: float, longitude_deg: float, height_m: float) -> None:
        self.pipeline.set_site(latitude_deg, longitude_deg, height_m)

    def set_reference(self, q_bn_xyzw: Sequence[float] | np.ndarray) -> None:
        self.pipeline.set_reference(q_bn_xyzw)

    @property
    def site(self) -> tuple[float, float, float] | None:
        return self.pipeline.site

    @property
    def phase(self) -> str:
        return self.pipeline.phase

    # ---------------------------------------------------------------- input
    def add_imu_cdr(self, data: bytes | memoryview, recv_ns: int = 0, wall_s: float = 0.0,
                    payload: object = None, receive_stamps: bool = False) -> bool:
        """One serialized ``sensor_msgs/Imu``: :meth:`Ingest.add_imu_cdr`."""
        return self.ingest.add_imu_cdr(data, recv_ns, wall_s, payload, receive_stamps)

    def add_joint_cdr(self, data: bytes | memoryview, recv_ns: int = 0, receive_stamps: bool = False) -> bool:
        """One serialized ``sensor_msgs/JointState``: :meth:`Ingest.add_joint_cdr`."""
        return self.ingest.add_joint_cdr(data, recv_ns, receive_stamps)

    def add_cdr_batch(self, datas: Sequence[bytes | memoryview], recv_ns: Sequence[int],
                      is_imu: Sequence[bool]) -> None:
        """Serialized messages of both streams in arrival order: :meth:`Ingest.add_cdr_batch` (the same
        as :meth:`add_imu_cdr` / :meth:`add_joint_cdr` one by one)."""
        self.ingest.add_cdr_batch(datas, recv_ns, is_imu)

    def add_imu(self, stamp_ns: int, omega_p: Sequence[float], f_p: Sequence[float], frame_id: str = "",
                recv_ns: int = 0, wall_s: float = 0.0, payload: object = None) -> None:
        self.ingest.add_imu(stamp_ns, omega_p, f_p, frame_id, recv_ns, wall_s, payload)

    def add_joint(self, stamp_ns: int, names: Sequence[str], positions: Sequence[float],
                  recv_ns: int = 0) -> None:
        self.ingest.add_joint(stamp_ns, names, positions, recv_ns)

    def process(self, flush: bool = False, now_wall_s: float | None = None) -> list[Released]:
        """Pair what can be paired now, check it and run it through the pipeline; returns the released
        samples (the node publishes them as imu/data). ``now_wall_s``: see :meth:`Ingest.release`."""
        out = self.ingest.release(flush, now_wall_s)
        for rel in out:
            if rel.restart:
                self.restart(rel.restart)
            self._push(rel)
        return out

    def _values(self, w: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(finite, within the saturation limits) of samples."""
        cfg = self.cfg
        finite = np.isfinite(w).all(axis=1) & np.isfinite(f).all(axis=1)
        sane = (np.einsum("ij,ij->i", w, w) <= cfg.gyro_saturation_rps ** 2) \
            & (np.einsum("ij,ij->i", f, f) <= cfg.accel_saturation_mps2 ** 2)
        return finite, sane

    def _usable(self, rel: Released) -> np.ndarray:
        """Samples with an angle and sane values (the others are counted, not used)."""
        finite, sane = self._values(rel.omega_p, rel.f_p)
        usable: np.ndarray = ~rel.uncovered & finite & sane
        return usable

    def _push(self, rel: Released) -> None:
        """Count, screen, check and push the released samples, cut where the pipeline changes phase (see
        :meth:`AlignmentPipeline.push_limit`) and where a gap longer than ``max_gap_s`` between the
        samples used restarts the alignment: past ``done`` nothing is pushed or counted, so every count
        and check ends at the same sample whatever the arrival order and batch sizes."""
        usable = self._usable(rel)
        k, n = 0, len(rel)
        while k < n:
            m = self.pipeline.push_limit(rel.stamp_ns[k:])
            if m == 0:
                self.skipped_after_done += n - k
                return
            g = self._long_gap(rel.stamp_ns[k:k + m], usable[k:k + m])
            if g == 0:
                assert self._last_usable is not None  # a gap is measured from the last usable stamp
                step = int(rel.stamp_ns[k]) - int(self._last_usable)
                self.restart(f"gap of {step * 1e-9:.3f} s in the IMU stamps (longer than max_gap_s)")
                continue
            if g is not None:
                m = g
            self._push_part(rel, slice(k, k + m), usable[k:k + m])
            k += m

    def _long_gap(self, stamps: np.ndarray, usable: np.ndarray) -> int | None:
        """Index of the first usable sample more than ``max_gap_s`` after the previous usable one (and
        remember the last usable stamp of the part that will be pushed)."""
        idx = np.flatnonzero(usable)
        if not len(idx):
            return None
        t = stamps[idx]
        prev = np.concatenate([[t[0] if self._last_usable is None else self._last_usable], t[:-1]])
        far = np.flatnonzero(t - prev > self._max_gap_ns)
        if len(far) and far[0] == 0:
            return int(idx[0])  # 0: the restart is due now; else the samples before it first
        end = int(far[0]) if len(far) else len(idx)
        self._last_usable = int(t[end - 1])
        return int(idx[far[0]]) if len(far) else None

    def _push_part(self, rel: Released, sl: slice, usable: np.ndarray) -> None:
        """Count the samples of ``sl`` and push the usable ones. What is said about samples after the
        last usable one (a turntable pause, a run of bad values) waits in :attr:`_deferred` for the next
        usable sample, so it is counted in the alignment that sample belongs to (after a restart: the
        new one), like everything else attributed to the sample it precedes."""
        idx = np.flatnonzero(usable)
        end = int(idx[-1]) + 1 if len(idx) else 0
        if end:
            self.counts.absorb(self._deferred)
            self._deferred = Counts()
            self._tally(self.counts, rel, sl.start, sl.start + end)
        self._tally(self._deferred, rel, sl.start + end, sl.stop)
        if not len(idx):
            return
        if len(idx) < sl.stop - sl.start:
            stamps, w, f, th = (rel.stamp_ns[sl][idx], rel.omega_p[sl][idx], rel.f_p[sl][idx],
                                rel.theta[sl][idx])
        else:
            stamps, w, f, th = rel.stamp_ns[sl], rel.omega_p[sl], rel.f_p[sl], rel.theta[sl]
        c = self.counts
        sound, bad_a, bad_g = self.screen.check(stamps, w, f, th, self.ingest.nominal_dt)
        if bad_a.any():
            c.reject("outlier_accel", int(np.count_nonzero(bad_a)))
        if bad_g.any():
            c.reject("outlier_gyro", int(np.count_nonzero(bad_g)))
        if not sound.all():
            stamps, w, f, th = stamps[sound], w[sound], f[sound], th[sound]
            if not len(stamps):
                return
        self._count_gaps(stamps)
        self.gyro_encoder.add(stamps, w[:, 2], th)
        self.pipeline.push(stamps, w, f, th)
        if not self.gap_bridge.closed:
            done_ns = self.pipeline.end_stamp_ns  # once done: what came after the end is not the alignment's
            if done_ns is not None and stamps[-1] > done_ns:
                keep = stamps <= done_ns
                stamps, w, f, th = stamps[keep], w[keep], f[keep], th[keep]
            self.gap_bridge.add(stamps, w, f, th, self.ingest.nominal_ns)
            if done_ns is not None:
                self.gap_bridge.close(done_ns)

    def _tally(self, c: Counts, rel: Released, a: int, b: int) -> None:
        """Into ``c``: what the front end said about samples ``a:b`` of ``rel``, and those of them with
        bad values (non-finite, saturated)."""
        if b <= a:
            return
        sl = slice(a, b)
        c.lost += int(rel.lost[sl].sum())
        unc = rel.uncovered[sl]
        c.uncovered += int(np.count_nonzero(unc))
        c.no_encoder += int(np.count_nonzero(rel.no_encoder[sl]))
        c.frame_changes += int(np.count_nonzero(rel.frame_change[sl]))
        for reasons in rel.rejected[sl]:
            for why in reasons:
                c.reject(why)
        finite, sane = self._values(rel.omega_p[sl], rel.f_p[sl])
        if not (finite & sane | unc).all():
            if (~finite & ~unc).any():
                c.reject("nonfinite", int(np.count_nonzero(~finite & ~unc)))
            if (finite & ~sane & ~unc).any():
                c.reject("saturated", int(np.count_nonzero(finite & ~sane & ~unc)))

    def _count_gaps(self, stamps: np.ndarray) -> None:
        """Steps between the samples used longer than ``gap_factor`` nominal periods (bridged)."""
        nominal = self.ingest.nominal_ns
        prev = self._last_pushed
        self._last_pushed = int(stamps[-1])
        if nominal is None:
            return
        steps = np.diff(stamps) if prev is None else np.diff(np.concatenate([[prev], stamps]))
        self.counts.gaps += int(np.count_nonzero(steps > self.cfg.gap_factor * nominal))

    def finish(self) -> AlignmentResult:
        """End of data: decide every waiting sample, close the alignment, return the final result."""
        self.process(flush=True)
        if self.pipeline.phase != "done":  # what came after the last sample used, within the alignment
            self.counts.absorb(self._deferred)
            self._deferred = Counts()
        self.pipeline.finish()
        self.gap_bridge.close(self.pipeline.end_stamp_ns)
        return self.result()

    def restart(self, reason: str = "restart") -> None:
        """A new alignment: the pipeline, the checks and the alignment's counts start over; waiting
        samples go to the new one."""
        self.pipeline.restart()
        self.screen.reset()
        self.gyro_encoder.reset()
        self.gap_bridge.reset()
        self._last_pushed = self._last_usable = None  # (what is deferred goes to the new alignment)
        self.skipped_after_done = 0
        self.last_restart_reason = reason

    # ---------------------------------------------------------------- output
    def result(self) -> AlignmentResult:
        """The current (or final) result with its validity."""
        res = copy.copy(self.pipeline.result())
        res.stats = copy.deepcopy(self.counts)
        if res.phase != "done":
            res.stats.absorb(self._deferred)  # provisional: they belong to this alignment or the next
        ge = self.gyro_encoder.summary
        if res.phase == "done":
            ge = copy.deepcopy(ge)
            self.gyro_encoder.close_into(ge)  # the last, partial window counts at the end
        bridging = self.gap_bridge.summary()
        widen = bridging.lsq_sigma_rad()
        if widen > 0.0 and "lsq" in res.dov:  # the impulse the gaps took out of the sums (core.gap_bridge)
            e = res.dov["lsq"]
            wide = dataclasses.replace(e, eta_sigma_rad=math.hypot(e.eta_sigma_rad, widen),
                                       xi_sigma_rad=math.hypot(e.xi_sigma_rad, widen))
            res.dov = {**res.dov, "lsq": wide}
        assess(res, Evidence(res.stats, ge, window_end_s=ge.last_end_s, bridging=bridging),
               self.cfg.dov_estimator)
        res.checks = {
            "gyro_encoder_windows": ge.windows, "gyro_encoder_bad": ge.bad,
            "gyro_encoder_bad_turning": ge.bad_turning, "lsq_chi2_dof": res.lsq_chi2_dof,
            "lsq_lf_ratio": res.lsq_lf_ratio,
            "kalman_nis": res.kalman_nis, "heading_lsq_chi2_dof": res.heading_lsq_chi2_dof,
            "gaps_bridged": bridging.gaps, "bridging_error_arcsec": bridging.motion_rad / ARCSEC,
            "bridging_velocity_mps": bridging.velocity_mps, "gap_lsq_sigma_arcsec": widen / ARCSEC,
        }
        return res
