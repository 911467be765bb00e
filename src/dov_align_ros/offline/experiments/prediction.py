"""Predicted attitude errors of an alignment: eq. 60's DOV term, as Euler-angle errors."""

from __future__ import annotations

import math

import numpy as np

from imu_sim_ros.simulator import Simulator

from ...core.rotations import orthonormalize, skew
from ...core.theory import misalignment_eq60
from .runner import attitude_errors_arcsec


def dov_misalignment(sim: Simulator) -> np.ndarray:
    """Eq. 60 with the horizontal sensor errors modulated out: the simulated DOV's misalignment."""
    tr = sim.truth
    return misalignment_eq60(np.zeros(3), np.zeros(3), tr.eta_rad, tr.xi_rad, math.radians(tr.lat_deg),
                             tr.g_mps2)


def attitude_errors_from_phi(C_b_n: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """(pitch, roll, heading) errors in arcsec of ``C' = (I - [phi x]) C`` (the conversion of [25])."""
    C_err = orthonormalize((np.eye(3) - skew(phi)) @ C_b_n)
    return attitude_errors_arcsec(C_err, C_b_n)
