"""The simulator: exact truth + sensor errors, sample by sample, in blocks of any size.

Sample k (k = 0 .. n_samples-1, n_samples = round(duration_s * rate_hz)) has the stamp
`start_ns + round(k * 1e9 / rate_hz)` (int64 ns, half to even like Python's round; the rate is taken
as the nearest fraction with denominator <= 1000, exact for integer rates) and is evaluated at
`t_k = (stamp_k - start_ns) / 1e9` seconds after sample 0, so the physics is exactly at the stamp.

Usage:
    sim = Simulator(load_sim_config("config/sim_table1.yaml"), seed=None)
    for blk in sim.blocks(10000):
        blk.stamp_ns, blk.omega_p, blk.f_p, blk.theta, blk.theta_dot

Output is a pure function of (config, seed, k): the same seed gives identical samples whatever the
block size (see imu_sim_ros.sensors for the noise layout).

Base motion (the config's `motion` section, imu_sim_ros.motion): `base_C_b_n(t)`, `base_omega_nb_b(t)`,
`base_alpha_nb_b(t)` and the IMU point's `imu_position_n(t)`, `imu_velocity_n(t)`, `imu_accel_n(t)`
are exact at any t; `truth.C_b_n` is then the reference attitude (`reference_C_b_n()`, the chordal L2
mean over the samples before the first bump) and `truth.C_b_n_centre` the configured one;
`motion_summary()` gives the figures. Without motion every sample is what the static model gives,
bit for bit.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from .attitude import nearest_rotation, quat_from_dcm, rot_z_batch
from .config import SimConfig
from .config_motion import BASE_AXES, ENU_AXES
from .motion import BaseMotion, BaseRotation, rotvec_of
from .sensors import (
    STREAM_ACCEL,
    STREAM_ACCEL_GM,
    STREAM_ENCODER,
    STREAM_GYRO,
    STREAM_GYRO_GM,
    ChunkedNormal,
    GaussMarkov,
    SensorErrors,
    measure_accel,
    measure_gyro,
)
from .truth import (
    C_p_n,
    Truth,
    b_to_p_rows,
    build_truth,
    centre_attitude,
    ideal_gyro,
    ideal_gyro_moving,
    ideal_specific_force,
    ideal_specific_force_moving,
)
from .turntable import TurntableProfile
from .units import ARCSEC, G_STD

REFERENCE_CHUNK: int = 20_000
"""Samples per chunk when the reference attitude and the motion summary sweep the run."""


@dataclass(frozen=True)
class SampleBlock:
    """Consecutive samples. Arrays have N rows; `t_s` is seconds since sample 0 (extra field)."""

    stamp_ns: np.ndarray  # (N,) int64
    omega_p: np.ndarray  # (N,3) rad/s, omega_ip^p as measured
    f_p: np.ndarray  # (N,3) m/s^2, specific force as measured
    theta: np.ndarray  # (N,) rad, encoder reading (time offset, noise, quantization)
    theta_dot: np.ndarray  # (N,) rad/s, true table rate at the encoder's (offset) time
    t_s: np.ndarray  # (N,) s since sample 0

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])


@dataclass(frozen=True)
class IdealSamples:
    """Error-free samples at given times: truth only (no size effect, no sensor errors), base motion
    included (imu_sim_ros.truth)."""

    t_s: np.ndarray
    omega_p: np.ndarray  # C_n^p omega_ie^n + theta_dot e_z (+ the base rate, on a moving base)
    f_p: np.ndarray  # C_n^p f_n (+ the IMU point's acceleration and Coriolis term, on a moving base)
    theta: np.ndarray
    theta_dot: np.ndarray
    theta_ddot: np.ndarray
    omega_np_p: np.ndarray | None = None  # moving base: rate of p against n, in p (size effect)
    alpha_np_p: np.ndarray | None = None  # moving base: its derivative


@dataclass(frozen=True)
class BaseKinematics:
    """The base and the IMU point at given times (n = ENU at the pivot's mean position)."""

    C_b_n: np.ndarray  # (N,3,3) base attitude b -> n
    omega_nb_b: np.ndarray  # (N,3) rad/s
    alpha_nb_b: np.ndarray  # (N,3) rad/s^2
    p_n: np.ndarray  # (N,3) m, IMU point relative to the pivot's mean position
    v_n: np.ndarray  # (N,3) m/s
    a_n: np.ndarray  # (N,3) m/s^2


def sample_offsets_ns(k: np.ndarray, rate_hz: float) -> np.ndarray:
    """round(k * 1e9 / rate_hz) in exact int64 arithmetic (half to even), rate as p/q with q <= 1000."""
    fr = Fraction(rate_hz).limit_denominator(1000)
    P, Q = 1_000_000_000 * fr.denominator, fr.numerator
    kk = np.asarray(k, dtype=np.int64)
    a, b = np.divmod(kk, Q)
    q, r = np.divmod(b * P, Q)
    up = (2 * r > Q) | ((2 * r == Q) & (q % 2 == 1))
    return a * P + q + up.astype(np.int64)


class Simulator:
    """IMU + turntable simulator of one configuration (see the module docstring)."""

    def __init__(self, cfg: SimConfig, seed: int | None = None) -> None:
        self.cfg: SimConfig = cfg
        self.seed: int = cfg.seed if seed is None else int(seed)
        self.motion: BaseMotion = BaseMotion(cfg.motion, self.seed)
        self.C_b_n_centre: np.ndarray = centre_attitude(cfg)
        self.profile: TurntableProfile = TurntableProfile(cfg.turntable.sequence, cfg.turntable.accel_deg_s2)
        self.errors: SensorErrors = SensorErrors.from_config(cfg.imu)
        self.rate_hz: float = cfg.time.rate_hz
        self.n_samples: int = cfg.time.n_samples
        self.start_ns: int = cfg.time.start_ns
        self.duration_s: float = cfg.time.duration_s
        self.truth: Truth = build_truth(cfg, self.reference_C_b_n() if self.motion.active else None)
        self._summary: dict | None = None
        self._noise_gyro = ChunkedNormal(self.seed, STREAM_GYRO, 3)
        self._noise_accel = ChunkedNormal(self.seed, STREAM_ACCEL, 3)
        self._noise_enc = ChunkedNormal(self.seed, STREAM_ENCODER, 1)
        e = self.errors
        self._gm_gyro = GaussMarkov(self.seed, STREAM_GYRO_GM, e.gyro_gm_sigma_rps, e.gyro_gm_tau_s,
                                    self.rate_hz) if np.any(e.gyro_gm_sigma_rps) else None
        self._gm_accel = GaussMarkov(self.seed, STREAM_ACCEL_GM, e.accel_gm_sigma_mps2, e.accel_gm_tau_s,
                                     self.rate_hz) if np.any(e.accel_gm_sigma_mps2) else None

    # --- time -----------------------------------------------------------------------------
    def offsets_ns(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Stamp offsets from sample 0 (int64 ns) of samples [start, stop)."""
        stop = self.n_samples if stop is None else stop
        return sample_offsets_ns(np.arange(start, stop, dtype=np.int64), self.rate_hz)

    def stamps_ns(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Stamps (int64 ns) of samples [start, stop)."""
        return self.start_ns + self.offsets_ns(start, stop)

    def times_s(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Sample times (s since sample 0) of samples [start, stop)."""
        return self.offsets_ns(start, stop) / 1e9

    # --- exact truth ----------------------------------------------------------------------
    def truth_theta(self, t_s: np.ndarray | float) -> np.ndarray:
        """Exact table angle (rad) at t_s (s since sample 0)."""
        return self.profile.theta(t_s)

    def truth_theta_dot(self, t_s: np.ndarray | float) -> np.ndarray:
        """Exact table rate (rad/s) at t_s."""
        return self.profile.theta_dot(t_s)

    def truth_theta_ddot(self, t_s: np.ndarray | float) -> np.ndarray:
        """Exact table angular acceleration (rad/s^2) at t_s."""
        return self.profile.theta_ddot(t_s)

    def truth_C_p_n(self, t_s: np.ndarray | float) -> np.ndarray:
        """C_p^n = C_b^n(t) Rz(theta(t)), (N,3,3)."""
        theta = np.atleast_1d(self.profile.theta(t_s))
        if not self.motion.active:
            return C_p_n(self.truth, theta)
        return self.base_C_b_n(t_s) @ rot_z_batch(theta)

    # --- base motion ----------------------------------------------------------------------
    def _base_rotation(self, t: np.ndarray) -> BaseRotation:
        if not self.motion.active:
            n = t.shape[0]
            return BaseRotation(np.broadcast_to(self.C_b_n_centre, (n, 3, 3)).copy(), np.zeros((n, 3)),
                                np.zeros((n, 3)))
        rot = self.motion.rotation(t)
        return BaseRotation(self.C_b_n_centre @ rot.R, rot.omega, rot.alpha)

    def base_kinematics(self, t_s: np.ndarray | float) -> BaseKinematics:
        """The base attitude, its rates and the IMU point's motion at t_s (s since sample 0), exact."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        rot = self._base_rotation(t)
        pt = self.motion.imu_point(t, rot.R, rot)
        return BaseKinematics(rot.R, rot.omega, rot.alpha, pt.p, pt.v, pt.a)

    def base_C_b_n(self, t_s: np.ndarray | float) -> np.ndarray:
        """Exact base attitude C_b^n(t) = C_centre B(t) E(t), (N,3,3)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        if not self.motion.active:
            return self._base_rotation(t).R
        return self.C_b_n_centre @ self.motion.rotation_matrix(t)

    def base_omega_nb_b(self, t_s: np.ndarray | float) -> np.ndarray:
        """Exact base rate omega_nb^b (rad/s), (N,3): C^T dC/dt = [omega x]."""
        return self._base_rotation(np.atleast_1d(np.asarray(t_s, dtype=float))).omega

    def base_alpha_nb_b(self, t_s: np.ndarray | float) -> np.ndarray:
        """Exact base angular acceleration d(omega_nb^b)/dt (rad/s^2), (N,3), closed form."""
        return self._base_rotation(np.atleast_1d(np.asarray(t_s, dtype=float))).alpha

    def imu_position_n(self, t_s: np.ndarray | float) -> np.ndarray:
        """IMU point (turntable axis) in n relative to the pivot's mean position (m), (N,3)."""
        return self.base_kinematics(t_s).p_n

    def imu_velocity_n(self, t_s: np.ndarray | float) -> np.ndarray:
        """Its velocity (m/s), (N,3), closed form."""
        return self.base_kinematics(t_s).v_n

    def imu_accel_n(self, t_s: np.ndarray | float) -> np.ndarray:
        """Its acceleration (m/s^2), (N,3), closed form."""
        return self.base_kinematics(t_s).a_n

    def reference_window_s(self, t_start_s: float | None = None, t_end_s: float | None = None,
                           cut_at_bump: bool = True) -> tuple[float, float]:
        """[start, end) of the reference mean: default the whole run, cut at the first bump's start."""
        t0 = 0.0 if t_start_s is None else float(t_start_s)
        t1 = self.duration_s if t_end_s is None else float(t_end_s)
        if cut_at_bump:
            t1 = min(t1, self.motion.first_bump_s)
        return t0, t1

    def _sweep(self, t0: float, t1: float):
        """Sample times in [t0, t1), in chunks of REFERENCE_CHUNK samples."""
        for lo in range(0, self.n_samples, REFERENCE_CHUNK):
            t = self.times_s(lo, min(lo + REFERENCE_CHUNK, self.n_samples))
            if t[-1] < t0:
                continue
            if t[0] >= t1:
                break
            t = t[(t >= t0) & (t < t1)]
            if t.shape[0]:
                yield t

    def reference_C_b_n(self, t_start_s: float | None = None, t_end_s: float | None = None,
                        cut_at_bump: bool = True) -> np.ndarray:
        """The reference attitude (shared/spec/interfaces.md): the chordal L2 mean of C_b^n(t_k) over the
        sample instants t_k in [t_start_s, t_end_s) (default: the whole run), cut at the first bump's
        start unless `cut_at_bump` is False. Without motion: the configured attitude exactly."""
        t0, t1 = self.reference_window_s(t_start_s, t_end_s, cut_at_bump)
        # The mean is equivariant, mean(C_centre R_k) = C_centre mean(R_k): sum the motion's R_k - I (small
        # numbers, so a still window gives the centre exactly and small motion keeps its digits).
        total, n = np.zeros((3, 3)), 0
        for t in self._sweep(t0, t1):
            if self.motion.active:
                total += (self.motion.rotation_matrix(t) - np.eye(3)).sum(axis=0)
            n += t.shape[0]
        if n == 0:
            raise ValueError(f"no sample instant in [{t0:g}, {t1:g}) s for the reference attitude")
        if not self.motion.active:
            return self.C_b_n_centre.copy()
        return self.C_b_n_centre @ nearest_rotation(np.eye(3) + total / n)

    def motion_summary(self) -> dict:
        """Base-motion figures (plain types): rotation from the reference over every sample (RMS and
        peak angle, RMS per b axis, arcsec), the reference window, the bumps, the lever arm (m), the
        translation and linear-vibration amplitudes (sum of the terms' amplitudes per axis)."""
        if self._summary is None:
            self._summary = self._motion_summary()
        return dict(self._summary)

    def _motion_summary(self) -> dict:
        m = self.motion
        sq, peak, sq_axes, n = 0.0, 0.0, np.zeros(3), 0
        if m.active:
            for t in self._sweep(0.0, np.inf):
                rv = rotvec_of(self.truth.C_b_n.T @ self.base_C_b_n(t))
                ang = np.linalg.norm(rv, axis=1)
                sq, peak = sq + float(np.sum(ang**2)), max(peak, float(np.max(ang)))
                sq_axes += np.sum(rv**2, axis=0)
                n += t.shape[0]
        n = max(n, 1)

        def per_axis(terms, axes, unit):
            return {a: float(np.sum(np.abs(terms.amp[terms.axis == i]))) / unit for i, a in enumerate(axes)}

        return {
            "active": bool(m.active),
            "rotation_rms_arcsec": float(np.sqrt(sq / n)) / ARCSEC,
            "rotation_peak_arcsec": peak / ARCSEC,
            "rotation_rms_xyz_arcsec": [float(v) for v in np.sqrt(sq_axes / n) / ARCSEC],
            "reference_window_s": list(self.reference_window_s()),
            "centre_q_bn_xyzw": [float(v) for v in quat_from_dcm(self.C_b_n_centre)],
            "bumps": [{"time_s": b.time_s, "duration_s": b.duration_s,
                       "size_arcsec": float(np.linalg.norm(b.rotation_arcsec)),
                       "rotation_arcsec": [float(v) for v in b.rotation_arcsec]} for b in m.bumps],
            "lever_arm_m": [float(v) for v in m.lever_arm_m],
            "translation_amplitude_m": per_axis(m.translation_terms, ENU_AXES, 1.0),
            "linear_vibration_amplitude_g": per_axis(m.linear_terms, BASE_AXES, G_STD),
            "random_sway_seed": m.random_sway_seed if any(self.cfg.motion.random_sway.sigma_deg) else None,
        }

    def ideal(self, t_s: np.ndarray | float) -> IdealSamples:
        """Error-free gyro and accelerometer samples at t_s, base motion included (no size effect, no
        sensor errors)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        st = self.profile.evaluate(t)
        if not self.motion.active:
            return IdealSamples(
                t_s=t,
                omega_p=ideal_gyro(self.truth, st.theta, st.theta_dot),
                f_p=ideal_specific_force(self.truth, st.theta),
                theta=st.theta,
                theta_dot=st.theta_dot,
                theta_ddot=st.theta_ddot,
            )
        kin = self.base_kinematics(t)
        w_base_p = b_to_p_rows(kin.omega_nb_b, st.theta)
        w_np_p = w_base_p.copy()
        w_np_p[:, 2] += st.theta_dot
        a_np_p = b_to_p_rows(kin.alpha_nb_b, st.theta)
        a_np_p[:, 0] += st.theta_dot * w_base_p[:, 1]  # - theta_dot e_z x w_base_p
        a_np_p[:, 1] -= st.theta_dot * w_base_p[:, 0]
        a_np_p[:, 2] += st.theta_ddot
        return IdealSamples(
            t_s=t,
            omega_p=ideal_gyro_moving(self.truth, kin.C_b_n, kin.omega_nb_b, st.theta, st.theta_dot),
            f_p=ideal_specific_force_moving(self.truth, kin.C_b_n, kin.a_n, kin.v_n, st.theta),
            theta=st.theta,
            theta_dot=st.theta_dot,
            theta_ddot=st.theta_ddot,
            omega_np_p=w_np_p,
            alpha_np_p=a_np_p,
        )

    # --- measured samples -----------------------------------------------------------------
    def generate(self, start: int, stop: int) -> SampleBlock:
        """Measured samples [start, stop) (clipped to [0, n_samples))."""
        start, stop = max(0, int(start)), min(self.n_samples, int(stop))
        stop = max(start, stop)
        off = self.offsets_ns(start, stop)
        ideal = self.ideal(off / 1e9) if stop > start else self.ideal(np.zeros(0))
        e = self.errors
        noisy = e.noise
        gyro_n = self._noise_gyro.draw(start, stop) if noisy else None
        accel_n = self._noise_accel.draw(start, stop) if noisy else None
        omega = measure_gyro(ideal.omega_p, e, gyro_n, self.rate_hz)
        rates = None if ideal.omega_np_p is None else (ideal.omega_np_p, ideal.alpha_np_p)
        f = measure_accel(ideal.f_p, ideal.theta_dot, ideal.theta_ddot, e, accel_n, self.rate_hz, rates)
        if self._gm_gyro is not None:
            omega = omega + self._gm_gyro.draw(start, stop)
        if self._gm_accel is not None:
            f = f + self._gm_accel.draw(start, stop)
        theta, theta_dot = self._encoder(ideal, start, stop)
        return SampleBlock(
            stamp_ns=self.start_ns + off,
            omega_p=omega,
            f_p=f,
            theta=theta,
            theta_dot=theta_dot,
            t_s=ideal.t_s,
        )

    def _encoder(self, ideal: IdealSamples, start: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
        """The encoder's angle and rate as stamped: true values at ``t - offset`` (the table is at its
        start state before sample 0), plus noise, then quantization."""
        e = self.errors
        theta, theta_dot = ideal.theta, ideal.theta_dot
        if e.encoder_offset_s != 0.0:
            st = self.profile.evaluate(np.maximum(ideal.t_s - e.encoder_offset_s, 0.0))
            theta, theta_dot = st.theta, st.theta_dot
        if e.noise and e.encoder_sigma_rad > 0.0:
            theta = theta + e.encoder_sigma_rad * self._noise_enc.draw(start, stop)[:, 0]
        if e.encoder_resolution_rad > 0.0:
            theta = np.round(theta / e.encoder_resolution_rad) * e.encoder_resolution_rad
        return theta, theta_dot

    def blocks(self, size: int = 10000) -> Iterator[SampleBlock]:
        """All samples in order, in blocks of `size` (the last may be shorter)."""
        if size < 1:
            raise ValueError(f"block size must be >= 1, got {size}")
        for start in range(0, self.n_samples, size):
            yield self.generate(start, min(start + size, self.n_samples))

    def all_samples(self) -> SampleBlock:
        """Every sample in one block."""
        return self.generate(0, self.n_samples)
