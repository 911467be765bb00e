"""Two end-of-alignment stages of :class:`~dov_align_ros.core.pipeline.AlignmentPipeline` (beyond the
paper), kept apart from the streaming code: the stopping rule of ``target_dov_sigma_arcsec`` and the
compensation from the gyro/encoder pair (:mod:`dov_align_ros.core.encoder_calib`) at freeze.

Functions of the alignment's :class:`~.pipeline_state.AlignmentState`: :func:`target_reached` only reads
(through :class:`~.pipeline_output.Estimates`); :func:`calibrate_filter_start` updates the filter's
``x``/``P``; :func:`apply_encoder_calibration` the filter, ``A``, the revolution average and
``theta_lead``.
"""

from __future__ import annotations

from .config import AlignmentConfig
from .encoder_calib import EncoderCalibration, eps_z_initial, eps_z_observation
from .kalman import EPS, PHI, FineAlignmentFilter
from .pipeline_output import Estimates
from .pipeline_state import AlignmentState, LastSample, SiteFrame
from .rotations import rot_z, rotvec_to_dcm
from .units import ARCSEC

__all__ = ["apply_encoder_calibration", "calibrate_filter_start", "target_reached"]


def target_reached(est: Estimates) -> bool:
    """Whether the published estimator's DOV 1-sigma (larger component) is at the target."""
    cfg = est.cfg
    target = cfg.target_dov_sigma_arcsec * ARCSEC
    if cfg.dov_estimator != "kalman":
        lsq = est.lsq_dov()  # the 1-sigma the result reports
        if lsq is not None:
            return max(lsq[0].eta_sigma_rad, lsq[0].xi_sigma_rad) <= target
    if est.st.kf is not None and cfg.dov_estimator != "lsq":
        return max(est.kalman_dov_sigma()) <= target
    return False


def _fine_parts(st: AlignmentState) -> tuple[FineAlignmentFilter, SiteFrame, LastSample]:
    assert st.kf is not None and st.site is not None and st.last is not None and st.A is not None, \
        "a stage of the fine alignment before it started"
    return st.kf, st.site, st.last


def _observe_eps_z(st: AlignmentState, cal: EncoderCalibration, rate_rps: float, initial: bool = False
                   ) -> None:
    """Kalman update (or, ``initial``, start) of ``eps_z`` with the z drift the pair measured at
    ``rate_rps``."""
    kf, site, last = _fine_parts(st)
    assert st.A is not None
    excess, sigma = cal.drift_during(rate_rps)
    u_n = (site.earth.C_in0_n(last.t) @ st.A @ last.C_ip0)[:, 2]
    fn = eps_z_initial if initial else eps_z_observation
    kf.x, kf.P = fn(kf.x, kf.P, u_n, site.omega_ie_n, excess, sigma, PHI, EPS.start + 2)


def calibrate_filter_start(st: AlignmentState) -> None:
    """At the end of the coarse alignment: give the fresh filter the z drift measured so far (with a
    z-gyro scale error at constant rate it is ``eps_z + s theta_dot``, far beyond the drift prior),
    then measure the rest independently for the end (:func:`apply_encoder_calibration`)."""
    comp = st.comp
    assert comp is not None and st.fine_mark is not None and st.last is not None
    cal = comp.pair.solve()
    t0, theta0 = st.fine_mark
    t_last, theta = st.last.t, st.last.theta
    comp.start_post()
    if cal is not None:
        rate = (theta - theta0) / (t_last - t0) if t_last > t0 else comp.last_rate_rps
        _observe_eps_z(st, cal, rate, initial=True)


def apply_encoder_calibration(cfg: AlignmentConfig, st: AlignmentState) -> None:
    """At the end: solve the gyro/encoder pair; feed the z drift it measured since the coarse end to
    the filter (frees the heading of the ``eps_z sin(tilt)`` leak); compensate the encoder offset in
    the stored base attitudes (``theta + d theta_dot``). The lsq estimator takes it at solve time."""
    comp = st.comp
    assert comp is not None
    cal = comp.solve()
    if cal is None:
        return
    assert st.last is not None
    t_last, theta = st.last.t, st.last.theta
    post = comp.pair_post.solve() if comp.pair_post is not None else None
    mark = comp.post_mark
    if st.kf is not None and post is not None and mark is not None and t_last > mark[0]:
        _observe_eps_z(st, post, (theta - mark[1]) / (t_last - mark[0]))
        kf, site, _ = _fine_parts(st)
        assert st.A is not None
        phi, _ = kf.take_feedback()
        C_n_in0 = site.earth.C_n_in0(t_last)
        st.A = C_n_in0 @ rotvec_to_dcm(phi) @ C_n_in0.T @ st.A
        R = rotvec_to_dcm(phi)
        st.revolution.transform(lambda th, dth, C: R @ C)
    d = cal.applied_offset_s
    if d != 0.0:
        st.theta_lead = d * comp.last_rate_rps
        rate_per_step = d / cfg.kf_interval_s
        st.revolution.transform(lambda th, dth, C: C @ rot_z(rate_per_step * dth).T)
