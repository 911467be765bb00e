"""Base motion in closed form: the base's rotation about its centre attitude, its angular rate and
acceleration, and the motion of the IMU point (all exact, vectorised over time; SI inside).

Attitude: `C_b^n(t) = C_centre B(t) E(t)`.
- `E(t) = Rz(-yaw) Rx(pitch) Ry(roll)` (the project's Euler convention, imu_sim_ros.attitude) of the
  Euler angles `a(t) = [pitch, roll, yaw]`, each a sum of sinusoids `A sin(w t + phase)`: sway,
  random sway and angular vibration. Its body rate from the exact Euler-rate kinematics (any angle):
      omega_E = Ry(roll)^T Rx(pitch)^T (-yaw' e_z) + Ry(roll)^T (pitch' e_x) + roll' e_y
              = [ yaw' s_r c_p + pitch' c_r,  -yaw' s_p + roll',  -yaw' c_r c_p + pitch' s_r ],
  and its derivative alpha_E by the product rule (exact).
- `B(t) = B_1(t) B_2(t) ... B_k(t)` (bumps in time order), `B_i = exp(s_i(t) [rho_i x])` with the
  rotation vector rho_i in b and the C2 ramp `s(u) = 10u^3 - 15u^4 + 6u^5`, `u = (t - time_s) /
  duration_s` clipped to [0, 1]: B_i's body rate is `s_i' rho_i`, its acceleration `s_i'' rho_i`.
- Products compose exactly: for `R = A Q`, `omega_R = Q^T omega_A + omega_Q` and
  `alpha_R = Q^T alpha_A - omega_Q x (Q^T omega_A) + alpha_Q` (body rates, `R^T dR/dt = [omega x]`).
So `omega_nb^b` and `alpha_nb^b` are exact (to rounding) at any angle. E and the bump rotations are
written out (scipy's `Rotation.from_euler` costs ~7 us per sample); test/test_sim_motion.py checks them
against products of Rodrigues rotations.

Random sway: per Euler angle with sigma > 0, `components` sinusoids with frequencies uniform in
[1/period_band_s[1], 1/period_band_s[0]], phases uniform, Rayleigh-distributed amplitudes scaled so
that `sqrt(sum A_i^2 / 2) = sigma` (the long-run RMS; a finite run's RMS scatters around it). Drawn
from `SeedSequence(seed, spawn_key=(STREAM_RANDOM_SWAY, axis))`, a stream of its own: adding random
sway changes no sensor noise draw.

IMU point (the turntable-axis point whose specific force the accelerometers read, see
imu_sim_ros.sensors), relative to the mean position of the pivot the base turns about:
    p(t) = x^n(t) + C_b^n(t) (r^b + d^b(t)),
x the pivot's translation (sinusoids along east/north/up), r the lever arm, d the linear vibration
along the base axes with acceleration `a sin(w t + phase)` and the bounded zero-mean displacement
`d = -a / w^2 sin(w t + phase)`. With `q = r + d`:
    v = x' + C (omega x q + d'),
    a = x'' + C (alpha x q + omega x (omega x q) + 2 omega x d' + d'').
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config_motion import BASE_AXES, ENU_AXES, EULER_AXES, MotionConfig
from .sensors import STREAM_RANDOM_SWAY
from .units import ARCSEC, DEG, G_STD

__all__ = ["BaseMotion", "BaseRotation", "PointMotion", "compose_rotations", "smooth_ramp"]


@dataclass(frozen=True)
class BaseRotation:
    """A rotation over time with its body rate and acceleration: R (N,3,3), omega, alpha (N,3)."""

    R: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray


@dataclass(frozen=True)
class PointMotion:
    """Position, velocity, acceleration of a point (N,3 each, m, m/s, m/s^2)."""

    p: np.ndarray
    v: np.ndarray
    a: np.ndarray


@dataclass(frozen=True)
class Oscillations:
    """Sinusoids `amp sin(w t + phase)` on integer axes (one row per term)."""

    axis: np.ndarray  # (K,) int
    amp: np.ndarray  # (K,) SI
    w: np.ndarray  # (K,) rad/s
    phase: np.ndarray  # (K,) rad

    @classmethod
    def empty(cls) -> Oscillations:
        return cls(np.zeros(0, dtype=int), np.zeros(0), np.zeros(0), np.zeros(0))

    def __len__(self) -> int:
        return int(self.axis.shape[0])

    def concat(self, other: Oscillations) -> Oscillations:
        return Oscillations(*(np.concatenate([a, b]) for a, b in
                              zip((self.axis, self.amp, self.w, self.phase),
                                  (other.axis, other.amp, other.w, other.phase))))

    def evaluate(self, t: np.ndarray, n_axes: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Value, first and second derivative per axis, (N, n_axes) each. Term by term, element-wise:
        a sample's value does not depend on which other times are evaluated with it."""
        val, d1, d2 = (np.zeros((t.shape[0], n_axes)) for _ in range(3))
        for k in range(len(self)):
            arg = self.w[k] * t + self.phase[k]
            s, c = np.sin(arg), np.cos(arg)
            ax, A, w = self.axis[k], self.amp[k], self.w[k]
            val[:, ax] += A * s
            d1[:, ax] += A * w * c
            d2[:, ax] -= A * w * w * s
        return val, d1, d2

    def value(self, t: np.ndarray, n_axes: int = 3) -> np.ndarray:
        """The value alone (as `evaluate(t)[0]`, bit for bit, at half the cost)."""
        val = np.zeros((t.shape[0], n_axes))
        for k in range(len(self)):
            val[:, self.axis[k]] += self.amp[k] * np.sin(self.w[k] * t + self.phase[k])
        return val


def _oscillations(terms, axes: tuple[str, ...], amp_name: str, amp_unit: float,
                  per_name: str) -> Oscillations:
    rows = [t for t in terms if getattr(t, amp_name) != 0.0]
    if not rows:
        return Oscillations.empty()
    if per_name == "period_s":
        w = [2.0 * math.pi / t.period_s for t in rows]
    else:
        w = [2.0 * math.pi * t.frequency_hz for t in rows]
    return Oscillations(
        np.array([axes.index(t.axis) for t in rows], dtype=int),
        np.array([getattr(t, amp_name) * amp_unit for t in rows]),
        np.array(w),
        np.array([t.phase_deg * DEG for t in rows]),
    )


def random_sway_oscillations(sigma_rad, period_band_s, components: int, seed: int) -> Oscillations:
    """The random sway's sinusoids (see the module docstring), a pure function of its arguments."""
    out = Oscillations.empty()
    f_lo, f_hi = 1.0 / period_band_s[1], 1.0 / period_band_s[0]
    for ax, sigma in enumerate(sigma_rad):
        if sigma == 0.0:
            continue
        ss = np.random.SeedSequence(int(seed), spawn_key=(STREAM_RANDOM_SWAY, ax))
        rng = np.random.Generator(np.random.PCG64(ss))
        f = rng.uniform(f_lo, f_hi, components)
        phase = rng.uniform(0.0, 2.0 * math.pi, components)
        weight = np.hypot(rng.standard_normal(components), rng.standard_normal(components))
        amp = sigma * math.sqrt(2.0) * weight / np.sqrt(np.sum(weight**2))
        out = out.concat(Oscillations(np.full(components, ax, dtype=int), amp, 2.0 * math.pi * f, phase))
    return out


def smooth_ramp(t: np.ndarray, t0: float, duration: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s, s', s'' of the C2 ramp 0 -> 1 over [t0, t0 + duration]: s(u) = 10u^3 - 15u^4 + 6u^5."""
    u = np.clip((t - t0) / duration, 0.0, 1.0)
    s = u**3 * (10.0 + u * (-15.0 + 6.0 * u))
    ds = 30.0 * u**2 * (1.0 - u) ** 2 / duration
    dds = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / duration**2
    return s, ds, dds


def _mat_vec_T(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R^T v per row: (N,3,3), (N,3) -> (N,3)."""
    return np.einsum("nji,nj->ni", R, v)


def compose_rotations(a: BaseRotation, q: BaseRotation) -> BaseRotation:
    """R = A Q with omega_R = Q^T omega_A + omega_Q and
    alpha_R = Q^T alpha_A - omega_Q x (Q^T omega_A) + alpha_Q (body rates)."""
    wa_q = _mat_vec_T(q.R, a.omega)
    return BaseRotation(
        R=a.R @ q.R,
        omega=wa_q + q.omega,
        alpha=_mat_vec_T(q.R, a.alpha) - np.cross(q.omega, wa_q) + q.alpha,
    )


def euler_matrix(ang: np.ndarray) -> np.ndarray:
    """E = Rz(-yaw) Rx(pitch) Ry(roll) of columns [pitch, roll, yaw] (rad), written out, (N,3,3)."""
    sp, cp, sr, cr = np.sin(ang[:, 0]), np.cos(ang[:, 0]), np.sin(ang[:, 1]), np.cos(ang[:, 1])
    sy, cy = np.sin(ang[:, 2]), np.cos(ang[:, 2])
    R = np.empty((ang.shape[0], 3, 3))
    R[:, 0, 0] = cy * cr + sy * sp * sr
    R[:, 0, 1] = sy * cp
    R[:, 0, 2] = cy * sr - sy * sp * cr
    R[:, 1, 0] = -sy * cr + cy * sp * sr
    R[:, 1, 1] = cy * cp
    R[:, 1, 2] = -sy * sr - cy * sp * cr
    R[:, 2, 0] = -cp * sr
    R[:, 2, 1] = sp
    R[:, 2, 2] = cp * cr
    return R


def euler_rotation(ang: np.ndarray, rate: np.ndarray, acc: np.ndarray) -> BaseRotation:
    """E = Rz(-yaw) Rx(pitch) Ry(roll) of columns [pitch, roll, yaw], with its exact body rate and
    acceleration from the Euler-rate kinematics (module docstring)."""
    p, r = ang[:, 0], ang[:, 1]
    pd, rd, yd = rate[:, 0], rate[:, 1], rate[:, 2]
    pdd, rdd, ydd = acc[:, 0], acc[:, 1], acc[:, 2]
    sp, cp, sr, cr = np.sin(p), np.cos(p), np.sin(r), np.cos(r)
    R = euler_matrix(ang)
    omega = np.column_stack([yd * sr * cp + pd * cr, -yd * sp + rd, -yd * cr * cp + pd * sr])
    alpha = np.column_stack([
        ydd * sr * cp + yd * (rd * cr * cp - pd * sr * sp) + pdd * cr - pd * rd * sr,
        -ydd * sp - yd * pd * cp + rdd,
        -ydd * cr * cp + yd * (rd * sr * cp + pd * cr * sp) + pdd * sr + pd * rd * cr,
    ])
    return BaseRotation(R, omega, alpha)


def _rodrigues(rotvec: np.ndarray) -> np.ndarray:
    """exp([v x]) per row, (N,3) -> (N,3,3): I + sin(a)/a K + (1 - cos a)/a^2 K^2, K = [v x]."""
    v = np.asarray(rotvec, dtype=float)
    a = np.linalg.norm(v, axis=1)
    safe = np.where(a > 0.0, a, 1.0)
    c1 = np.where(a > 0.0, np.sin(safe) / safe, 1.0)
    c2 = np.where(a > 0.0, 2.0 * (np.sin(0.5 * safe) / safe) ** 2, 0.5)
    K = np.zeros((v.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return np.eye(3) + c1[:, None, None] * K + c2[:, None, None] * (K @ K)


def rotvec_of(R: np.ndarray) -> np.ndarray:
    """Rotation vectors of rotations (N,3,3) -> (N,3), accurate at small angles (the antisymmetric
    part for sin, the trace for cos); the axis loses precision only within ~1e-8 rad of 180 deg."""
    v = 0.5 * np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    s = np.linalg.norm(v, axis=1)
    ang = np.arctan2(s, 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0))
    return v * np.where(s > 0.0, ang / np.where(s > 0.0, s, 1.0), 1.0)[:, None]


def _identity(n: int) -> BaseRotation:
    return BaseRotation(np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), np.zeros((n, 3)), np.zeros((n, 3)))


@dataclass(frozen=True)
class Bump:
    """A bump: start (s), ramp duration (s), rotation vector in b (rad, and as configured in arcsec)."""

    time_s: float
    duration_s: float
    rho_rad: np.ndarray
    rotation_arcsec: tuple[float, float, float]

    @property
    def size_rad(self) -> float:
        return float(np.linalg.norm(self.rho_rad))


class BaseMotion:
    """The base motion of a `MotionConfig` (see the module docstring); `seed` drives the random sway
    (unless the config fixes its own)."""

    def __init__(self, cfg: MotionConfig, seed: int) -> None:
        self.cfg = cfg
        self.active: bool = cfg.active
        rs = cfg.random_sway
        self.random_sway_seed: int = int(seed if rs.seed is None else rs.seed)
        sway = _oscillations(cfg.sway, EULER_AXES, "amplitude_deg", DEG, "period_s")
        rand = random_sway_oscillations(np.asarray(rs.sigma_deg) * DEG, rs.period_band_s, rs.components,
                                        self.random_sway_seed)
        vib = _oscillations(cfg.angular_vibration, EULER_AXES, "amplitude_arcsec", ARCSEC, "frequency_hz")
        self.euler_terms: Oscillations = sway.concat(rand).concat(vib)
        self.linear_terms: Oscillations = _oscillations(cfg.linear_vibration, BASE_AXES, "amplitude_g", G_STD,
                                                        "frequency_hz")
        self.translation_terms: Oscillations = _oscillations(cfg.translation, ENU_AXES, "amplitude_m", 1.0,
                                                             "period_s")
        bumps = [Bump(b.time_s, b.duration_s, np.asarray(b.rotation_arcsec) * ARCSEC, b.rotation_arcsec)
                 for b in cfg.bumps if any(v != 0.0 for v in b.rotation_arcsec)]
        self.bumps: tuple[Bump, ...] = tuple(sorted(bumps, key=lambda b: b.time_s))
        self.lever_arm_m: np.ndarray = np.asarray(cfg.lever_arm_m, dtype=float)

    @property
    def first_bump_s(self) -> float:
        """Start of the first bump (s since sample 0), inf without bumps."""
        return self.bumps[0].time_s if self.bumps else math.inf

    # --- rotation -------------------------------------------------------------------------
    def euler_angles(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """[pitch, roll, yaw] sway + vibration angles (rad), rates, accelerations, (N,3) each."""
        return self.euler_terms.evaluate(t)

    def bump_rotation(self, t: np.ndarray) -> BaseRotation:
        """B(t) = B_1 ... B_k with body rate and acceleration (identity without bumps)."""
        out = _identity(t.shape[0])
        for b in reversed(self.bumps):  # prepend B_i to the product of the later ones
            s, ds, dds = smooth_ramp(t, b.time_s, b.duration_s)
            rho = b.rho_rad
            bi = BaseRotation(_rodrigues(s[:, None] * rho), ds[:, None] * rho, dds[:, None] * rho)
            out = compose_rotations(bi, out)
        return out

    def rotation_matrix(self, t_s: np.ndarray) -> np.ndarray:
        """B(t) E(t) alone (as `rotation(t).R`, bit for bit, without the rates), (N,3,3)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        E = euler_matrix(self.euler_terms.value(t))
        if not self.bumps:
            return E
        B = _identity(t.shape[0]).R
        for b in reversed(self.bumps):
            B = _rodrigues(smooth_ramp(t, b.time_s, b.duration_s)[0][:, None] * b.rho_rad) @ B
        return B @ E

    def rotation(self, t_s: np.ndarray) -> BaseRotation:
        """B(t) E(t): the base's rotation from its centre attitude, with omega_nb^b and alpha_nb^b."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        e = euler_rotation(*self.euler_angles(t))
        return compose_rotations(self.bump_rotation(t), e) if self.bumps else e

    # --- translation ----------------------------------------------------------------------
    def pivot_n(self, t: np.ndarray) -> PointMotion:
        """The pivot's displacement x^n from its mean position, with x' and x''."""
        return PointMotion(*self.translation_terms.evaluate(t))

    def vibration_b(self, t: np.ndarray) -> PointMotion:
        """Linear vibration d^b = -a / w^2 sin(w t + phase) per term, with d' and d'' (= a sin(...))."""
        L = self.linear_terms  # frequencies > 0 (config)
        disp = Oscillations(L.axis, -L.amp / L.w**2, L.w, L.phase)
        return PointMotion(*disp.evaluate(t))

    def imu_point(self, t: np.ndarray, C_b_n: np.ndarray, rot: BaseRotation) -> PointMotion:
        """p, v, a of the IMU point in n (module docstring), given the base attitude and its rates."""
        x, d = self.pivot_n(t), self.vibration_b(t)
        q = self.lever_arm_m + d.p
        w, al = rot.omega, rot.alpha
        w_q = np.cross(w, q)
        v_b = w_q + d.v
        a_b = np.cross(al, q) + np.cross(w, w_q) + 2.0 * np.cross(w, d.v) + d.a
        to_n = lambda v: np.einsum("nij,nj->ni", C_b_n, v)  # noqa: E731
        return PointMotion(x.p + to_n(q), x.v + to_n(v_b), x.a + to_n(a_b))
