"""Fine-alignment Kalman filter of the rotating SINS on a static base (paper eqs. 70-75).

State ``X = [phi^n, dV^n, eps^p, nabla^p, dg^n, psi^n]`` (18):
- ``phi`` misalignment of the computed frame n' (``C_p^n' = (I - [phi x]) C_p^n``), rad;
- ``dV`` velocity error in n, m/s; ``eps^p`` gyro constant drift, rad/s; ``nabla^p`` accelerometer
  constant bias, m/s^2 (both in the IMU frame p, modulated through ``C_p^n = C_b^n C_p^b``);
- ``dg`` horizontal/vertical gravity-disturbance states (first-order Markov, eqs. 72-74); on a static
  base they are inseparable from ``phi`` and are switched off by default (zero variance), so the
  DOV stays in ``phi`` as eq. 60 says;
- ``psi = int phi dt`` over the alignment's data (beyond the paper, three more states: 18 in all): the
  misalignment of the computed frames averaged over time. On a moving base the attitude that matters is
  the base's mean (the reference, ../shared/spec/interfaces.md), and the filter's estimate of ``psi`` at
  the end, given all the data, is the smoothed mean misalignment of the frames it computed on the way.
  ``psi`` is neither observed nor fed back and feeds nothing, so the other states' estimates are those
  of the 15-state filter. Its prior at the filter's start (the data before it, carried back through
  eq. 70) comes from :meth:`FineAlignmentFilter.set_integral_prior`.

Dynamics (eqs. 70, 71): ``phi' = -omega_ie^n x phi - C_p^n eps``,
``dV' = f^n x phi + C_p^n nabla + dg``. Observation (eq. 75): ``Z = [V_E, V_N]`` (zero velocity),
``H = [0 I_2 0]``; the pipeline observes the velocity averaged over each step instead, so that a
vibrating base does not alias into it (:mod:`.step_mean_zupt`, its ``H`` one row of eq. 71 longer).
Feedback: after each update the attitude and velocity corrections are handed back to the strapdown
(``C <- (I + [phi x]) C``, ``V <- V - dV``) and those states reset to zero; the sensor errors stay in
the state (open loop), so the strapdown never applies a bias estimate twice.
The covariance update is the Joseph form, multiplied out into rank-2 products (the same expression for
any gain, so a gain's round-off leaves P alone to first order), and symmetrised.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .rotations import skew

__all__ = [
    "DG", "DV", "EPS", "H_ZUPT", "N_STATES", "NABLA", "PHI", "PSI", "FilterNoise", "FineAlignmentFilter",
]

N_STATES = 18
PHI = slice(0, 3)
DV = slice(3, 6)
EPS = slice(6, 9)
NABLA = slice(9, 12)
DG = slice(12, 15)
PSI = slice(15, 18)
H_ZUPT = np.zeros((2, N_STATES))
H_ZUPT[0, 3] = 1.0
H_ZUPT[1, 4] = 1.0
_I = np.eye(N_STATES)
ADAPT_STEPS = 50
"""Innovations (5 s at 0.1-s steps) the observation noise is matched over."""
ADAPT_FACTOR = 4.0
"""The observation noise adapts only where the innovations' excess variance is beyond this times R."""


@dataclass(frozen=True)
class FilterNoise:
    """Noise model in SI units: white-noise densities and initial 1-sigmas."""

    arw_rad_rts: float  # gyro angle random walk, rad/sqrt(s)
    vrw_mps_rts: float  # accelerometer velocity random walk, (m/s)/sqrt(s)
    phi0_rad: tuple[float, float, float]
    dv0_mps: float
    eps0_rps: tuple[float, float, float]
    nabla0_mps2: tuple[float, float, float]
    dg0_mps2: float
    dg_corr_time_s: float
    zupt_sigma_mps: float


class FineAlignmentFilter:
    """Discrete filter: propagate over one step with :meth:`predict`, then :meth:`update`."""

    def __init__(self, noise: FilterNoise, omega_ie_n: NDArray[np.float64]):
        self.noise = noise
        self.x: NDArray[np.float64] = np.zeros(N_STATES)
        sig = np.concatenate([
            noise.phi0_rad, [noise.dv0_mps] * 3, noise.eps0_rps, noise.nabla0_mps2, [noise.dg0_mps2] * 3,
            [0.0] * 3,
        ])
        self.P: NDArray[np.float64] = np.diag(sig**2)
        self.nis_sum = 0.0
        self.nis_count = 0
        self._W_ie = -skew(omega_ie_n)
        r0 = noise.zupt_sigma_mps**2
        self._r0 = (r0, r0)  # the configured observation noise variances (E, N)
        self._innov: deque[tuple[float, float]] = deque()  # innovation^2 - H P H^T (E, N) per update
        self._innov_sum = (0.0, 0.0)  # their running sum
        self._dg_on = noise.dg0_mps2 > 0.0
        self._F = np.zeros((N_STATES, N_STATES))  # the parts that stay, set once (transition sets the rest)
        self._F[PSI, PHI] = np.eye(3)
        self._F[PHI, PHI] = self._W_ie
        if self._dg_on:
            self._F[DV, DG] = np.eye(3)
            self._F[DG, DG] = -np.eye(3) / noise.dg_corr_time_s
        self._F_phi_eps, self._F_dv_nabla = self._F[PHI, EPS], self._F[DV, NABLA]  # (views, set per step)
        self._FT, self._FT_half = np.empty_like(self._F), np.empty_like(self._F)  # (per-step scratch)
        self._f_n: NDArray[np.float64] | None = None  # the f^n array whose [f x] is in F
        q = np.zeros(N_STATES)
        q[PHI] = noise.arw_rad_rts**2
        q[DV] = noise.vrw_mps_rts**2
        if self._dg_on:
            q[DG] = 2.0 * noise.dg0_mps2**2 / noise.dg_corr_time_s  # eq. 73: sqrt(2 zeta sigma^2) w
        self._q = q
        self._Qc = np.diag(q)
        self._Qh = (math.nan, self._Qc)  # (T, Q_c T / 2) of the last step

    @property
    def dg_on(self) -> bool:
        """Whether the gravity-disturbance states are on (a non-zero ``dg0_mps2``)."""
        return self._dg_on

    def transition(self, C_p_n_mean: NDArray[np.float64], f_n: NDArray[np.float64], T: float
                   ) -> NDArray[np.float64]:
        """``Phi = I + F T + (F T)^2 / 2`` with F of eq. 75 at the step's mean ``C_p^n`` (and
        ``psi' = phi``). (``[f^n x]`` is formed again only for another ``f_n`` array than the last.)"""
        F = self._F
        np.negative(C_p_n_mean, out=self._F_phi_eps)
        self._F_dv_nabla[...] = C_p_n_mean
        if f_n is not self._f_n:
            F[DV, PHI] = skew(f_n)
            self._f_n = f_n
        FT = np.multiply(F, T, out=self._FT)
        Phi: NDArray[np.float64] = np.add(_I, FT)  # (I + F T) + (F T / 2) F T, summed in that order
        Phi += np.multiply(FT, 0.5, out=self._FT_half).dot(FT)
        return Phi

    def process_noise(self, Phi: NDArray[np.float64], T: float) -> NDArray[np.float64]:
        """Discrete Q (trapezoid of ``Phi G Q G^T Phi^T``); ARW/VRW are isotropic, so
        ``C Q C^T = Q`` whatever the turntable angle."""
        Q: NDArray[np.float64] = 0.5 * ((Phi * self._q) @ Phi.T + self._Qc) * T
        return Q

    def predict(self, C_p_n_mean: NDArray[np.float64], f_n: NDArray[np.float64], T: float) -> None:
        """``x = Phi x``, ``P = Phi P Phi^T + Q`` with :meth:`process_noise`'s ``Q``, formed as
        ``Phi (P + Q_c T / 2) Phi^T + Q_c T / 2`` (the same, in one product less)."""
        Phi = self.transition(C_p_n_mean, f_n, T)
        self.x = Phi.dot(self.x)
        if T != self._Qh[0]:
            self._Qh = (T, (0.5 * T) * self._Qc)
        Qh = self._Qh[1]
        P = Phi.dot(self.P + Qh).dot(Phi.T)
        P += Qh
        self.P = P

    def update(self, v_en: NDArray[np.float64], H: NDArray[np.float64] = H_ZUPT) -> None:
        """Zero-velocity update with the computed horizontal velocity ``Z = [V_E, V_N]``: at the step's
        end (eq. 75, the default ``H``) or averaged over the step (:mod:`.step_mean_zupt` gives its ``H``).

        The observation noise adapts to the data (covariance matching over the last
        :data:`ADAPT_STEPS` innovations, beyond the paper): where vibration or a moving base leaves more
        velocity than the configured ``zupt_sigma_mps`` (the innovations' excess variance over
        ``H P H^T`` beyond :data:`ADAPT_FACTOR` times ``R``), ``R`` takes that excess, so the filter stays
        consistent and its 1-sigma honest instead of the estimate being thrown away. On a still base
        the innovations stay far below ``R`` and nothing changes."""
        P = self.P
        HP = H.dot(P)
        PHt = HP.T  # (P is symmetric)
        innovation = v_en - H.dot(self.x)
        r_e, r_n = self._adapted_r()
        # S^-1 in closed form (2 x 2, symmetric positive-definite)
        (h_ee, h_en), (_, h_nn) = HP.dot(H.T).tolist()
        s_ee, s_nn = h_ee + r_e, h_nn + r_n
        det = s_ee * s_nn - h_en * h_en
        K = PHt.dot(np.array(((s_nn / det, -h_en / det), (-h_en / det, s_ee / det))))
        # Normalised innovation squared (2 degrees of freedom): the filter's consistency check.
        i_e, i_n = innovation.tolist()
        self.nis_sum += (s_nn * i_e * i_e - 2.0 * h_en * i_e * i_n + s_ee * i_n * i_n) / det
        self.nis_count += 1
        item = (i_e * i_e - h_ee, i_n * i_n - h_nn)  # innovation^2 - H P H^T
        self._innov.append(item)
        self._innov_sum = (self._innov_sum[0] + item[0], self._innov_sum[1] + item[1])
        if len(self._innov) > ADAPT_STEPS:
            old = self._innov.popleft()
            self._innov_sum = (self._innov_sum[0] - old[0], self._innov_sum[1] - old[1])
        self.x = self.x + K.dot(innovation)
        # Joseph form (I - KH) P (I - KH)^T + K R K^T, multiplied out: P - KHP - (KHP)^T + K S K^T (the
        # same for any K, so first-order gain errors still leave P alone; rank-2 products only)
        KHP = K.dot(HP)
        KS = K.dot(np.array(((s_ee, h_en), (h_en, s_nn))))
        P = np.subtract(P, KHP)  # ((P - KHP) - KHP^T) + K S K^T, in place from here
        P -= KHP.T
        P += KS.dot(K.T)
        P_sym = np.add(P, P.T)
        P_sym *= 0.5
        self.P = P_sym

    def _adapted_r(self) -> tuple[float, float]:
        """The observation noise variances (E, N) now."""
        r_e, r_n = self._r0
        if len(self._innov) < ADAPT_STEPS:
            return r_e, r_n
        # mean innovation^2 minus mean H P H^T
        x_e, x_n = self._innov_sum[0] / ADAPT_STEPS, self._innov_sum[1] / ADAPT_STEPS
        return (x_e if x_e > ADAPT_FACTOR * r_e else r_e), (x_n if x_n > ADAPT_FACTOR * r_n else r_n)

    def take_feedback(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Return ``(phi, dV)`` for the strapdown and reset them in the state (closed loop)."""
        fed = self.x[:DV.stop].copy()
        self.x[:DV.stop] = 0.0
        return fed[PHI], fed[DV]

    def set_integral_prior(self, J: NDArray[np.float64], noise_cov: NDArray[np.float64]) -> None:
        """``psi`` at the start as ``J x + nu`` (``J`` (3, 15) on the other states, ``nu`` with covariance
        ``noise_cov``): the integral of the misalignment over the data before the filter started."""
        base = slice(0, PSI.start)
        P = self.P
        P[PSI, base] = J @ P[base, base]
        P[base, PSI] = P[PSI, base].T
        P[PSI, PSI] = J @ P[base, base] @ J.T + noise_cov
        self.x[PSI] = J @ self.x[base]

    def sigma(self, part: slice) -> NDArray[np.float64]:
        sigma: NDArray[np.float64] = np.sqrt(np.diag(self.P)[part])
        return sigma
