"""The one streaming path that the node and ``dov-align replay`` both drive: messages in, a result with
its validity out.

    messages --> Ingest (stamps, joints, epochs, pairing)  --> SampleScreen (single-sample outliers)
             --> GyroEncoderCheck + AlignmentPipeline       --> result() --> health.assess (validity)

The adapters only decode messages and call :meth:`add_imu`, :meth:`add_joint`, :meth:`process` and,
at the end of data, :meth:`finish`. Nothing here depends on how messages are grouped or interleaved.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .checks import GyroEncoderCheck
from .config import AlignmentConfig
from .health import Evidence, assess
from .ingest import Ingest, Released
from .pipeline import AlignmentPipeline
from .result import AlignmentResult
from .screen import SampleScreen
from .units import DPH, DPSH, UG

__all__ = ["AlignmentStream", "SampleEvidence"]


@dataclass
class SampleEvidence:
    """What the front end saw of the samples pushed into the current alignment (up to ``done``)."""

    held: int = 0
    no_encoder: int = 0
    lost: int = 0
    frame_changes: int = 0
    rejected: dict[str, int] = field(default_factory=dict)


class AlignmentStream:
    def __init__(self, cfg: AlignmentConfig | None = None, turntable_joint: str = "turntable",
                 hold_wall_s: float = 0.0):
        cfg = cfg or AlignmentConfig()
        self.cfg = cfg
        self.pipeline = AlignmentPipeline(cfg)
        self.ingest = Ingest(turntable_joint, cfg.turntable_timeout_s, cfg.max_gap_s, hold_wall_s)
        vrw, arw = cfg.accel_vrw_ug_rthz * UG, cfg.gyro_arw_dpsh * DPSH
        self.screen = SampleScreen(vrw, arw)
        self.gyro_encoder = GyroEncoderCheck(arw, cfg.gyro_drift_sigma_dph * DPH)
        self.evidence = SampleEvidence()
        self.skipped_after_done = 0
        self.last_restart_reason = ""

    # ---------------------------------------------------------------- set-up
    def set_site(self, latitude_deg: float, longitude_deg: float, height_m: float) -> None:
        self.pipeline.set_site(latitude_deg, longitude_deg, height_m)

    def set_reference(self, q_bn_xyzw) -> None:
        self.pipeline.set_reference(q_bn_xyzw)

    @property
    def site(self) -> tuple[float, float, float] | None:
        return self.pipeline.site

    @property
    def phase(self) -> str:
        return self.pipeline.phase

    # ---------------------------------------------------------------- input
    def add_imu(self, stamp_ns: int, omega_p: Sequence[float], f_p: Sequence[float], frame_id: str = "",
                recv_ns: int = 0) -> None:
        self.ingest.add_imu(stamp_ns, omega_p, f_p, frame_id, recv_ns)

    def add_joint(self, stamp_ns: int, names: Sequence[str], positions: Sequence[float],
                  recv_ns: int = 0, wall_s: float | None = None) -> None:
        self.ingest.add_joint(stamp_ns, names, positions, recv_ns, wall_s)

    def process(self, flush: bool = False, now_wall_s: float | None = None) -> list[Released]:
        """Pair what can be paired now, screen it and run it through the pipeline; returns the
        released samples (the node publishes them as imu/data). ``now_wall_s``: see
        :meth:`Ingest.release`."""
        out = self.ingest.release(flush, now_wall_s)
        for rel in out:
            if rel.restart:
                self.restart(rel.restart)
            self._push(rel)
        return out

    def _push(self, rel: Released) -> None:
        """Screen, check and push the released samples, cut where the pipeline changes phase (see
        :meth:`AlignmentPipeline.push_limit`): past ``done`` nothing is pushed or counted, so every
        count and check ends at the same sample whatever the arrival order and batch sizes."""
        k, n = 0, len(rel)
        while k < n:
            m = self.pipeline.push_limit(rel.stamp_ns[k:])
            if m == 0:
                self.skipped_after_done += n - k
                return
            self._push_part(rel, slice(k, k + m))
            k += m

    def _push_part(self, rel: Released, sl: slice) -> None:
        stamps, w, f, th = rel.stamp_ns[sl], rel.omega_p[sl], rel.f_p[sl], rel.theta[sl]
        ev = self.evidence
        ev.held += int(np.count_nonzero(rel.held[sl]))
        ev.no_encoder += int(np.count_nonzero(rel.no_encoder[sl]))
        ev.lost += int(rel.lost[sl].sum())
        ev.frame_changes += int(np.count_nonzero(rel.frame_change[sl]))
        for reasons in rel.rejected[sl]:
            for why in reasons:
                ev.rejected[why] = ev.rejected.get(why, 0) + 1
        sound, bad_a, bad_g = self.screen.check(stamps, w, f, th, self.ingest.nominal_dt)
        stats = self.pipeline.stats
        if bad_a.any():
            stats.reject("outlier_accel", int(np.count_nonzero(bad_a)))
        if bad_g.any():
            stats.reject("outlier_gyro", int(np.count_nonzero(bad_g)))
        if not sound.all():
            stamps, w, f, th = stamps[sound], w[sound], f[sound], th[sound]
        if not len(stamps):
            return
        finite = np.isfinite(w).all(axis=1) & np.isfinite(th)
        if finite.all():
            self.gyro_encoder.add(stamps, w[:, 2], th)
        else:
            self.gyro_encoder.add(stamps[finite], w[finite, 2], th[finite])
        self.pipeline.push(stamps, w, f, th)

    def finish(self) -> AlignmentResult:
        """End of data: decide every waiting sample, close the alignment, return the final result."""
        self.process(flush=True)
        self.pipeline.finish()
        return self.result()

    def restart(self, reason: str = "restart") -> None:
        """A new alignment: the pipeline and the checks start over; waiting samples go to the new one."""
        self.pipeline.restart()
        self.screen.reset()
        self.gyro_encoder.reset()
        self.evidence = SampleEvidence()
        self.skipped_after_done = 0
        self.last_restart_reason = reason

    # ---------------------------------------------------------------- output
    def result(self) -> AlignmentResult:
        """The current (or final) result with its validity."""
        res = copy.copy(self.pipeline.result())
        res.stats = stats = copy.deepcopy(res.stats)
        sev = self.evidence
        for reason, n in sev.rejected.items():
            stats.reject(reason, n)
        ge = self.gyro_encoder.summary
        if res.phase == "done":
            ge = copy.deepcopy(ge)
            self.gyro_encoder.close_into(ge)  # the last, partial window counts at the end
        ev = Evidence(lost=sev.lost, gyro_encoder=ge, used=stats.used, rejected=stats.rejected,
                      window_end_s=ge.last_end_s, frame_changes=sev.frame_changes)
        assess(res, ev, self.cfg.dov_estimator)
        res.checks = {
            "lost": sev.lost, "held": sev.held, "no_encoder": sev.no_encoder,
            "epochs": self.ingest.stats.epochs, "frame_changes": sev.frame_changes,
            "gyro_encoder_windows": ge.windows, "gyro_encoder_bad": ge.bad,
            "gyro_encoder_bad_turning": ge.bad_turning, "lsq_chi2_dof": res.lsq_chi2_dof,
            "lsq_lf_ratio": res.lsq_lf_ratio,
            "kalman_nis": res.kalman_nis, "heading_lsq_chi2_dof": res.heading_lsq_chi2_dof,
        }
        return res
