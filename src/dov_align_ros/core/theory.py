"""Theoretical alignment errors: paper eq. 60 (static), eqs. 64-69 (rotation), and noise floors.

All inputs SI (rad, rad/s, m/s^2, s); the experiments print these beside the measured values.
"""

from __future__ import annotations

import math

import numpy as np

from .earth import OMEGA_IE

__all__ = [
    "accel_average_floor", "dov_from_misalignment", "heading_change_from_dov", "heading_floor",
    "lsq_heading_misalignment_from_dov", "lsq_time_to_sigma",
    "kalman_tilt_floor", "misalignment_eq60", "misalignment_rotating", "rotation_averaged_p_to_b",
    "tilt_of", "z_bias_leak",
]


def misalignment_eq60(nabla_n: np.ndarray, eps_n: np.ndarray, eta: float, xi: float, lat_rad: float,
                      g: float) -> np.ndarray:
    """Eq. 60: ``phi = [-nabla_N/g - xi, nabla_E/g + eta, (nabla_E/g + eta) tan L - eps_E/(w_ie cos L)]``.

    ``nabla_n`` and ``eps_n`` are the accelerometer bias and gyro drift as seen in n (averaged over
    the alignment when the IMU turns: see :func:`rotation_averaged_p_to_b`).
    """
    nE, nN = float(nabla_n[0]), float(nabla_n[1])
    eE = float(eps_n[0])
    return np.array([
        -nN / g - xi,
        nE / g + eta,
        (nE / g + eta) * math.tan(lat_rad) - eE / (OMEGA_IE * math.cos(lat_rad)),
    ])


def rotation_averaged_p_to_b(omega_rps: float, t_s: float) -> np.ndarray:
    """Time average of ``C_p^b = Rz(omega tau)`` over ``[0, t]`` (eqs. 62-66).

    The x/y block is ``1/(omega t) [[sin wt, cos wt - 1], [1 - cos wt, sin wt]]``; it vanishes over
    whole revolutions. z is not modulated.
    """
    wt = omega_rps * t_s
    if abs(wt) < 1e-12:
        return np.eye(3)
    s, c = math.sin(wt), math.cos(wt)
    M = np.eye(3)
    M[:2, :2] = np.array([[s, c - 1.0], [1.0 - c, s]]) / wt
    return M


def misalignment_rotating(C_b_n: np.ndarray, nabla_p: np.ndarray, eps_p: np.ndarray, eta: float,
                          xi: float, lat_rad: float, g: float, omega_rps: float, t_s: float) -> np.ndarray:
    """Eqs. 67-69 generalised to any base attitude: eq. 60 with the rotation-averaged sensor errors.

    Derived from eq. 60 with eqs. 64-66, not copied from eqs. 67-69 as printed: the printed closed
    forms of eqs. 67 and 68 (and the first term of eq. 69) carry the opposite sign to what eq. 60
    with eqs. 64/65 gives (checked against direct quadrature in the tests); and the paper's
    ``alpha = arccos(nabla_x / |nabla|)`` holds only for ``nabla_y >= 0``.
    """
    M = rotation_averaged_p_to_b(omega_rps, t_s)
    return misalignment_eq60(C_b_n @ M @ nabla_p, C_b_n @ M @ eps_p, eta, xi, lat_rad, g)


def dov_from_misalignment(phi: np.ndarray) -> tuple[float, float]:
    """Eq. 60 inverted once the horizontal biases are modulated out: ``eta = phi_N``, ``xi = -phi_E``."""
    return float(phi[1]), float(-phi[0])


def heading_change_from_dov(eta: float, lat_rad: float) -> float:
    """Heading (phi_U) change that compensating a DOV removes: the DOV term of eq. 60, ``eta tan L``."""
    return eta * math.tan(lat_rad)


def lsq_heading_misalignment_from_dov(C_b_n: np.ndarray, eta: float, xi: float, lat_rad: float) -> float:
    """``phi_U`` of the x/y-gyro least-squares heading (:mod:`.heading_lsq`) in a frame levelled on the
    plumb line (a DOV alone: ``phi_E = -xi``, ``phi_N = eta``), to first order.

    The heading is fitted to the base-frame x/y Earth rate only: with ``a = [C_n^b (U x w)]_xy`` (what a
    heading change moves) and ``r = [C_n^b (phi x w)]_xy`` (what the plumb-line tilt moves), the fit
    turns by ``delta = a.r / a.a`` and ``phi_U = -delta``. On a level base this is eq. 60's
    ``eta tan L``; on a tilted base ``xi`` enters too (the vertical Earth rate seen by the tilted x/y
    gyros), and less of ``eta``.
    """
    w = np.array([0.0, OMEGA_IE * math.cos(lat_rad), OMEGA_IE * math.sin(lat_rad)])
    phi = np.array([-xi, eta, 0.0])
    C_n_b = np.asarray(C_b_n, dtype=float).T
    a = (C_n_b @ np.cross([0.0, 0.0, 1.0], w))[:2]
    r = (C_n_b @ np.cross(phi, w))[:2]
    return -float(a @ r) / float(a @ a)


def lsq_time_to_sigma(t_limit_s: float, rest_s: float) -> float:
    """Data time at which the encoder lsq DOV reaches the 1-sigma that the averaging limit
    ``VRW / (g sqrt(T))`` reaches at ``T = t_limit_s``, when the first ``rest_s`` are at one angle.

    At rest the accelerometers measure only ``C_b^p f^b + nabla`` (per component the same information
    per second as while turning); once a rotation of ``T_r`` has separated ``nabla`` (to ``1/T_r``), the
    rest is worth ``T_s T_r / (T_s + T_r)`` seconds of rotation. So
    ``T_r + T_s T_r / (T_s + T_r) = t_limit`` and the time is ``T_s + T_r``.
    """
    if rest_s <= 0.0:
        return t_limit_s
    b = 2.0 * rest_s - t_limit_s
    t_rot = 0.5 * (-b + math.sqrt(b * b + 4.0 * t_limit_s * rest_s))
    return rest_s + t_rot


def z_bias_leak(nabla_z: float, tilt_rad: float, g: float) -> float:
    """Horizontal leak of the unmodulated z accelerometer bias into the DOV: ``nabla_z sin(tilt)/g``."""
    return nabla_z * math.sin(tilt_rad) / g


def kalman_tilt_floor(arw_rad_rts: float, vrw_mps_rts: float, g: float) -> float:
    """Final-tilt floor of a filter that tracks a tilt the gyro noise keeps moving: ``sqrt(ARW VRW/g)``."""
    return math.sqrt(arw_rad_rts * vrw_mps_rts / g)


def accel_average_floor(vrw_mps_rts: float, g: float, t_s: float) -> float:
    """DOV floor of averaging the accelerometers for ``t`` seconds: ``VRW / (g sqrt(T))``."""
    return vrw_mps_rts / (g * math.sqrt(t_s))


def heading_floor(arw_rad_rts: float, lat_rad: float, t_s: float) -> float:
    """Gyrocompass heading floor: ``ARW / (w_ie cos L sqrt(T))``."""
    return arw_rad_rts / (OMEGA_IE * math.cos(lat_rad) * math.sqrt(t_s))


def tilt_of(C_b_n: np.ndarray) -> float:
    """Angle between the base z axis and the local vertical, rad."""
    return math.acos(max(-1.0, min(1.0, float(C_b_n[2, 2]))))
