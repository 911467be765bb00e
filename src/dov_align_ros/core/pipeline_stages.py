"""Two end-of-alignment stages of :class:`~dov_align_ros.core.pipeline.AlignmentPipeline` (beyond the
paper), kept apart from the streaming code: the stopping rule of ``target_dov_sigma_arcsec`` and the
compensation from the gyro/encoder pair (:mod:`dov_align_ros.core.encoder_calib`) at freeze.

A mixin: the methods use the pipeline's state (``_lsq``, ``_kf``, ``_A``, ``_earth``, ``_last``,
``_revolution``, ``_comp``, ``_fine_mark``) and set ``_theta_lead``.
"""

from __future__ import annotations

from .dov_lsq import EncoderLsq
from .encoder_calib import eps_z_initial, eps_z_observation
from .kalman import EPS, PHI
from .rotations import rot_z, rotvec_to_dcm
from .units import ARCSEC

__all__ = [
    "StoppingAndCalibration",
]


class StoppingAndCalibration:
    def _target_reached(self) -> bool:
        """Whether the published estimator's DOV 1-sigma (larger component) is at the target."""
        target = self.cfg.target_dov_sigma_arcsec * ARCSEC
        if self.cfg.dov_estimator != "kalman":
            lsq = self._lsq_dov()  # the 1-sigma the result reports
            if lsq is not None:
                return max(lsq[0].eta_sigma_rad, lsq[0].xi_sigma_rad) <= target
        if self._kf is not None and self.cfg.dov_estimator != "lsq":
            return max(self._kalman_dov_sigma()) <= target
        return False

    def _lsq_for_dov(self):
        """(normal equations, their tapered sums) behind the still base's lsq DOV: those of the turning
        samples with ``lsq_turning_only`` once they separate the biases (else all samples), moved by the
        encoder offset where the pair observed one."""
        sums = self._lsq
        lsq = EncoderLsq.from_sums(sums.total())
        if self._lsq_turning is not None:
            turning = EncoderLsq.from_sums(self._lsq_turning.total())
            if turning.solve(1.0) is not None:
                lsq, sums = turning, self._lsq_turning
        return (lsq if self._comp is None else self._comp.lsq(lsq)), sums

    def _observe_eps_z(self, cal, rate_rps: float, initial: bool = False) -> None:
        """Kalman update (or, ``initial``, start) of ``eps_z`` with the z drift the pair measured at
        ``rate_rps``."""
        t_last, C_ip0 = self._last[0], self._last[1]
        excess, sigma = cal.drift_during(rate_rps)
        kf = self._kf
        u_n = (self._earth.C_in0_n(t_last) @ self._A @ C_ip0)[:, 2]
        fn = eps_z_initial if initial else eps_z_observation
        kf.x, kf.P = fn(kf.x, kf.P, u_n, self._omega_ie_n, excess, sigma, PHI, EPS.start + 2)

    def _calibrate_filter_start(self) -> None:
        """At the end of the coarse alignment: give the fresh filter the z drift measured so far (with a
        z-gyro scale error at constant rate it is ``eps_z + s theta_dot``, far beyond the drift prior),
        then measure the rest independently for the end (:meth:`_apply_encoder_calibration`)."""
        cal = self._comp.pair.solve()
        t0, theta0 = self._fine_mark
        t_last, theta = self._last[0], self._last[3]
        self._comp.start_post()
        if cal is not None:
            rate = (theta - theta0) / (t_last - t0) if t_last > t0 else self._comp.last_rate_rps
            self._observe_eps_z(cal, rate, initial=True)

    def _apply_encoder_calibration(self) -> None:
        """At the end: solve the gyro/encoder pair; feed the z drift it measured since the coarse end to
        the filter (frees the heading of the ``eps_z sin(tilt)`` leak); compensate the encoder offset in
        the stored base attitudes (``theta + d theta_dot``). The lsq estimator takes it at solve time."""
        comp = self._comp
        cal = comp.solve()
        if cal is None:
            return
        t_last, theta = self._last[0], self._last[3]
        post = comp.pair_post.solve() if comp.pair_post is not None else None
        if self._kf is not None and post is not None and t_last > comp.post_mark[0]:
            self._observe_eps_z(post, (theta - comp.post_mark[1]) / (t_last - comp.post_mark[0]))
            phi, _ = self._kf.take_feedback()
            C_n_in0 = self._earth.C_n_in0(t_last)
            self._A = C_n_in0 @ rotvec_to_dcm(phi) @ C_n_in0.T @ self._A
            R = rotvec_to_dcm(phi)
            self._revolution.transform(lambda th, dth, C: R @ C)
        d = cal.applied_offset_s
        if d != 0.0:
            self._theta_lead = d * comp.last_rate_rps
            rate_per_step = d / self.cfg.kf_interval_s
            self._revolution.transform(lambda th, dth, C: C @ rot_z(rate_per_step * dth).T)
