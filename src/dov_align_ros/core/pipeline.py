"""The one streaming alignment pipeline: samples in, attitude / misalignment / DOV out.

Phases: ``waiting`` (no site yet, or ``wait_s`` not elapsed) -> ``coarse`` (inertial-frame
alignment, eqs. 4-7, for ``coarse_s``) -> ``fine`` (Kalman filter, eqs. 70-75, for ``fine_s``,
starting ``reuse_s`` before the end of the coarse data, which is replayed into it as in paper 6.1)
-> ``done``. Alongside, :class:`~dov_align_ros.core.dov_lsq.EncoderLsq` and
:class:`~dov_align_ros.core.heading_lsq.GyroLsq` accumulate every sample of the alignment for the
near-limit DOV and heading estimators.

Samples are processed in chunks cut on a grid of stamps (``kf_interval_s`` from the first sample of
the coarse alignment), never on how they were pushed: the node pushing one sample at a time and
``dov-align replay`` pushing blocks give the same numbers.

Attitude model (static base): ``C_p^n(t) = C_{i_n0}^n(t) A C_p^{i_p0}(t)`` with ``A = C_{i_p0}^{i_n0}``
from the coarse alignment, corrected by every Kalman feedback; ``C_b^n = C_p^n C_b^p(theta)``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .base_motion import MovingBaseLsq
from .coarse import CoarseAligner
from .config import AlignmentConfig
from .dov_lsq import BATCH_COLS, EncoderLsq
from .earth import EarthFrameRotation, normal_gravity, omega_ie_n, specific_force_n
from .encoder_calib import EncoderCompensation
from .heading_lsq import GyroLsq
from .ingest import Counts, StampPeriod
from .kalman import EPS, PHI, PSI, FineAlignmentFilter
from .mean_attitude import FrameHistory
from .pipeline_output import DG_CORRELATION_TIME_S, MIN_COARSE_S, ResultAssembly
from .pipeline_stages import StoppingAndCalibration
from .result import AlignmentResult
from .revolution import RevolutionAverage
from .rotations import (
    quat_to_dcm,
    rot_z,
    rotvec_to_dcm,
    skew,
)
from .strapdown import InertialAttitude
from .tapered_sums import TaperedSums
from .units import ARCSEC, DPSH, MGAL, UG

__all__ = ["DG_CORRELATION_TIME_S", "MIN_COARSE_S", "AlignmentPipeline"]

TURNING_RPS = math.radians(0.1)
"""|omega_z| above this (0.1 deg/s, ~25x the Earth rate) counts as turning (``lsq_turning_only``)."""


@dataclass
class _Chunk:
    """One filter step, pre-integrated: everything the coarse and fine stages need from its samples.

    Times are seconds since the coarse start; ``S = int C_p^{i_p0} f^p dt`` over ``[t_prev, t_end]``
    (trapezoid, the interval from the previous step's last sample included), ``C_mean`` the mean
    ``C_p^{i_p0}`` of its samples, ``C_last`` that of its last sample.
    """

    t_prev: float
    t_end: float
    S: np.ndarray
    C_mean: np.ndarray
    C_last: np.ndarray
    theta_end: float
    Q_sum: np.ndarray  # sum of the base attitudes C_b^{i_p0} of its samples
    Qthd_sum: np.ndarray  # the same weighted by the encoder rate (encoder-offset compensation)
    n: int  # its samples
    omega_b_last: np.ndarray  # base angular rate in b at its last sample (lever-arm velocity)


class AlignmentPipeline(StoppingAndCalibration, ResultAssembly):
    """Feed with :meth:`push`; read with :meth:`result`; close with :meth:`finish`."""

    def __init__(self, cfg: AlignmentConfig | None = None, counts: Counts | None = None):
        """``counts``: the front end's (:class:`~.ingest.Counts`: ``used``, ``skipped`` and ``restarts``
        are filled here)."""
        self.cfg = cfg or AlignmentConfig()
        self.cfg.validate()
        self._site = (self.cfg.latitude_deg, self.cfg.longitude_deg, self.cfg.height_m) \
            if self.cfg.has_site else None
        self._C_b_n_ref: np.ndarray | None = None
        self.stats = counts if counts is not None else Counts()
        self._period = StampPeriod()  # nominal_dt of the noise model, from this alignment's first steps
        self._last_ns: int | None = None
        self._interval_ns = int(round(self.cfg.kf_interval_s * 1e9))
        self._reset()

    # ------------------------------------------------------------------ configuration and control
    def set_site(self, latitude_deg: float, longitude_deg: float, height_m: float) -> None:
        """Site of the alignment; takes effect at the next coarse start (ignored once started)."""
        self._site = (float(latitude_deg), float(longitude_deg), float(height_m))

    @property
    def site(self) -> tuple[float, float, float] | None:
        return self._site

    def set_reference(self, q_bn_xyzw) -> None:
        """True base attitude b -> n, for misalignment and DOV."""
        self._C_b_n_ref = quat_to_dcm(np.asarray(q_bn_xyzw, dtype=float))

    @property
    def nominal_dt(self) -> float | None:
        """Nominal sample period (s) learnt from the first intervals, or None before."""
        return self._period.dt

    @property
    def has_reference(self) -> bool:
        return self._C_b_n_ref is not None

    def restart(self) -> None:
        """Start a new alignment: state and counters reset (``restarts`` keeps counting)."""
        self.stats.new_alignment()
        self._period.reset()
        self._last_ns = None
        self._reset()

    def _reset(self) -> None:
        self.phase = "waiting"
        self._start_ns: int | None = None  # first stamp accepted; waiting ends wait_s after it
        self._t0_ns: int | None = None  # coarse start: i_p0 / i_n0 epoch and chunk grid origin
        self._pending: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._att: InertialAttitude | None = None
        self._coarse: CoarseAligner | None = None
        self._lsq = TaperedSums(9, BATCH_COLS)  # EncoderLsq.terms of every sample, ends tapered
        self._lsq_turning = TaperedSums(9, BATCH_COLS) if self.cfg.lsq_turning_only else None
        self._gyro_lsq = GyroLsq()
        self._moving = MovingBaseLsq()
        self._motion_cache: tuple | None = None
        self._frames = FrameHistory()
        self._coarse_chunks: list[_Chunk] = []  # for the mean attitude of the data before the filter
        self._lever_m = np.zeros(3)  # lever arm the filter's zero-velocity update takes out
        self._A: np.ndarray | None = None
        self._kf: FineAlignmentFilter | None = None
        self._v = np.zeros(3)
        self._reuse: deque[_Chunk] = deque()
        self._last: tuple[float, np.ndarray, np.ndarray, float] | None = None  # t, C_ip0, f_ip0, theta
        self._fine_t0 = 0.0
        self._revolution = RevolutionAverage()
        self._final: AlignmentResult | None = None
        self._comp = EncoderCompensation(self.cfg.gyro_arw_dpsh * DPSH) if self.cfg.encoder_calibration \
            else None
        self._fine_mark: tuple[float, float] | None = None  # (t, theta) where the fine window starts
        self._theta_lead = 0.0  # encoder offset compensation of the latest angle, rad
        self._time_to_target: float | None = None

    # ------------------------------------------------------------------ input
    def push_limit(self, stamp_ns: np.ndarray) -> int:
        """How many of these sorted stamps a push may hold without running past the filter step that
        ends the current phase, plus one sample (the one that completes that step). A caller that cuts
        its pushes there sees a phase change at the same sample for any split of the data, so whatever
        it counts beside the pipeline stops at the same place too."""
        n = len(stamp_ns)
        if self.phase == "done":
            return 0
        if self._t0_ns is None or self.phase not in ("coarse", "fine"):
            if self._start_ns is None or self._site is None:
                return min(n, 1)
            start = self._start_ns + int(self.cfg.wait_s * 1e9)
            return min(n, int(np.searchsorted(stamp_ns, start)) + 1)
        if self.cfg.target_dov_sigma_arcsec > 0.0:
            # any filter step may reach the target and end the alignment: one step at a time
            return min(self._step_cut(stamp_ns, 0), self._phase_cut(stamp_ns))
        return self._phase_cut(stamp_ns)

    def _step_cut(self, stamp_ns: np.ndarray, k: int) -> int:
        """The samples up to the end of sample k's filter step, plus the one that completes that step."""
        n = len(stamp_ns)
        step = -((self._t0_ns - int(stamp_ns[k])) // self._interval_ns)
        grid_end = self._t0_ns + step * self._interval_ns
        m = int(np.searchsorted(stamp_ns, grid_end, side="right"))
        # A sample exactly at the step's end completes it; else the first sample after it does.
        return m if m and int(stamp_ns[m - 1]) == grid_end else min(n, m + 1)

    def _phase_cut(self, stamp_ns: np.ndarray) -> int:
        """How many of these sorted stamps the current phase takes: in the coarse alignment those up to the
        step that ends it (plus the sample completing that step); in the fine alignment those up to the
        sample that covers its timeline to within a sample period (:meth:`_fine_end_s`); all when the
        end is not among them."""
        n = len(stamp_ns)
        t = (stamp_ns - self._t0_ns) * 1e-9
        if self.phase == "fine":
            return min(n, int(np.searchsorted(t >= self._fine_end_s() - 1e-9, True)) + 1)
        k = int(np.searchsorted(t >= self.cfg.coarse_s - 1e-9, True))  # first sample at or past the end
        return n if k >= n else self._step_cut(stamp_ns, k)

    def _fine_end_s(self) -> float:
        """Where the fine alignment (the alignment) ends, s from the coarse start: ``fine_s`` after its
        start, less one sample period. A timeline covered to within a sample period is complete: a 100 Hz
        run of 360 s ends with its sample at 359.99 s and must not wait for one at 360 s that never comes
        (replay would finish it there at the end of the bag; a node would wait forever)."""
        dt = self.nominal_dt or 0.0
        return self._fine_t0 + self.cfg.fine_s - dt * (1.0 + 1e-3)

    def push(self, stamp_ns, omega_p, f_p, theta=None) -> None:
        """One sample (int stamp, 3-vectors, float angle) or a block (arrays); ``theta`` None: static."""
        stamps = np.atleast_1d(np.asarray(stamp_ns, dtype=np.int64))
        n = len(stamps)
        w = np.asarray(omega_p, dtype=float).reshape(n, 3)
        f = np.asarray(f_p, dtype=float).reshape(n, 3)
        th = None if theta is None else np.atleast_1d(np.asarray(theta, dtype=float))
        if self._site is None:
            self._push_checked(stamps, w, f, th)
            return
        # Cut where the phase ends (push_limit), as the stream does: no sample past ``done`` reaches the
        # estimators, whatever the caller's block size.
        k = 0
        while k < n:
            m = self.push_limit(stamps[k:])
            if m == 0:
                self.stats.skipped += n - k
                return
            sl = slice(k, k + m)
            self._push_checked(stamps[sl], w[sl], f[sl], None if th is None else th[sl])
            k += m

    def _push_checked(self, stamps, w, f, th) -> None:
        """Clean samples only (the front end, :mod:`.ingest` and :mod:`.stream`, makes them so):
        increasing stamps, finite values; anything else is a caller's bug (ValueError)."""
        if not len(stamps):
            return
        first_ok = self._last_ns is None or int(stamps[0]) > self._last_ns
        if not (first_ok and (np.diff(stamps) > 0).all() and np.isfinite(w).all() and np.isfinite(f).all()
                and (th is None or np.isfinite(th).all())):
            raise ValueError("AlignmentPipeline.push takes clean samples (increasing stamps, finite values); "
                             "feed raw data through core.stream.AlignmentStream")
        self._period.add(stamps)
        self._last_ns = int(stamps[-1])
        self._accept(stamps, w, f, th)

    def _accept(self, stamps, w, f, th) -> None:
        n = len(stamps)
        if self.phase == "done" or self._site is None:
            self.stats.skipped += n
            return
        if th is None:
            th = np.zeros(n)
        if self._start_ns is None:
            self._start_ns = int(stamps[0])
        if self._t0_ns is None:
            begin = int(np.searchsorted(stamps, self._start_ns + int(self.cfg.wait_s * 1e9)))
            self.stats.skipped += begin
            if begin == n:
                return
            stamps, w, f, th = stamps[begin:], w[begin:], f[begin:], th[begin:]
            self._start_coarse(int(stamps[0]), w[0], f[0], float(th[0]))
            self.stats.used += 1
            stamps, w, f, th = stamps[1:], w[1:], f[1:], th[1:]
            if not len(stamps):
                return
        self.stats.used += len(stamps)
        self._pending.append((stamps, w, f, th))
        self._cut_chunks(final=False)

    def _cut_chunks(self, final: bool) -> None:
        """Process every complete grid step in the buffer (all at once: the per-sample work is
        vectorised over the whole block, only the filter steps loop), one phase at a time
        (:meth:`_phase_cut`: where the fine alignment ends is known once the coarse one has)."""
        while self._pending and self.phase in ("coarse", "fine"):
            phase = self.phase
            if len(self._pending) > 1:
                stamps, w, f, th = (np.concatenate(a) for a in zip(*self._pending))
            else:
                stamps, w, f, th = self._pending[0]
            lim = self._phase_cut(stamps)
            # Step m holds the samples with t0 + (m-1) I < stamp <= t0 + m I; it is complete once a
            # sample at or after its end exists, or (the last one) once the fine timeline is covered.
            step = -((self._t0_ns - stamps[:lim]) // self._interval_ns)
            last_end = self._t0_ns + int(step[-1]) * self._interval_ns
            t_last = (int(stamps[lim - 1]) - self._t0_ns) * 1e-9
            covered = phase == "fine" and t_last >= self._fine_end_s() - 1e-9
            if final or covered or stamps[lim - 1] >= last_end:
                n = lim
            else:
                n = int(np.count_nonzero(step < step[-1]))
            self._pending = [(stamps[n:], w[n:], f[n:], th[n:])] if n < len(stamps) else []
            if n:
                self._process(stamps[:n], w[:n], f[:n], th[:n], step[:n])
            if not n or self.phase == phase:
                break
        if self.phase == "done" and self._pending:
            left = len(self._pending[0][0])
            self.stats.skipped += left
            self.stats.used -= left
            self._pending = []

    # ------------------------------------------------------------------ processing
    def _start_coarse(self, stamp_ns: int, w0, f0, theta0: float) -> None:
        lat, _, h = self._site
        self._lat = math.radians(lat)
        self._earth = EarthFrameRotation(self._lat)
        self._omega_ie_n = omega_ie_n(self._lat)
        cfg = self.cfg
        g0 = normal_gravity(cfg.gravity_model, self._lat, h)
        if cfg.compensate_dov:
            self._f_n_model = specific_force_n(g0 + cfg.dg_mgal * MGAL, cfg.eta_arcsec * ARCSEC,
                                               cfg.xi_arcsec * ARCSEC)
        else:
            self._f_n_model = specific_force_n(g0)
        self._t0_ns = stamp_ns
        self._att = InertialAttitude(w0)
        self._coarse = CoarseAligner(self._earth, self._f_n_model)
        terms0 = EncoderLsq.terms(np.array([theta0]), np.asarray(f0, dtype=float)[None])
        self._lsq.add(np.zeros(1), terms0, np.zeros(1, dtype=np.int64))
        self._gyro_lsq.add_sums(GyroLsq.terms(np.array([theta0]), np.asarray(w0, dtype=float)[None])[0])
        Q0, w0_b, _ = self._moving.add(np.zeros(1), np.asarray(w0, dtype=float)[None],
                                       np.asarray(f0, dtype=float)[None], np.array([theta0]), np.eye(3)[None],
                                       np.zeros(1, dtype=np.int64))
        self._coarse_chunks = [_Chunk(0.0, 0.0, np.zeros(3), np.eye(3), np.eye(3), theta0, Q0[0],
                                      np.zeros((3, 3)), 1, w0_b[0])]
        self._last = (0.0, np.eye(3), np.asarray(f0, dtype=float).copy(), theta0)
        if self._comp is not None:
            self._comp.add_first(0.0, float(w0[2]), theta0)
            self._comp.add_samples(np.zeros(1), np.array([theta0]), np.asarray(f0, dtype=float)[None],
                                   np.array([float(w0[2])]), np.zeros(1, dtype=np.int64))
        self.phase = "coarse"

    def _process(self, stamps, w, f, th, step) -> None:
        """Strapdown, specific force in i_p0 and the estimator sums for complete steps, then the
        per-step stages in order."""
        t = (stamps - self._t0_ns) * 1e-9
        t_prev, _, f_prev_ip0, _ = self._last
        tt = np.concatenate([[t_prev], t])
        dt = np.diff(tt)
        C = self._att.propagate(w, dt)
        Q, omega_b, theta_dot = self._moving.add(t, w, f, th, C, step)
        f_ip0 = np.einsum("kij,kj->ki", C, f)
        ff = np.vstack([f_prev_ip0[None], f_ip0])
        incr = 0.5 * (ff[:-1] + ff[1:]) * dt[:, None]
        starts = np.flatnonzero(np.concatenate([[True], step[1:] != step[:-1]]))
        ends = np.concatenate([starts[1:], [len(t)]]) - 1
        S = np.add.reduceat(incr, starts, axis=0)
        C_sum = np.add.reduceat(C, starts, axis=0)
        Q_sum = np.add.reduceat(Q, starts, axis=0)
        Qthd_sum = np.add.reduceat(Q * theta_dot[:, None, None], starts, axis=0)
        lsq_terms = EncoderLsq.terms(th, f)
        self._lsq.add(t, lsq_terms, step)
        gyro_sums = np.add.reduceat(GyroLsq.terms(th, w), starts, axis=0)
        counts = (ends - starts + 1).astype(float)
        if self._lsq_turning is not None:
            self._lsq_turning.add(t, lsq_terms * (np.abs(w[:, 2]) > TURNING_RPS).astype(float)[:, None], step)
        comp = self._comp
        if comp is not None:
            comp.add_samples(t, th, f, w[:, 2], step)
        prev = t_prev
        for j, k1 in enumerate(ends.tolist()):
            chunk = _Chunk(prev, float(t[k1]), S[j], C_sum[j] / counts[j], C[k1], float(th[k1]), Q_sum[j],
                           Qthd_sum[j], int(counts[j]), omega_b[k1])
            prev = chunk.t_end
            self._last = (chunk.t_end, chunk.C_last, f_ip0[k1], chunk.theta_end)
            self._gyro_lsq.add_sums(gyro_sums[j])
            if comp is not None:
                k0 = starts[j]
                comp.add_chunk(t[k0:k1 + 1], w[k0:k1 + 1, 2], th[k0:k1 + 1])
            self._stage(chunk)
            if self.phase == "done":
                dropped = len(t) - 1 - k1
                self.stats.skipped += dropped
                self.stats.used -= dropped
                return

    def _stage(self, chunk: _Chunk) -> None:
        if self.phase == "coarse":
            self._coarse.add(chunk.t_end, chunk.S)
            self._coarse_chunks.append(chunk)
            self._reuse.append(chunk)
            while self._reuse and self._reuse[0].t_prev < chunk.t_end - self.cfg.reuse_s - 1e-9:
                self._reuse.popleft()
            if chunk.t_end >= self.cfg.coarse_s - 1e-9:
                self._end_coarse()
        elif self.phase == "fine":
            self._fine_step(chunk)
        if self.cfg.target_dov_sigma_arcsec > 0.0 and self.phase != "done" and self._target_reached():
            self._time_to_target = chunk.t_end
            if self.phase == "coarse":
                self._end_coarse()
            if self.phase != "done":
                self._freeze()

    def _end_coarse(self) -> None:
        self._A = self._coarse.solve()
        self._kf = FineAlignmentFilter(self._filter_noise(), self._omega_ie_n)
        self._v = np.zeros(3)
        self.phase = "fine"
        t_end = self._coarse.duration
        replay = [c for c in self._reuse if c.t_prev >= t_end - self.cfg.reuse_s - 1e-9]
        self._reuse.clear()
        self._fine_t0 = replay[0].t_prev if replay else t_end
        first = replay[0] if replay else None
        self._fine_mark = (first.t_end, first.theta_end) if first else (t_end, self._last[3])
        self._start_mean_attitude()
        if self._comp is not None:
            self._calibrate_filter_start()
        if self.cfg.fine_s <= 0.0:
            self._freeze()
            return
        for chunk in replay:
            self._fine_step(chunk)
            if self.phase == "done":
                break

    def _start_mean_attitude(self) -> None:
        """At the filter's start: the data before it enter the mean attitude with the coarse frame, and
        the filter's ``psi`` its integral of the misalignment, carried back through eq. 70:
        ``phi(t) = phi_0 + (t_0 - t) omega_ie x phi_0 + int_t^t0 C_p^n eps ds`` (minus the ARW), so
        ``psi_0 = t_0 phi_0 + t_0^2 / 2 [omega_ie x] phi_0 + int_0^t0 s C_p^n(s) ds eps + nu``,
        ``var(nu) = ARW^2 t_0^3 / 3``. Also the lever arm for the zero-velocity update, when the base
        moves."""
        A, t0 = self._A, self._fine_t0
        J_eps = np.zeros((3, 3))
        for c in self._coarse_chunks:
            if c.t_end > t0 + 1e-9:
                continue
            t_mid = 0.5 * (c.t_prev + c.t_end)
            self._frames.add(self._earth.C_in0_n(t_mid), A, c.n)
            J_eps += t_mid * (c.t_end - c.t_prev) * (A @ c.C_mean)
        self._coarse_chunks = []
        J = np.zeros((3, PSI.start))
        J[:, PHI] = t0 * np.eye(3) + 0.5 * t0 * t0 * skew(self._omega_ie_n)
        J[:, EPS] = J_eps
        arw = self.cfg.gyro_arw_dpsh * DPSH
        self._kf.set_integral_prior(J, arw * arw * t0**3 / 3.0 * np.eye(3))
        model, _ = self._motion(A)
        if model == "moving":
            sol = self._moving.solve(A.T @ self._omega_ie_n,
                                     self.cfg.accel_vrw_ug_rthz * UG / math.sqrt(self.nominal_dt or 0.01))
            if sol is not None:
                self._lever_m = sol.lever_arm_m.copy()

    def _fine_step(self, ch: _Chunk) -> None:
        """One Kalman step (eqs. 70-75) over a pre-integrated chunk, then feedback.

        Over one step (0.1 s) ``C_{i_n0}^n`` turns by ``w_ie T`` (7e-6 rad); it is taken at mid-step,
        which is exact to first order since the step's specific force is symmetric about it.
        """
        T = ch.t_end - ch.t_prev
        E_mid = self._earth.C_in0_n(0.5 * (ch.t_prev + ch.t_end))
        C_ip0_n = E_mid @ self._A
        # Velocity error in n (eq. 71). The vertical channel is not observed (Z = [V_E, V_N]) and only
        # integrates the gravity-model error (a gravity anomaly): it is held at zero so that it cannot
        # leak into the horizontal through Coriolis terms; with ~mm/s horizontal errors the Coriolis
        # terms are below 1e-7 m/s^2 and, as in eq. 71, left out.
        self._v = self._v + C_ip0_n @ ch.S - self._f_n_model * T
        self._v[2] = 0.0
        kf = self._kf
        # The frame this step's samples were computed in (before feedback), for the mean attitude.
        self._frames.add(E_mid, self._A, ch.n)
        kf.predict(C_ip0_n @ ch.C_mean, self._f_n_model, T)
        v_obs = self._v[:2]
        C_n_in0 = self._earth.C_n_in0(ch.t_end)
        if self._lever_m.any():  # the IMU point moves on a turning base: omega x r (in b), into n
            C_b_n_end = C_n_in0.T @ self._A @ ch.C_last @ rot_z(ch.theta_end).T
            v_obs = v_obs - (C_b_n_end @ np.cross(ch.omega_b_last, self._lever_m))[:2]
        kf.update(v_obs)
        phi, dv = kf.take_feedback()
        self._v = self._v - dv
        self._A = C_n_in0 @ rotvec_to_dcm(phi) @ C_n_in0.T @ self._A
        C_b_n = C_n_in0.T @ self._A @ ch.C_last @ rot_z(ch.theta_end).T
        self._revolution.add(ch.theta_end, C_b_n)
        if ch.t_end >= self._fine_end_s() - 1e-9:
            self._freeze()

    def _freeze(self) -> None:
        self.phase = "done"
        self._moving.reference_sums.close()
        if self._comp is not None:
            self._apply_encoder_calibration()
        self._final = self._compute_result()

    # ------------------------------------------------------------------ output
    def finish(self) -> AlignmentResult:
        """End of data: process what is buffered, close the current phase and return the result."""
        if self.phase in ("coarse", "fine"):
            self._cut_chunks(final=True)
        if self.phase == "coarse" and self._coarse is not None and self._coarse.duration >= MIN_COARSE_S:
            self._end_coarse()
        if self.phase != "done":
            self._freeze()
        return self._final

    def result(self) -> AlignmentResult:
        """The estimates now (the frozen final values once ``done``)."""
        if self.phase == "done" and self._final is not None:
            self._final.stats = self.stats
            return self._final
        return self._compute_result()
