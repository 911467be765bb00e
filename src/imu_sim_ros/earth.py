"""Earth models in the local geodetic frame n = East-North-Up (normal to the WGS-84 ellipsoid).

- normal gravity: the paper's eq. (2) or the closed-form WGS-84 Somigliana formula, both with the
  free-air term -3.086e-6 h;
- gravity magnitude `g = g0 + dg` (paper eq. 3, `dg` the gravity anomaly);
- specific force at rest with a deflection of the vertical (geodetic sign, see
  shared/spec/interfaces.md): `f_n = g [eta, xi, 1] / |[eta, xi, 1]|`, so `|f_n| == g` exactly;
- Earth rate `omega_ie^n = [0, omega_ie cos L, omega_ie sin L]` (L geodetic latitude).
"""

from __future__ import annotations

import math

import numpy as np

OMEGA_IE: float = 7.292115e-5
"""Earth rotation rate (rad/s), WGS-84."""

# Closed-form WGS-84 Somigliana normal gravity.
SOMIGLIANA_GAMMA_E: float = 9.7803253359
SOMIGLIANA_K: float = 0.00193185265241
WGS84_E2: float = 0.00669437999013
FREE_AIR_GRADIENT: float = 3.086e-6
"""m/s^2 per metre of ellipsoidal height."""

GRAVITY_MODELS: tuple[str, ...] = ("paper_eq2", "somigliana")


def normal_gravity_paper_eq2(lat_rad: float, h_m: float) -> float:
    """Normal gravity g0 (m/s^2), paper eq. (2).

    g0 = 9.780327 (1 + 0.00527094 sin^2 L + 0.0000232718 sin^2 2L) - 0.3086e-5 h
    """
    s2 = math.sin(lat_rad) ** 2
    s2_2 = math.sin(2.0 * lat_rad) ** 2
    return 9.780327 * (1.0 + 0.00527094 * s2 + 0.0000232718 * s2_2) - 0.3086e-5 * h_m


def normal_gravity_somigliana(lat_rad: float, h_m: float) -> float:
    """Normal gravity g0 (m/s^2): closed-form WGS-84 Somigliana formula minus 3.086e-6 h.

    gamma = gamma_e (1 + k sin^2 L) / sqrt(1 - e^2 sin^2 L)
    """
    s2 = math.sin(lat_rad) ** 2
    gamma = SOMIGLIANA_GAMMA_E * (1.0 + SOMIGLIANA_K * s2) / math.sqrt(1.0 - WGS84_E2 * s2)
    return gamma - FREE_AIR_GRADIENT * h_m


def normal_gravity(model: str, lat_rad: float, h_m: float) -> float:
    """Normal gravity g0 (m/s^2) of the named model (`paper_eq2` | `somigliana`)."""
    if model == "paper_eq2":
        return normal_gravity_paper_eq2(lat_rad, h_m)
    if model == "somigliana":
        return normal_gravity_somigliana(lat_rad, h_m)
    raise ValueError(f"unknown gravity model {model!r}, expected one of {GRAVITY_MODELS}")


def earth_rate_n(lat_rad: float) -> np.ndarray:
    """Earth rate in ENU (rad/s): [0, omega_ie cos L, omega_ie sin L]."""
    return np.array([0.0, OMEGA_IE * math.cos(lat_rad), OMEGA_IE * math.sin(lat_rad)])


def specific_force_n(g_mps2: float, eta_rad: float, xi_rad: float) -> np.ndarray:
    """Specific force at rest in ENU (m/s^2): g [eta, xi, 1] / |[eta, xi, 1]| (geodetic DOV sign).

    This is the upward plumb line scaled to the gravity magnitude; to first order it equals
    [0, 0, g] - delta g^n of paper eq. (1) with delta g^n = [-eta g, -xi g, dg].
    """
    u = np.array([eta_rad, xi_rad, 1.0])
    return g_mps2 * u / np.linalg.norm(u)
