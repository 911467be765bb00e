"""IMU sensor error models and reproducible white noise (all SI inside).

Per axis (config units in brackets):
- gyro: constant drift [deg/h], angle random walk ARW [deg/sqrt(h)];
- accelerometer: constant bias [ug, 1 ug = 9.80665e-6 m/s^2], velocity random walk VRW [ug/sqrt(Hz)];
- scale factor S = diag(ppm * 1e-6) and small-angle axis misalignment M [arcsec], given in the order
  [xy, xz, yx, yz, zx, zy] with M[i, j] = "ij": `measured = (I + S + M) true + bias + noise`;
- bias instability: a first-order Gauss-Markov bias per axis on top of the constant one,
  `b_k = a b_{k-1} + sigma sqrt(1 - a^2) w_k`, `a = exp(-dt / tau)`, started in its stationary
  distribution (`b_0 = sigma w_0`), so its 1-sigma is `sigma` at every sample;
- mounting: the IMU case sits on the turntable platform p rotated by the small rotation vector m
  [arcsec]: every sensor reads the platform vector through `C_p^case = exp(-[m x])` before
  (I + S + M);
- encoder: stamped late by `encoder_time_offset_ms` (the angle stamped t is theta(t - offset), its
  rate too), white noise [arcsec, per-sample sigma], then quantized to `encoder_resolution_arcsec`
  (`round(theta / q) q`), on the reported theta only (the physics uses the true angle at t).

White noise of density `D` (SI per sqrt(Hz)) at sample rate `fs` has per-sample sigma `D sqrt(fs)`,
so its Allan deviation at tau is `D / sqrt(tau)`.

Lever arm ("size effect"): accelerometer axis i sits at r_i (m, in p, from the turntable axis
point whose specific force is f^p) and reads `u_i . (f^p + w x (w x r_i) + alpha x r_i)` with
`w = theta_dot e_z`, `alpha = theta_ddot e_z` and `u_i` row i of (I + S + M). The Earth-rate part of
the centripetal term (w_ip = w_ie + theta_dot e_z) is neglected: it is at most
|w_ie| (|w_ie| + 2 |theta_dot|) |r| (about 0.3 ug for r = 0.1 m at 12 deg/s).

Noise is drawn in fixed chunks of `NOISE_CHUNK` samples; chunk j of stream s comes from its own
PCG64 Generator seeded with `SeedSequence(seed, spawn_key=(s, j))`. Sample k's noise therefore
depends only on (seed, k), never on how the caller splits the samples into blocks.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .config import ImuConfig
from .units import ARCSEC, DPH, DPSH, PPM, UG

NOISE_CHUNK: int = 4096
"""Samples per internal noise chunk (part of the reproducibility contract: changing it changes output)."""

STREAM_GYRO, STREAM_ACCEL, STREAM_ENCODER, STREAM_GYRO_GM, STREAM_ACCEL_GM = 0, 1, 2, 3, 4
STREAM_RANDOM_SWAY = 5
"""The base's random sway (imu_sim_ros.motion): a stream of its own, so it changes no sensor draw."""
_GM_BLOCK = 256


def misalignment_matrix(six_rad: np.ndarray) -> np.ndarray:
    """Small-angle misalignment M (3x3, zero diagonal) from [xy, xz, yx, yz, zx, zy] (rad)."""
    xy, xz, yx, yz, zx, zy = np.asarray(six_rad, dtype=float)
    return np.array([[0.0, xy, xz], [yx, 0.0, yz], [zx, zy, 0.0]])


def small_rotation(rotvec_rad: np.ndarray) -> np.ndarray:
    """exp([v x]) (Rodrigues), exact for any angle."""
    v = np.asarray(rotvec_rad, dtype=float)
    ang = float(np.linalg.norm(v))
    if ang == 0.0:
        return np.eye(3)
    k = v / ang
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(ang) * K + (1.0 - np.cos(ang)) * (K @ K)


@dataclass(frozen=True)
class SensorErrors:
    """Sensor errors in SI, built from an `ImuConfig` with `from_config`."""

    gyro_bias_rps: np.ndarray  # (3,)
    gyro_arw_rad_rts: np.ndarray  # (3,) rad/s/sqrt(Hz)
    accel_bias_mps2: np.ndarray  # (3,)
    accel_vrw_mps2_rthz: np.ndarray  # (3,)
    gyro_matrix: np.ndarray  # (3,3) I + S + M
    accel_matrix: np.ndarray  # (3,3) I + S + M
    lever_arm_m: np.ndarray  # (3,3), row i = position of accel axis i in p
    encoder_sigma_rad: float
    noise: bool
    gyro_gm_sigma_rps: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) stationary 1-sigma
    gyro_gm_tau_s: float = 300.0
    accel_gm_sigma_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_gm_tau_s: float = 300.0
    encoder_resolution_rad: float = 0.0
    encoder_offset_s: float = 0.0

    @classmethod
    def from_config(cls, imu: ImuConfig) -> SensorErrors:
        """Convert the config units (_dph, _dpsh, _ug, _ppm, _arcsec) to SI."""
        eye = np.eye(3)
        C_p_case = small_rotation(-np.asarray(imu.mounting_misalignment_arcsec) * ARCSEC)
        g_mat = eye + np.diag(np.asarray(imu.gyro_scale_ppm) * PPM)
        g_mat += misalignment_matrix(np.asarray(imu.gyro_misalignment_arcsec) * ARCSEC)
        a_mat = eye + np.diag(np.asarray(imu.accel_scale_ppm) * PPM)
        a_mat += misalignment_matrix(np.asarray(imu.accel_misalignment_arcsec) * ARCSEC)
        if np.any(imu.mounting_misalignment_arcsec):
            g_mat, a_mat = g_mat @ C_p_case, a_mat @ C_p_case
        return cls(
            gyro_bias_rps=np.asarray(imu.gyro_drift_dph, dtype=float) * DPH,
            gyro_arw_rad_rts=np.asarray(imu.gyro_arw_dpsh, dtype=float) * DPSH,
            accel_bias_mps2=np.asarray(imu.accel_bias_ug, dtype=float) * UG,
            accel_vrw_mps2_rthz=np.asarray(imu.accel_vrw_ug_rthz, dtype=float) * UG,
            gyro_matrix=g_mat,
            accel_matrix=a_mat,
            lever_arm_m=np.asarray(imu.accel_lever_arm_m, dtype=float).reshape(3, 3),
            encoder_sigma_rad=float(imu.encoder_noise_arcsec) * ARCSEC,
            noise=bool(imu.noise),
            gyro_gm_sigma_rps=np.asarray(imu.gyro_bias_instability_dph, dtype=float) * DPH,
            gyro_gm_tau_s=float(imu.gyro_bias_corr_time_s),
            accel_gm_sigma_mps2=np.asarray(imu.accel_bias_instability_ug, dtype=float) * UG,
            accel_gm_tau_s=float(imu.accel_bias_corr_time_s),
            encoder_resolution_rad=float(imu.encoder_resolution_arcsec) * ARCSEC,
            encoder_offset_s=float(imu.encoder_time_offset_ms) * 1e-3,
        )


def lever_arm_specific_force(
    f_p: np.ndarray, theta_dot: np.ndarray, theta_ddot: np.ndarray, lever_arm_m: np.ndarray
) -> np.ndarray:
    """Per-axis true specific force vectors (N,3,3): [:, i, :] = f^p + w x (w x r_i) + alpha x r_i.

    With w = theta_dot e_z: w x (w x r) = -theta_dot^2 [r_x, r_y, 0]; alpha x r = theta_ddot [-r_y, r_x, 0].
    """
    r = np.asarray(lever_arm_m, dtype=float)
    wd2 = (np.asarray(theta_dot, dtype=float) ** 2)[:, None]
    wdd = np.asarray(theta_ddot, dtype=float)[:, None]
    out = np.repeat(np.asarray(f_p, dtype=float)[:, None, :], 3, axis=1)
    out[:, :, 0] += -wd2 * r[None, :, 0] - wdd * r[None, :, 1]
    out[:, :, 1] += -wd2 * r[None, :, 1] + wdd * r[None, :, 0]
    return out


def lever_arm_specific_force_rigid(
    f_p: np.ndarray, omega_p: np.ndarray, alpha_p: np.ndarray, lever_arm_m: np.ndarray
) -> np.ndarray:
    """Per-axis true specific force vectors (N,3,3): [:, i, :] = f^p + w x (w x r_i) + alpha x r_i with
    per-sample rate w (N,3) and angular acceleration alpha (N,3) of p against n, in p."""
    r = np.asarray(lever_arm_m, dtype=float)[None, :, :]
    w = np.asarray(omega_p, dtype=float)[:, None, :]
    w_r = np.cross(w, r)
    return np.asarray(f_p, dtype=float)[:, None, :] + np.cross(w, w_r) + np.cross(
        np.asarray(alpha_p, dtype=float)[:, None, :], r)


def measure_gyro(
    omega_p: np.ndarray, errors: SensorErrors, unit_noise: np.ndarray | None, rate_hz: float
) -> np.ndarray:
    """Gyro reading (N,3): (I + S + M) omega + drift + ARW sqrt(fs) * unit_noise."""
    out = omega_p @ errors.gyro_matrix.T + errors.gyro_bias_rps
    if unit_noise is not None:
        out = out + unit_noise * (errors.gyro_arw_rad_rts * np.sqrt(rate_hz))
    return out


def measure_accel(
    f_p: np.ndarray,
    theta_dot: np.ndarray,
    theta_ddot: np.ndarray,
    errors: SensorErrors,
    unit_noise: np.ndarray | None,
    rate_hz: float,
    rates_np_p: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Accelerometer reading (N,3): u_i . (f^p + lever-arm terms at r_i) + bias + VRW sqrt(fs) * noise.

    `rates_np_p` (a moving base): (w, alpha) of p against n, (N,3) each, for the lever-arm terms
    instead of the table's own theta_dot e_z, theta_ddot e_z."""
    if np.any(errors.lever_arm_m):
        if rates_np_p is not None:
            per_axis = lever_arm_specific_force_rigid(f_p, rates_np_p[0], rates_np_p[1], errors.lever_arm_m)
        else:
            per_axis = lever_arm_specific_force(f_p, theta_dot, theta_ddot, errors.lever_arm_m)
        out = np.einsum("nij,ij->ni", per_axis, errors.accel_matrix)
    else:
        out = f_p @ errors.accel_matrix.T
    out = out + errors.accel_bias_mps2
    if unit_noise is not None:
        out = out + unit_noise * (errors.accel_vrw_mps2_rthz * np.sqrt(rate_hz))
    return out


class ChunkedNormal:
    """Standard-normal samples of a given width, a pure function of (seed, stream, sample index)."""

    def __init__(self, seed: int, stream: int, width: int, chunk: int = NOISE_CHUNK) -> None:
        self.seed, self.stream, self.width, self.chunk = int(seed), int(stream), int(width), int(chunk)
        self._cache: dict[int, np.ndarray] = {}

    def _chunk(self, j: int) -> np.ndarray:
        got = self._cache.get(j)
        if got is None:
            ss = np.random.SeedSequence(self.seed, spawn_key=(self.stream, j))
            got = np.random.Generator(np.random.PCG64(ss)).standard_normal((self.chunk, self.width))
            if len(self._cache) >= 2:
                self._cache.pop(next(iter(self._cache)))
            self._cache[j] = got
        return got

    def draw(self, start: int, stop: int) -> np.ndarray:
        """Samples [start, stop) as an array (stop - start, width)."""
        if stop <= start:
            return np.zeros((0, self.width))
        parts = []
        for j in range(start // self.chunk, (stop - 1) // self.chunk + 1):
            lo, hi = max(start, j * self.chunk), min(stop, (j + 1) * self.chunk)
            parts.append(self._chunk(j)[lo - j * self.chunk : hi - j * self.chunk])
        return parts[0] if len(parts) == 1 else np.concatenate(parts)


class GaussMarkov:
    """First-order Gauss-Markov bias (N, 3), a pure function of (seed, stream, sample index).

    Driven by a `ChunkedNormal` stream; the state at each chunk boundary is computed once, in order,
    and cached, so any block split gives the same samples. Within a chunk the recursion is applied
    in blocks of `_GM_BLOCK` samples with the exact matrix of powers of `a`.
    """

    def __init__(self, seed: int, stream: int, sigma: np.ndarray, tau_s: float, rate_hz: float) -> None:
        self.sigma = np.asarray(sigma, dtype=float)
        self.a = float(np.exp(-1.0 / (tau_s * rate_hz)))
        self._q = self.sigma * np.sqrt(1.0 - self.a**2)
        self._noise = ChunkedNormal(seed, stream, 3)
        self._end_state: dict[int, np.ndarray] = {}
        i = np.arange(_GM_BLOCK)
        e = i[:, None] - i[None, :]
        self._T = np.where(e >= 0, self.a ** np.maximum(e, 0), 0.0)
        self._pow = self.a ** (i + 1.0)

    def _run(self, b_in: np.ndarray | None, u: np.ndarray) -> np.ndarray:
        out = np.empty_like(u)
        for lo in range(0, len(u), _GM_BLOCK):
            hi = min(lo + _GM_BLOCK, len(u))
            n = hi - lo
            drive = u[lo:hi] * self._q
            if b_in is None:  # sample 0: stationary start
                drive[0] = u[0] * self.sigma
                prev = np.zeros(3)
            else:
                prev = b_in
            out[lo:hi] = self._pow[:n, None] * prev + self._T[:n, :n] @ drive
            b_in = out[hi - 1]
        return out

    def _chunk(self, j: int) -> np.ndarray:
        c = self._noise.chunk
        b_in = None if j == 0 else self._state_before(j)
        vals = self._run(b_in, self._noise.draw(j * c, (j + 1) * c))
        self._end_state[j] = vals[-1].copy()
        return vals

    def _state_before(self, j: int) -> np.ndarray:
        if j - 1 not in self._end_state:
            for m in range(j):
                if m not in self._end_state:
                    self._chunk(m)
        return self._end_state[j - 1]

    def draw(self, start: int, stop: int) -> np.ndarray:
        """Bias samples [start, stop) as (stop - start, 3)."""
        if stop <= start:
            return np.zeros((0, 3))
        c = self._noise.chunk
        parts = []
        for j in range(start // c, (stop - 1) // c + 1):
            lo, hi = max(start, j * c), min(stop, (j + 1) * c)
            parts.append(self._chunk(j)[lo - j * c : hi - j * c])
        return parts[0] if len(parts) == 1 else np.concatenate(parts)
