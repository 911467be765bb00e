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
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from .config import SimConfig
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
from .truth import C_p_n, Truth, build_truth, ideal_gyro, ideal_specific_force
from .turntable import TurntableProfile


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
    """Error-free samples at given times: truth only (no lever arm, no sensor errors)."""

    t_s: np.ndarray
    omega_p: np.ndarray  # C_n^p omega_ie^n + theta_dot e_z
    f_p: np.ndarray  # C_n^p f_n
    theta: np.ndarray
    theta_dot: np.ndarray
    theta_ddot: np.ndarray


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
        self.truth: Truth = build_truth(cfg)
        self.profile: TurntableProfile = TurntableProfile(cfg.turntable.sequence, cfg.turntable.accel_deg_s2)
        self.errors: SensorErrors = SensorErrors.from_config(cfg.imu)
        self.rate_hz: float = cfg.time.rate_hz
        self.n_samples: int = cfg.time.n_samples
        self.start_ns: int = cfg.time.start_ns
        self.duration_s: float = cfg.time.duration_s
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
        """C_p^n = C_b^n Rz(theta(t)), (N,3,3)."""
        return C_p_n(self.truth, np.atleast_1d(self.profile.theta(t_s)))

    def ideal(self, t_s: np.ndarray | float) -> IdealSamples:
        """Error-free gyro and accelerometer samples at t_s (no lever arm, no sensor errors)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        st = self.profile.evaluate(t)
        return IdealSamples(
            t_s=t,
            omega_p=ideal_gyro(self.truth, st.theta, st.theta_dot),
            f_p=ideal_specific_force(self.truth, st.theta),
            theta=st.theta,
            theta_dot=st.theta_dot,
            theta_ddot=st.theta_ddot,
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
        f = measure_accel(ideal.f_p, ideal.theta_dot, ideal.theta_ddot, e, accel_n, self.rate_hz)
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
