"""The alignment's Earth model: rotation rate, normal gravity, the inertial-frame rotation of n.

Frames: ``n`` is local ENU on the ellipsoid normal; ``i_n0`` is the n frame frozen (inertially) at the
start of alignment (paper Sec. 2). Written separately from the simulator's truth model on purpose.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .errors import ConfigError
from .rotations import skew

OMEGA_IE = 7.292115e-5
"""Earth rotation rate, rad/s (WGS-84)."""

_EYE3 = np.eye(3)
_EYE3.setflags(write=False)  # added to, never changed


def normal_gravity_eq2(lat_rad: float, h_m: float) -> float:
    """Normal gravity, paper eq. 2 (m/s^2)."""
    s = math.sin(lat_rad)
    s2 = math.sin(2.0 * lat_rad)
    return 9.780327 * (1.0 + 0.00527094 * s * s + 0.0000232718 * s2 * s2) - 0.3086e-5 * h_m


def normal_gravity_somigliana(lat_rad: float, h_m: float) -> float:
    """Closed-form WGS-84 Somigliana normal gravity with the free-air term -3.086e-6 h (m/s^2)."""
    s2 = math.sin(lat_rad) ** 2
    gamma_e, k, e2 = 9.7803253359, 0.00193185265241, 0.00669437999013
    return gamma_e * (1.0 + k * s2) / math.sqrt(1.0 - e2 * s2) - 3.086e-6 * h_m


def normal_gravity(model: str, lat_rad: float, h_m: float) -> float:
    """Normal gravity by name: ``paper_eq2`` or ``somigliana``."""
    if model == "paper_eq2":
        return normal_gravity_eq2(lat_rad, h_m)
    if model == "somigliana":
        return normal_gravity_somigliana(lat_rad, h_m)
    raise ConfigError(f"unknown gravity model {model!r}")


def omega_ie_n(lat_rad: float) -> NDArray[np.float64]:
    """Earth rate in ENU: ``[0, w cos L, w sin L]``."""
    return np.array([0.0, OMEGA_IE * math.cos(lat_rad), OMEGA_IE * math.sin(lat_rad)])


def specific_force_n(g_mps2: float, eta_rad: float = 0.0, xi_rad: float = 0.0) -> NDArray[np.float64]:
    """Static specific force in n with a DOV: ``g [eta, xi, 1] / |.|`` (paper eq. 1 direction)."""
    u = np.array([eta_rad, xi_rad, 1.0])
    f_n: NDArray[np.float64] = g_mps2 * u / np.linalg.norm(u)
    return f_n


class EarthFrameRotation:
    """``C_n^{i_n0}(t)`` of paper eq. 29 (eq. 5 is its transpose) and its time integral.

    With ``K = [omega_ie^n x]`` (constant for a static base),
    ``C_n^{i_n0}(t) = I + sin(w t)/w K + (1 - cos(w t))/w^2 K^2``.
    """

    def __init__(self, lat_rad: float):
        self.K = skew(omega_ie_n(lat_rad))
        self.K2 = self.K @ self.K
        self.w = OMEGA_IE

    def C_n_in0(self, t: float) -> NDArray[np.float64]:
        wt = self.w * t
        return _EYE3 + math.sin(wt) / self.w * self.K + (1.0 - math.cos(wt)) / self.w**2 * self.K2

    def C_in0_n(self, t: float) -> NDArray[np.float64]:
        """``C_{i_n0}^n(t)`` (paper eq. 5)."""
        C: NDArray[np.float64] = self.C_n_in0(t).T
        return C

    def C_in0_n_many(self, t: np.ndarray) -> NDArray[np.float64]:
        """``C_{i_n0}^n(t_k)`` for an array of times, shape (N, 3, 3) (paper eq. 5)."""
        wt = self.w * np.asarray(t)
        a = (-np.sin(wt) / self.w)[:, None, None]
        b = ((1.0 - np.cos(wt)) / self.w**2)[:, None, None]
        return np.eye(3)[None] + a * self.K[None] + b * self.K2[None]

    def integral_C_n_in0(self, t: float) -> NDArray[np.float64]:
        """``int_0^t C_n^{i_n0}(tau) d tau`` in closed form."""
        wt = self.w * t
        return (t * np.eye(3) + (1.0 - math.cos(wt)) / self.w**2 * self.K
                + (t - math.sin(wt) / self.w) / self.w**2 * self.K2)


__all__ = [
    "OMEGA_IE", "EarthFrameRotation",
    "normal_gravity", "normal_gravity_eq2", "normal_gravity_somigliana", "omega_ie_n",
    "specific_force_n",
]
