"""The output side of :class:`~dov_align_ros.core.pipeline.AlignmentPipeline`: the filter's noise model
from the configuration (:func:`filter_noise`), and the result assembled from one alignment's state at any
moment (:class:`Estimates`: attitude averaged over the last revolution and levelled on the plumb line,
misalignment, eq. 60's DOV from the Kalman filter, the encoder least-squares DOV, sensor errors and
1-sigmas).

:class:`Estimates` reads what it is given (the configuration, the :class:`~.pipeline_state.AlignmentState`,
the reference attitude and the nominal sample period) and changes none of it; the only thing it writes is
the state's :class:`~.pipeline_state.MotionMemo`, a cache of a pure function.
"""

from __future__ import annotations

import math

import numpy as np

from .base_motion import base_model
from .base_reference import MotionFigures
from .config import AlignmentConfig
from .dov_lsq import EncoderLsq, dov_and_covariance, lf_ratio, systematic_dov_covariance
from .heading_lsq import heading_correction
from .ingest import Counts
from .kalman import DG, EPS, NABLA, PHI, PSI, FilterNoise, FineAlignmentFilter
from .pipeline_state import AlignmentState, SiteFrame
from .result import AlignmentResult, DovEstimate
from .rotations import dcm_to_euler, dcm_to_quat, misalignment, rot_z, rotvec_to_dcm
from .tapered_sums import TaperedSums
from .theory import dov_from_misalignment
from .units import ARCSEC, DPH, DPSH, UG, UGAL

__all__ = ["DG_CORRELATION_TIME_S", "MIN_COARSE_S", "Estimates", "filter_noise"]

MIN_COARSE_S = 10.0
"""At end of data, a coarse alignment shorter than this gives no attitude."""
DG_CORRELATION_TIME_S = 3600.0


def filter_noise(c: AlignmentConfig) -> FilterNoise:
    """The filter's noise model from the configuration."""
    lvl, hdg = c.phi_level_sigma_arcsec * ARCSEC, c.phi_heading_sigma_arcsec * ARCSEC
    eps = c.gyro_drift_sigma_dph * DPH
    nab, nab_z = c.accel_bias_sigma_ug * UG, c.accel_bias_z_sigma_ug * UG
    return FilterNoise(
        arw_rad_rts=c.gyro_arw_dpsh * DPSH,
        vrw_mps_rts=c.accel_vrw_ug_rthz * UG,
        phi0_rad=(lvl, lvl, hdg),
        dv0_mps=c.velocity_sigma_mps,
        eps0_rps=(eps, eps, eps),
        nabla0_mps2=(nab, nab, nab_z),
        dg0_mps2=c.gravity_disturbance_sigma_ugal * UGAL,
        dg_corr_time_s=DG_CORRELATION_TIME_S,
        zupt_sigma_mps=c.zero_velocity_sigma_mps,
    )


class Estimates:
    """The estimates from one alignment's state, read without changing it.

    ``cfg`` the alignment's configuration, ``st`` its state, ``C_b_n_ref`` the true base attitude (None:
    no misalignment, no DOV), ``nominal_dt`` the learnt sample period (None before it is known).
    """

    def __init__(self, cfg: AlignmentConfig, st: AlignmentState, C_b_n_ref: np.ndarray | None,
                 nominal_dt: float | None) -> None:
        self.cfg = cfg
        self.st = st
        self.C_b_n_ref = C_b_n_ref
        self.nominal_dt = nominal_dt

    @property
    def site(self) -> SiteFrame:
        """The site's Earth model (only asked for once the coarse alignment started)."""
        site = self.st.site
        assert site is not None, "no site frame before the coarse start"
        return site

    @property
    def kf(self) -> FineAlignmentFilter:
        """The filter (only asked for once the fine alignment started)."""
        kf = self.st.kf
        assert kf is not None, "no filter before the fine alignment"
        return kf

    def compute_result(self, stats: Counts) -> AlignmentResult:
        """A new result from the state now (``stats``: the counts it carries)."""
        st = self.st
        res = AlignmentResult(phase=st.phase, stats=stats)
        if st.last is None:
            return res
        assert st.t0_ns is not None and st.coarse is not None
        coarse = st.coarse
        t_last, C_ip0, _, theta = st.last
        res.stamp_ns = st.t0_ns + int(round(t_last * 1e9))
        res.theta_rad = theta
        res.coarse_time_s = coarse.duration
        res.time_to_target_s = self.st.time_to_target
        res.base_model, fig = self.motion(self.current_A())
        res.base_motion = fig.as_dict()
        if self.st.comp is not None and self.st.comp.calibration is not None:
            res.encoder_calibration = self.st.comp.calibration.as_dict()
        A = self.st.A
        if A is None:
            if coarse.duration < MIN_COARSE_S:
                return res
            A = coarse.solve()  # provisional: the coarse solution from the data so far
        theta = theta + self.st.theta_lead
        C_b_n = self.site.earth.C_in0_n(t_last) @ A @ C_ip0 @ rot_z(theta).T
        kf = self.st.kf
        moving = kf is not None and res.base_model == "moving"
        if moving:
            # The base's mean over the data (the reference): the mean of the computed attitudes, corrected
            # by the filter's mean misalignment psi / T (core.mean_attitude).
            C_b_n = self._plumb_level(self._mean_kalman_attitude(A, t_last))
        elif kf is not None:
            # Under rotation the computed frame wobbles at the table period (modulated gyro drift and
            # bias-estimate errors, eqs. 67-69); over one whole revolution these average out.
            C_b_n = self.st.revolution.mean(C_b_n)
            C_b_n = self._plumb_level(C_b_n)
        C_b_n_kalman = C_b_n
        if kf is None:
            noise = filter_noise(self.cfg)
            res.attitude_sigma_rad = np.array(noise.phi0_rad)
        else:
            res.fine_time_s = max(0.0, t_last - self.st.fine_t0)
            res.attitude_sigma_rad = self._level_sigma(mean_over_s=t_last if moving else None)
            res.heading_estimator = "kalman"
            if self.cfg.heading_estimator == "best" and not moving:
                C_b_n = self._lsq_heading(res, C_b_n)
        res.q_bn_xyzw = dcm_to_quat(C_b_n)
        res.q_pn_xyzw = dcm_to_quat(C_b_n @ rot_z(theta))
        pitch, roll, heading = dcm_to_euler(C_b_n)
        res.pitch_deg, res.roll_deg, res.heading_deg = map(math.degrees, (pitch, roll, heading))
        if kf is not None:
            res.gyro_bias_rps = kf.x[EPS].copy()
            res.gyro_bias_sigma_rps = kf.sigma(EPS)
            res.accel_bias_mps2 = kf.x[NABLA].copy()
            res.accel_bias_sigma_mps2 = kf.sigma(NABLA)
            res.covariance = kf.P.copy()
            if kf.nis_count:
                res.kalman_nis = kf.nis_sum / kf.nis_count / 2.0
        if self.C_b_n_ref is not None:
            res.misalignment_rad = misalignment(C_b_n, self.C_b_n_ref)
            # Eq. 60 from the filter's own frame (the lsq heading changes phi_E, phi_N at second order).
            phi_kalman = misalignment(C_b_n_kalman, self.C_b_n_ref)
            self._add_dov_estimates(res, phi_kalman, with_kalman=kf is not None)
        return res

    def _lsq_heading(self, res: AlignmentResult, C_b_n: np.ndarray) -> np.ndarray:
        """``C_b_n`` turned about the vertical to the x/y-gyro least-squares heading
        (:mod:`.heading_lsq`), its 1-sigma in ``attitude_sigma_rad[2]``; unchanged while the angles do not
        separate the Earth rate from the gyro biases."""
        cal = self.st.comp.calibration if self.st.comp is not None else None
        offset = cal.applied_offset_s if cal is not None else 0.0
        sample_sigma = self.cfg.gyro_arw_dpsh * DPSH / math.sqrt(self.nominal_dt or 0.01)
        sol = self.st.gyro_lsq.solve(sample_sigma, offset)
        if sol is None:
            return C_b_n
        delta, sigma = heading_correction(sol, C_b_n, self.site.omega_ie_n)
        res.heading_estimator = "lsq"
        res.heading_lsq_chi2_dof = sol.chi2_dof
        res.attitude_sigma_rad = res.attitude_sigma_rad.copy()
        res.attitude_sigma_rad[2] = sigma * math.sqrt(max(1.0, sol.chi2_dof))
        turned: np.ndarray = rot_z(delta) @ C_b_n
        return turned

    def _level_shift(self) -> tuple[np.ndarray, np.ndarray]:
        """The tilt the gravity-disturbance states hold, and its Jacobian on the state.

        The filter's ``dg`` states model the specific-force error ``g_true - g_model`` in n
        (``= -dg^n`` of eq. 1, i.e. ``g [eta, xi, 0]`` for a DOV). Whatever share of the DOV the filter
        puts there instead of into ``phi`` is the extra tilt ``[-dg_N / g, dg_E / g, 0]`` of the plumb
        line; folding it back makes the reported frame the one levelled on the plumb line, as eq. 60
        describes (``phi_E = -xi``, ``phi_N = eta``).
        """
        kf = self.kf
        g = float(self.site.f_n_model[2])
        shift = np.array([-kf.x[DG.start + 1] / g, kf.x[DG.start] / g, 0.0])
        J = np.zeros((3, kf.P.shape[0]))
        J[0, PHI.start], J[0, DG.start + 1] = 1.0, -1.0 / g
        J[1, PHI.start + 1], J[1, DG.start] = 1.0, 1.0 / g
        J[2, PHI.start + 2] = 1.0
        return shift, J

    def _plumb_level(self, C_b_n: np.ndarray) -> np.ndarray:
        shift, _ = self._level_shift()
        levelled: np.ndarray = rotvec_to_dcm(-shift) @ C_b_n  # C' = (I - [shift x]) C
        return levelled

    def _level_covariance(self, mean_over_s: float | None = None) -> np.ndarray:
        """3x3 covariance (rad^2) of the levelled attitude's E, N, U angles: of the last frame, or
        (``mean_over_s``) of the mean over that long, from the filter's ``psi``."""
        _, J = self._level_shift()
        if mean_over_s is not None and mean_over_s > 0.0:
            J = J.copy()
            J[:, PHI] = 0.0
            J[:, PSI] = np.eye(3) / mean_over_s
        cov: np.ndarray = J @ self.kf.P @ J.T
        return cov

    def _level_sigma(self, mean_over_s: float | None = None) -> np.ndarray:
        """1-sigma of the levelled attitude (:meth:`_level_covariance`)."""
        return np.sqrt(np.diag(self._level_covariance(mean_over_s)))

    def _mean_kalman_attitude(self, A: np.ndarray, t_last: float) -> np.ndarray:
        """The filter's estimate of the base's mean attitude over the data (:mod:`.mean_attitude`)."""
        P = self.st.moving.reference_sums.reference(A.T @ self.site.omega_ie_n, self.encoder_offset_s())
        delta = self.kf.x[PSI] / max(t_last, 1e-9) - self.st.frames.mean_feedback(A)
        mean: np.ndarray = rotvec_to_dcm(delta) @ A @ P
        return mean

    def _systematic_covariance(self) -> np.ndarray:
        """2x2 covariance (rad^2) of the declared accelerometer errors no rotation separates
        (:func:`~.dov_lsq.systematic_dov_covariance`; zero without a reference attitude)."""
        if self.C_b_n_ref is None:
            return np.zeros((2, 2))
        cfg = self.cfg
        return systematic_dov_covariance(self.C_b_n_ref, float(self.site.f_n_model[2]),
                                         cfg.accel_scale_diff_sigma_ppm * 1e-6,
                                         cfg.accel_z_rotation_sigma_arcsec * ARCSEC)

    def _with_systematic(self, s_eta: float, s_xi: float) -> tuple[float, float]:
        """DOV 1-sigmas (rad) widened in quadrature by the declared accelerometer errors no rotation
        separates (:meth:`_systematic_covariance`; none without a reference attitude)."""
        if self.C_b_n_ref is None:
            return s_eta, s_xi
        sys_cov = self._systematic_covariance()
        return math.hypot(s_eta, math.sqrt(sys_cov[0, 0])), math.hypot(s_xi, math.sqrt(sys_cov[1, 1]))

    def _dov_correlation(self, noise_cov_eta_xi: float, s_eta: float, s_xi: float) -> float:
        """Correlation of eta and xi: the estimator's covariance term plus the systematic one, over the
        widened 1-sigmas (0 where they are not finite and positive)."""
        off = noise_cov_eta_xi + float(self._systematic_covariance()[0, 1])
        den = s_eta * s_xi
        if not (math.isfinite(off) and math.isfinite(den) and den > 0.0):
            return 0.0
        return max(-1.0, min(1.0, off / den))

    def _kalman_level_covariance(self) -> np.ndarray:
        """The level covariance behind eq. 60's DOV: of the last frame; on a moving base of the mean
        attitude."""
        moving = self.motion(self.current_A())[0] == "moving"
        last = self.st.last
        return self._level_covariance(mean_over_s=last.t if moving and last is not None else None)

    def kalman_dov_sigma(self) -> tuple[float, float]:
        """(sigma_eta, sigma_xi) of eq. 60's DOV: the plumb-line level 1-sigma (N, E), widened; on a
        moving base that of the mean attitude."""
        level = np.sqrt(np.diag(self._kalman_level_covariance()))
        return self._with_systematic(float(level[1]), float(level[0]))

    def _kalman_dov_correlation(self, s_eta: float, s_xi: float) -> float:
        """eta = phi_N, xi = -phi_E (eq. 60): cov(eta, xi) = -cov(phi_N, phi_E)."""
        return self._dov_correlation(-float(self._kalman_level_covariance()[0, 1]), s_eta, s_xi)

    def encoder_offset_s(self) -> float:
        """The encoder offset to compensate (s late), from the gyro/encoder pair; 0 without one."""
        cal = self.st.comp.calibration if self.st.comp is not None else None
        return cal.applied_offset_s if cal is not None else 0.0

    def current_A(self) -> np.ndarray | None:
        """``C_{i_p0}^{i_n0}`` now: the filter's, else the coarse solution from the data so far."""
        if self.st.A is not None:
            return self.st.A
        if self.st.coarse is not None and self.st.coarse.duration >= MIN_COARSE_S:
            return self.st.coarse.solve()
        return None

    def motion(self, A: np.ndarray | None) -> tuple[str, MotionFigures]:
        """(base model, motion figures) from the tracked base attitude (found again once per second of
        data; the Earth axis from ``A``)."""
        if A is None:
            return "still", MotionFigures()
        offset = self.encoder_offset_s()
        key = (self.st.moving.reference_sums.seconds, offset)
        found = self.st.motion_memo.get(key)
        if found is None:
            fig = self.st.moving.reference_sums.figures(A.T @ self.site.omega_ie_n, offset)
            found = (base_model(fig), fig)
            self.st.motion_memo.put(key, found)
        return found

    def _lsq_for_dov(self) -> tuple[EncoderLsq, TaperedSums]:
        """(normal equations, their tapered sums) behind the still base's lsq DOV: those of the turning
        samples with ``lsq_turning_only`` once they separate the biases (else all samples), moved by the
        encoder offset where the pair observed one."""
        st = self.st
        sums = st.lsq
        lsq = EncoderLsq.from_sums(sums.total())
        if st.lsq_turning is not None:
            turning = EncoderLsq.from_sums(st.lsq_turning.total())
            if turning.solve(1.0) is not None:
                lsq, sums = turning, st.lsq_turning
        return (lsq if st.comp is None else st.comp.lsq(lsq)), sums

    def lsq_dov(self) -> tuple[DovEstimate, float, float] | None:
        """The lsq DOV with its 1-sigma (residuals larger than the configured noise widen it, never narrow
        it; the declared systematic terms add in quadrature) and chi-square per dof: the encoder least
        squares on a still base, the moving-base least squares (:mod:`.base_motion`) otherwise."""
        dt_nom = self.nominal_dt or 0.01
        sigma = self.cfg.accel_vrw_ug_rthz * UG / math.sqrt(dt_nom)
        C = self.C_b_n_ref if self.C_b_n_ref is not None else np.eye(3)
        A = self.current_A()
        model, _ = self.motion(A)
        if model == "still":
            lsq, sums = self._lsq_for_dov()
            sol = lsq.solve(sigma)
            if sol is None:
                return None
            f_b, cov, chi2, rho = sol.f_b, sol.cov_xy, sol.chi2_dof, lf_ratio(sums.batches(), sol, sigma)
        else:
            assert A is not None  # a moving base is found from a tracked attitude
            msol = self.st.moving.solve(A.T @ self.site.omega_ie_n, sigma, self.encoder_offset_s())
            if msol is None:
                return None
            f_b, cov, chi2, rho = msol.f_bref, msol.cov_f, msol.chi2_dof, msol.lf_ratio
        # The 1-sigma of the average follows the residuals' low-frequency variance (tapered_sums), not
        # their variance: vibration leaves it alone, a drift or model error widens it (or spoils it).
        excess = rho if math.isfinite(rho) else chi2
        inflate = math.sqrt(max(1.0, excess))
        eta, xi, cov_dov = dov_and_covariance(f_b, cov, C)
        s_eta, s_xi = float(np.sqrt(cov_dov[0, 0])), float(np.sqrt(cov_dov[1, 1]))
        w_eta, w_xi = self._with_systematic(s_eta * inflate, s_xi * inflate)
        corr = self._dov_correlation(float(cov_dov[0, 1]) * inflate * inflate, w_eta, w_xi)
        return DovEstimate(eta, xi, w_eta, w_xi, corr), chi2, rho

    def _add_dov_estimates(self, res: AlignmentResult, phi: np.ndarray, with_kalman: bool) -> None:
        cfg = self.cfg
        eta_c = cfg.eta_arcsec * ARCSEC if cfg.compensate_dov else 0.0
        xi_c = cfg.xi_arcsec * ARCSEC if cfg.compensate_dov else 0.0
        if with_kalman:
            # Eq. 60 with the horizontal biases modulated out: eta = phi_N, xi = -phi_E.
            eta, xi = dov_from_misalignment(phi)
            s_eta, s_xi = self.kalman_dov_sigma()
            res.dov["kalman"] = DovEstimate(eta + eta_c, xi + xi_c, s_eta, s_xi,
                                            self._kalman_dov_correlation(s_eta, s_xi))
        lsq = self.lsq_dov()
        if lsq is not None:
            res.dov["lsq"], res.lsq_chi2_dof, res.lsq_lf_ratio = lsq
        order = {"best": ("lsq", "kalman"), "kalman": ("kalman", "lsq"), "lsq": ("lsq", "kalman")}
        res.dov_primary = next((n for n in order[cfg.dov_estimator] if n in res.dov), None)
