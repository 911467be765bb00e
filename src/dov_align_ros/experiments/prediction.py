"""Predicted attitude errors of an alignment from eq. 60 with the turntable-averaged sensor errors."""

from __future__ import annotations

import math

import numpy as np

from imu_sim_ros.simulator import Simulator

from ..earth import DPH, UG
from ..rotations import rot_z_many, skew
from ..theory import misalignment_eq60
from .runner import attitude_errors_arcsec


def averaged_C_p_b(sim: Simulator, t_from_s: float, t_to_s: float, n: int = 20001) -> np.ndarray:
    """Time average of ``C_p^b = Rz(theta(t))`` over the window (the modulation of eqs. 62-66)."""
    t = np.linspace(t_from_s, t_to_s, n)
    return rot_z_many(sim.truth_theta(t)).mean(axis=0)


def predicted_misalignment(sim: Simulator, t_from_s: float, t_to_s: float, with_dov: bool = True,
                           with_sensors: bool = True) -> np.ndarray:
    """Eq. 60 with ``nabla^n = C_b^n <C_p^b> nabla^p`` and ``eps^n`` likewise over the window."""
    tr = sim.truth
    M = averaged_C_p_b(sim, t_from_s, t_to_s)
    imu = sim.cfg.imu
    nabla_p = np.array(imu.accel_bias_ug) * UG if with_sensors else np.zeros(3)
    eps_p = np.array(imu.gyro_drift_dph) * DPH if with_sensors else np.zeros(3)
    eta, xi = (tr.eta_rad, tr.xi_rad) if with_dov else (0.0, 0.0)
    return misalignment_eq60(tr.C_b_n @ M @ nabla_p, tr.C_b_n @ M @ eps_p, eta, xi,
                             math.radians(tr.lat_deg), tr.g_mps2)


def attitude_errors_from_phi(C_b_n: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """(pitch, roll, heading) errors in arcsec of ``C' = (I - [phi x]) C`` (the conversion of [25])."""
    from ..rotations import orthonormalize
    C_err = orthonormalize((np.eye(3) - skew(phi)) @ C_b_n)
    return attitude_errors_arcsec(C_err, C_b_n)
