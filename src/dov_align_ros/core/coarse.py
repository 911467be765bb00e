"""Inertial-frame coarse alignment (paper eqs. 4-7) with the velocity two-vector construction.

``C_p^n(t) = C_{i_n0}^n(t) C_{i_p0}^{i_n0} C_p^{i_p0}(t)`` (eq. 4, with the IMU frame p for b).
``C_p^{i_p0}`` comes from the gyros (:mod:`.strapdown`), ``C_{i_n0}^n`` from latitude and time (eq. 5).
The constant ``C_{i_p0}^{i_n0}`` is solved from two vector pairs (eq. 7). Instead of single gravity
samples, which carry the full accelerometer noise, the vectors are the specific force integrated
from the start, as practitioners do:
``V^{i_p0}(t) = int C_p^{i_p0} f^p dt`` (measured, trapezoid) and
``V^{i_n0}(t) = int C_n^{i_n0} f^n dt`` (closed form, :class:`EarthFrameRotation`),
taken at ``t1 = T/2`` and ``t2 = T``.
"""

from __future__ import annotations

import numpy as np

from .earth import EarthFrameRotation
from .rotations import triad

__all__ = ["CoarseAligner"]


class CoarseAligner:
    """Accumulates ``V^{i_p0}`` block by block and solves ``C_{i_p0}^{i_n0}`` on demand."""

    def __init__(self, earth: EarthFrameRotation, f_n_model: np.ndarray):
        self.earth = earth
        self.f_n_model = f_n_model
        self.V = np.zeros(3)
        self._t_last = 0.0
        self._epochs: list[float] = [0.0]
        self._V_epochs: list[np.ndarray] = [np.zeros(3)]

    def add(self, t_end: float, dV: np.ndarray) -> None:
        """One step: its end time since the start (s) and ``int C_p^{i_p0} f^p dt`` over it."""
        self.V = self.V + dV
        self._t_last = float(t_end)
        self._epochs.append(self._t_last)
        self._V_epochs.append(self.V.copy())

    @property
    def duration(self) -> float:
        return self._t_last

    def solve(self) -> np.ndarray:
        """``C_{i_p0}^{i_n0}`` from the epochs nearest ``T/2`` and ``T`` (eq. 7)."""
        T = self._t_last
        k1 = int(np.argmin(np.abs(np.asarray(self._epochs) - 0.5 * T)))
        t1, V1 = self._epochs[k1], self._V_epochs[k1]
        V1_n = self.earth.integral_C_n_in0(t1) @ self.f_n_model
        V2_n = self.earth.integral_C_n_in0(T) @ self.f_n_model
        return triad(V1_n, V2_n, V1, self.V)
