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

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .coarse import CoarseAligner
from .config import AlignmentConfig
from .dov_lsq import EncoderLsq
from .enums import Phase
from .heading_lsq import GyroLsq
from .ingest import Counts, StampPeriod
from .kalman import EPS, PHI, PSI, FineAlignmentFilter
from .pipeline_output import DG_CORRELATION_TIME_S, MIN_COARSE_S, Estimates, filter_noise
from .pipeline_stages import apply_encoder_calibration, calibrate_filter_start, target_reached
from .pipeline_state import AlignmentState, Chunk, LastSample, SiteFrame, StepFrames
from .result import AlignmentResult
from .rotations import quat_to_dcm, rot_z, rot_z_many, rotvec_to_dcm, skew
from .step_mean_zupt import StepMeanObservation, StepMeans, step_means
from .strapdown import InertialAttitude
from .units import DPSH, UG

__all__ = ["DG_CORRELATION_TIME_S", "MIN_COARSE_S", "AlignmentPipeline", "Phase"]

TURNING_RPS = math.radians(0.1)
"""|omega_z| above this (0.1 deg/s, ~25x the Earth rate) counts as turning (``lsq_turning_only``)."""

Stamps = NDArray[np.int64]
Rows = NDArray[np.float64]


class AlignmentPipeline:
    """Feed with :meth:`push`; read with :meth:`result`; close with :meth:`finish`.

    Holds the configuration, the site, the reference attitude, the counts and the sample period across
    alignments, and one :class:`~.pipeline_state.AlignmentState` per alignment (a restart makes a new
    one). The stages are methods here and functions in :mod:`.pipeline_stages`; the result is read from
    the state by :class:`~.pipeline_output.Estimates`, which changes nothing.
    """

    def __init__(self, cfg: AlignmentConfig | None = None, counts: Counts | None = None) -> None:
        """``counts``: the front end's (:class:`~.ingest.Counts`: ``used``, ``skipped`` and ``restarts``
        are filled here)."""
        self.cfg = cfg or AlignmentConfig()
        self.cfg.validate()
        self._site: tuple[float, float, float] | None = \
            (self.cfg.latitude_deg, self.cfg.longitude_deg, self.cfg.height_m) if self.cfg.has_site else None
        self._C_b_n_ref: NDArray[np.float64] | None = None
        self._stats = counts if counts is not None else Counts()
        self._period = StampPeriod()  # nominal_dt of the noise model, from this alignment's first steps
        self._last_ns: int | None = None
        self._interval_ns = int(round(self.cfg.kf_interval_s * 1e9))
        self._st = AlignmentState.new(self.cfg)

    # ------------------------------------------------------------------ configuration and control
    def set_site(self, latitude_deg: float, longitude_deg: float, height_m: float) -> None:
        """Site of the alignment; takes effect at the next coarse start (ignored once started)."""
        self._site = (float(latitude_deg), float(longitude_deg), float(height_m))

    @property
    def site(self) -> tuple[float, float, float] | None:
        return self._site

    def set_reference(self, q_bn_xyzw: ArrayLike) -> None:
        """True base attitude b -> n, for misalignment and DOV."""
        self._C_b_n_ref = quat_to_dcm(np.asarray(q_bn_xyzw, dtype=float))

    @property
    def stats(self) -> Counts:
        """The counts (the front end's when it gave them)."""
        return self._stats

    @property
    def phase(self) -> Phase:
        return self._st.phase

    @property
    def state(self) -> AlignmentState:
        """The current alignment's state (for inspection: change it only through the pipeline)."""
        return self._st

    @property
    def nominal_dt(self) -> float | None:
        """Nominal sample period (s) learnt from the first intervals, or None before."""
        return self._period.dt

    @property
    def end_stamp_ns(self) -> int | None:
        """Stamp of the last sample the alignment used, once it is done (None before)."""
        st = self._st
        if st.phase is not Phase.DONE or st.last is None or st.t0_ns is None:
            return None
        return st.t0_ns + int(round(st.last.t * 1e9))

    @property
    def has_reference(self) -> bool:
        return self._C_b_n_ref is not None

    def restart(self) -> None:
        """Start a new alignment: state and counters reset (``restarts`` keeps counting)."""
        self._stats.new_alignment()
        self._period.reset()
        self._last_ns = None
        self._st = AlignmentState.new(self.cfg)

    def _done(self) -> bool:
        return self._st.phase is Phase.DONE

    def _estimates(self) -> Estimates:
        return Estimates(self.cfg, self._st, self._C_b_n_ref, self.nominal_dt)

    def _t0(self) -> int:
        t0 = self._st.t0_ns
        assert t0 is not None, "the coarse alignment has not started"
        return t0

    def _site_frame(self) -> SiteFrame:
        site = self._st.site
        assert site is not None, "the coarse alignment has not started"
        return site

    # ------------------------------------------------------------------ input
    def push_limit(self, stamp_ns: Stamps) -> int:
        """How many of these sorted stamps a push may hold without running past the filter step that
        ends the current phase, plus one sample (the one that completes that step). A caller that cuts
        its pushes there sees a phase change at the same sample for any split of the data, so whatever
        it counts beside the pipeline stops at the same place too."""
        st = self._st
        n = len(stamp_ns)
        if st.phase is Phase.DONE:
            return 0
        if st.t0_ns is None or not st.phase.aligning:
            if st.start_ns is None or self._site is None:
                return min(n, 1)
            start = st.start_ns + int(self.cfg.wait_s * 1e9)
            return min(n, int(np.searchsorted(stamp_ns, start)) + 1)
        if self.cfg.target_dov_sigma_arcsec > 0.0:
            # any filter step may reach the target and end the alignment: one step at a time
            return min(self._step_cut(stamp_ns, 0), self._phase_cut(stamp_ns))
        return self._phase_cut(stamp_ns)

    def _step_cut(self, stamp_ns: Stamps, k: int) -> int:
        """The samples up to the end of sample k's filter step, plus the one that completes that step."""
        t0 = self._t0()
        n = len(stamp_ns)
        step = -((t0 - int(stamp_ns[k])) // self._interval_ns)
        grid_end = t0 + step * self._interval_ns
        m = int(np.searchsorted(stamp_ns, grid_end, side="right"))
        # A sample exactly at the step's end completes it; else the first sample after it does.
        return m if m and int(stamp_ns[m - 1]) == grid_end else min(n, m + 1)

    def _phase_cut(self, stamp_ns: Stamps) -> int:
        """How many of these sorted stamps the current phase takes: in the coarse alignment those up to the
        step that ends it (plus the sample completing that step); in the fine alignment those up to the
        sample that covers its timeline to within a sample period (:meth:`_fine_end_s`); all when the
        end is not among them."""
        n = len(stamp_ns)
        t = (stamp_ns - self._t0()) * 1e-9
        if self._st.phase is Phase.FINE:
            return min(n, int(np.searchsorted(t >= self._fine_end_s() - 1e-9, True)) + 1)
        k = int(np.searchsorted(t >= self.cfg.coarse_s - 1e-9, True))  # first sample at or past the end
        return n if k >= n else self._step_cut(stamp_ns, k)

    def _fine_end_s(self) -> float:
        """Where the fine alignment (the alignment) ends, s from the coarse start: ``fine_s`` after its
        start, less one sample period. A timeline covered to within a sample period is complete: a 100 Hz
        run of 360 s ends with its sample at 359.99 s and must not wait for one at 360 s that never comes
        (replay would finish it there at the end of the bag; a node would wait forever)."""
        dt = self.nominal_dt or 0.0
        return self._st.fine_t0 + self.cfg.fine_s - dt * (1.0 + 1e-3)

    def push(self, stamp_ns: ArrayLike, omega_p: ArrayLike, f_p: ArrayLike, theta: ArrayLike | None = None
             ) -> None:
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
                self._stats.skipped += n - k
                return
            sl = slice(k, k + m)
            self._push_checked(stamps[sl], w[sl], f[sl], None if th is None else th[sl])
            k += m

    def _push_checked(self, stamps: Stamps, w: Rows, f: Rows, th: Rows | None) -> None:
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

    def _accept(self, stamps: Stamps, w: Rows, f: Rows, th_in: Rows | None) -> None:
        st, stats = self._st, self._stats
        n = len(stamps)
        if st.phase is Phase.DONE or self._site is None:
            stats.skipped += n
            return
        th = np.zeros(n) if th_in is None else th_in
        if st.start_ns is None:
            st.start_ns = int(stamps[0])
        if st.t0_ns is None:
            begin = int(np.searchsorted(stamps, st.start_ns + int(self.cfg.wait_s * 1e9)))
            stats.skipped += begin
            if begin == n:
                return
            stamps, w, f, th = stamps[begin:], w[begin:], f[begin:], th[begin:]
            self._start_coarse(self._site, int(stamps[0]), w[0], f[0], float(th[0]))
            stats.used += 1
            stamps, w, f, th = stamps[1:], w[1:], f[1:], th[1:]
            if not len(stamps):
                return
        stats.used += len(stamps)
        st.pending.append((stamps, w, f, th))
        self._cut_chunks(final=False)

    def _cut_chunks(self, final: bool) -> None:
        """Process every complete grid step in the buffer (all at once: the per-sample work is
        vectorised over the whole block, only the filter steps loop), one phase at a time
        (:meth:`_phase_cut`: where the fine alignment ends is known once the coarse one has)."""
        st = self._st
        t0 = self._t0()
        while st.pending and st.phase.aligning:
            phase = st.phase
            if len(st.pending) > 1:
                stamps, w, f, th = (np.concatenate(a) for a in zip(*st.pending))
            else:
                stamps, w, f, th = st.pending[0]
            lim = self._phase_cut(stamps)
            # Step m holds the samples with t0 + (m-1) I < stamp <= t0 + m I; it is complete once a
            # sample at or after its end exists, or (the last one) once the fine timeline is covered.
            step = -((t0 - stamps[:lim]) // self._interval_ns)
            last_end = t0 + int(step[-1]) * self._interval_ns
            t_last = (int(stamps[lim - 1]) - t0) * 1e-9
            covered = phase is Phase.FINE and t_last >= self._fine_end_s() - 1e-9
            if final or covered or stamps[lim - 1] >= last_end:
                n = lim
            else:
                n = int(np.count_nonzero(step < step[-1]))
            st.pending = [(stamps[n:], w[n:], f[n:], th[n:])] if n < len(stamps) else []
            if n:
                self._process(stamps[:n], w[:n], f[:n], th[:n], step[:n])
            if not n or st.phase is phase:
                break
        if st.phase is Phase.DONE and st.pending:
            left = len(st.pending[0][0])
            self._stats.skipped += left
            self._stats.used -= left
            st.pending = []

    # ------------------------------------------------------------------ processing
    def _start_coarse(self, site: tuple[float, float, float], stamp_ns: int, w0: Rows, f0: Rows,
                      theta0: float) -> None:
        st = self._st
        lat, _, h = site
        frame = st.site = SiteFrame.at(self.cfg, lat, h)
        st.t0_ns = stamp_ns
        st.att = InertialAttitude(w0)
        st.coarse = CoarseAligner(frame.earth, frame.f_n_model)
        terms0 = EncoderLsq.terms(np.array([theta0]), np.asarray(f0, dtype=float)[None])
        st.lsq.add(np.zeros(1), terms0, np.zeros(1, dtype=np.int64))
        st.gyro_lsq.add_sums(GyroLsq.terms(np.array([theta0]), np.asarray(w0, dtype=float)[None])[0])
        Q0, w0_b, _ = st.moving.add(np.zeros(1), np.asarray(w0, dtype=float)[None],
                                    np.asarray(f0, dtype=float)[None], np.array([theta0]), np.eye(3)[None],
                                    np.zeros(1, dtype=np.int64))
        st.coarse_chunks = [Chunk(0.0, 0.0, np.zeros(3), np.eye(3), np.eye(3), theta0, Q0[0],
                                  np.zeros((3, 3)), 1, 0.0, np.eye(3), np.eye(3), rot_z(theta0).T,
                                  np.zeros((3, 8)))]
        st.last = LastSample(0.0, np.eye(3), np.asarray(f0, dtype=float).copy(), theta0)
        if st.comp is not None:
            st.comp.add_first(0.0, float(w0[2]), theta0)
            st.comp.add_samples(np.zeros(1), np.array([theta0]), np.asarray(f0, dtype=float)[None],
                                np.array([float(w0[2])]), np.zeros(1, dtype=np.int64))
        st.phase = Phase.COARSE

    def _process(self, stamps: Stamps, w: Rows, f: Rows, th: Rows, step: Stamps) -> None:
        """Strapdown, specific force in i_p0 and the estimator sums for complete steps, then the
        per-step stages in order."""
        st = self._st
        assert st.last is not None and st.att is not None
        t = np.asarray((stamps - self._t0()) * 1e-9, dtype=np.float64)  # (no copy: the dtype, typed)
        t_prev, _, f_prev_ip0, _ = st.last
        tt = np.concatenate([[t_prev], t])
        dt = np.diff(tt)
        C = st.att.propagate(w, dt)
        Q, omega_b, theta_dot = st.moving.add(t, w, f, th, C, step)
        f_ip0 = np.einsum("kij,kj->ki", C, f)
        ff = np.vstack([f_prev_ip0[None], f_ip0])
        incr = 0.5 * (ff[:-1] + ff[1:]) * dt[:, None]
        starts = np.flatnonzero(np.concatenate([[True], step[1:] != step[:-1]]))
        ends = np.concatenate([starts[1:], [len(t)]]) - 1
        S = np.add.reduceat(incr, starts, axis=0)
        means = step_means(incr, t, starts, ends, Q, omega_b)
        C_sum = np.add.reduceat(C, starts, axis=0)
        Q_sum = np.add.reduceat(Q, starts, axis=0)
        Qthd_sum = np.add.reduceat(Q * theta_dot[:, None, None], starts, axis=0)
        lsq_terms = EncoderLsq.terms(th, f)
        st.lsq.add(t, lsq_terms, step)
        gyro_sums = np.add.reduceat(GyroLsq.terms(th, w), starts, axis=0)
        counts = (ends - starts + 1).astype(float)
        if st.lsq_turning is not None:
            st.lsq_turning.add(t, lsq_terms * (np.abs(w[:, 2]) > TURNING_RPS).astype(float)[:, None], step)
        comp = st.comp
        if comp is not None:
            comp.add_samples(t, th, f, w[:, 2], step)
            comp.queue_steps(t, w[:, 2], th, ends)
        # per step, what depends on time alone (the fine stage's frames): one call for the block
        t_end = t[ends]
        earth = self._site_frame().earth
        frames = StepFrames(earth.C_in0_n_many(0.5 * (np.concatenate([[t_prev], t_end[:-1]]) + t_end)),
                            np.swapaxes(earth.C_in0_n_many(t_end), 1, 2),
                            C[ends] @ np.swapaxes(rot_z_many(th[ends]), 1, 2))
        try:
            self._steps(t, S, C_sum, C, th, Q_sum, Qthd_sum, counts, means, f_ip0, gyro_sums, ends, t_prev,
                        frames)
        finally:
            if comp is not None:
                comp.end_steps()

    def _steps(self, t: Rows, S: Rows, C_sum: Rows, C: Rows, th: Rows, Q_sum: Rows, Qthd_sum: Rows,
               counts: Rows, means: StepMeans, f_ip0: Rows, gyro_sums: Rows, ends: Stamps, t_prev: float,
               frames: StepFrames) -> None:
        """The per-step stages of a block, in order."""
        st, comp = self._st, self._st.comp
        prev = t_prev
        lag, tau, lever_rate = means
        E_mid, C_n_in0_end, C_last_rz = frames
        C_mean = C_sum / counts[:, None, None]
        t_end, th_end, n, tau_l = t[ends].tolist(), th[ends].tolist(), counts.tolist(), tau.tolist()
        in_ip0 = np.concatenate([S[:, :, None], lag[:, :, None], C_mean, lever_rate], axis=2)
        for j, k1 in enumerate(ends.tolist()):
            chunk = Chunk(prev, t_end[j], S[j], C_mean[j], C[k1], th_end[j], Q_sum[j], Qthd_sum[j], int(n[j]),
                          tau_l[j], E_mid[j], C_n_in0_end[j], C_last_rz[j], in_ip0[j])
            prev = chunk.t_end
            st.last = LastSample(chunk.t_end, chunk.C_last, f_ip0[k1], chunk.theta_end)
            st.gyro_lsq.add_sums(gyro_sums[j])
            if comp is not None:
                comp.next_step()
            self._stage(chunk)
            if self._done():
                dropped = len(t) - 1 - k1
                self._stats.skipped += dropped
                self._stats.used -= dropped
                return

    def _stage(self, chunk: Chunk) -> None:
        st, cfg = self._st, self.cfg
        if st.phase is Phase.COARSE:
            assert st.coarse is not None
            st.coarse.add(chunk.t_end, chunk.S)
            st.coarse_chunks.append(chunk)
            st.reuse.append(chunk)
            while st.reuse and st.reuse[0].t_prev < chunk.t_end - cfg.reuse_s - 1e-9:
                st.reuse.popleft()
            if chunk.t_end >= cfg.coarse_s - 1e-9:
                self._end_coarse()
        elif st.phase is Phase.FINE:
            self._fine_step(chunk)
        if cfg.target_dov_sigma_arcsec > 0.0 and not self._done() and target_reached(self._estimates()):
            st.time_to_target = chunk.t_end
            if st.phase is Phase.COARSE:
                self._end_coarse()
            if not self._done():
                self._freeze()

    def _end_coarse(self) -> None:
        st, cfg = self._st, self.cfg
        assert st.coarse is not None and st.last is not None
        st.A = st.coarse.solve()
        st.kf = FineAlignmentFilter(filter_noise(cfg), self._site_frame().omega_ie_n)
        st.observation = StepMeanObservation(self._site_frame().f_n_model, st.kf.dg_on)
        st.v = (0.0, 0.0, 0.0)
        st.phase = Phase.FINE
        t_end = st.coarse.duration
        replay = [c for c in st.reuse if c.t_prev >= t_end - cfg.reuse_s - 1e-9]
        st.reuse.clear()
        st.fine_t0 = replay[0].t_prev if replay else t_end
        first = replay[0] if replay else None
        st.fine_mark = (first.t_end, first.theta_end) if first else (t_end, st.last.theta)
        self._start_mean_attitude()
        if st.comp is not None:
            calibrate_filter_start(st)
        if cfg.fine_s <= 0.0:
            self._freeze()
            return
        for chunk in replay:
            self._fine_step(chunk)
            if self._done():
                break

    def _start_mean_attitude(self) -> None:
        """At the filter's start: the data before it enter the mean attitude with the coarse frame, and
        the filter's ``psi`` its integral of the misalignment, carried back through eq. 70:
        ``phi(t) = phi_0 + (t_0 - t) omega_ie x phi_0 + int_t^t0 C_p^n eps ds`` (minus the ARW), so
        ``psi_0 = t_0 phi_0 + t_0^2 / 2 [omega_ie x] phi_0 + int_0^t0 s C_p^n(s) ds eps + nu``,
        ``var(nu) = ARW^2 t_0^3 / 3``. Also the lever arm for the zero-velocity update, when the base
        moves."""
        st = self._st
        site = self._site_frame()
        A, t0, kf = st.A, st.fine_t0, st.kf
        assert A is not None and kf is not None
        J_eps = np.zeros((3, 3))
        for c in st.coarse_chunks:
            if c.t_end > t0 + 1e-9:
                continue
            t_mid = 0.5 * (c.t_prev + c.t_end)
            st.frames.add(site.earth.C_in0_n(t_mid), A, c.n)
            J_eps += t_mid * (c.t_end - c.t_prev) * (A @ c.C_mean)
        st.coarse_chunks = []
        J = np.zeros((3, PSI.start))
        J[:, PHI] = t0 * np.eye(3) + 0.5 * t0 * t0 * skew(site.omega_ie_n)
        J[:, EPS] = J_eps
        arw = self.cfg.gyro_arw_dpsh * DPSH
        kf.set_integral_prior(J, arw * arw * t0**3 / 3.0 * np.eye(3))
        model, _ = self._estimates().motion(A)
        if model == "moving":
            sol = st.moving.solve(A.T @ site.omega_ie_n,
                                  self.cfg.accel_vrw_ug_rthz * UG / math.sqrt(self.nominal_dt or 0.01))
            if sol is not None:
                st.lever_m = sol.lever_arm_m.copy()

    def _fine_step(self, ch: Chunk) -> None:
        """One Kalman step (eqs. 70-75) over a pre-integrated chunk, then feedback.

        Over one step (0.1 s) ``C_{i_n0}^n`` turns by ``w_ie T`` (7e-6 rad); it is taken at mid-step,
        which is exact to first order since the step's specific force is symmetric about it.
        """
        st = self._st
        site = self._site_frame()
        kf, A, H = st.kf, st.A, st.observation
        assert kf is not None and A is not None and H is not None
        T = ch.t_end - ch.t_prev
        E_mid = ch.E_mid
        C_ip0_n = E_mid.dot(A)
        # Velocity error in n (eq. 71). The vertical channel is not observed (Z = [V_E, V_N]) and only
        # integrates the gravity-model error (a gravity anomaly): it is held at zero so that it cannot
        # leak into the horizontal through Coriolis terms; with ~mm/s horizontal errors the Coriolis
        # terms are below 1e-7 m/s^2 and, as in eq. 71, left out.
        in_n = C_ip0_n.dot(ch.in_ip0)  # S, lag, C_mean and lever_rate in n, one product
        (S_e, lag_e, *_), (S_n, lag_n, *_), _ = in_n.tolist()  # (the 3-vectors in floats from here)
        fn_e, fn_n, _ = site.f_n_model.tolist()
        v_e, v_n, _ = st.v
        v_e, v_n = v_e + S_e - fn_e * T, v_n + S_n - fn_n * T  # (V_U held at zero)
        # The frame this step's samples were computed in (before feedback), for the mean attitude.
        st.frames.add(E_mid, A, ch.n)
        C_p_n_mean = in_n[:, 2:5]
        kf.predict(C_p_n_mean, site.f_n_model, T)
        # The velocity averaged over the step (step_mean_zupt), less the IMU point's own velocity
        # omega x r on a turning base with a lever arm.
        r_e, r_n = 0.0, 0.0
        if st.lever_m is not None:
            r_e, r_n, _ = in_n[:, 5:].dot(st.lever_m).tolist()
        kf.update(np.array((v_e - (lag_e + r_e), v_n - (lag_n + r_n))), H(ch.tau, C_p_n_mean))
        phi, dv = kf.take_feedback()
        C_n_in0 = ch.C_n_in0_end
        dv_e, dv_n, dv_u = dv.tolist()
        st.v = (v_e - dv_e, v_n - dv_n, 0.0 - dv_u)
        # C <- (I + [phi x]) C in n at the step's end. (A carries every step's round-off on to the end: in
        # this form, as since the filter was written, so that its last bits are those of earlier figures;
        # ndarray.dot gives matmul's bits here)
        A = st.A = C_n_in0.dot(rotvec_to_dcm(phi)).dot(C_n_in0.T).dot(A)
        st.revolution.add(ch.theta_end, C_n_in0.T, A, ch.C_last_rz)  # (their product formed when needed)
        if ch.t_end >= self._fine_end_s() - 1e-9:
            self._freeze()

    def _freeze(self) -> None:
        st = self._st
        st.phase = Phase.DONE
        st.moving.reference_sums.close()
        if st.comp is not None:
            apply_encoder_calibration(self.cfg, st)
        st.final = self._estimates().compute_result(self._stats)

    # ------------------------------------------------------------------ output
    def finish(self) -> AlignmentResult:
        """End of data: process what is buffered, close the current phase and return the result."""
        st = self._st
        if st.phase.aligning:
            self._cut_chunks(final=True)
        if st.phase is Phase.COARSE and st.coarse is not None and st.coarse.duration >= MIN_COARSE_S:
            self._end_coarse()
        if st.phase is not Phase.DONE:
            self._freeze()
        assert st.final is not None
        return st.final

    def result(self) -> AlignmentResult:
        """The estimates now (the frozen final values once ``done``); reads the state, changes nothing
        (the final result carries this pipeline's counts, :attr:`stats`, as it was built with them)."""
        final = self._st.final
        if self._st.phase is Phase.DONE and final is not None:
            return final
        return self._estimates().compute_result(self._stats)
