"""The zero-velocity observation as the mean velocity over each filter step (beyond the paper's eq. 75).

Eq. 75 observes the computed velocity ``[V_E, V_N]`` at the end of each step, i.e. samples it once a
step (10 Hz at 0.1-s steps). A base that vibrates at tens of Hz moves: 0.05 g at 10.3 Hz is a velocity
of 7.6 mm/s (76 times the 0.1-mm/s observation noise), and sampled at 10 Hz it aliases to 0.3 Hz, where
the filter takes its slope for a tilt (``dV' = f^n x phi``) or, after covariance matching, loses most
of its information: measured on the ``experiment motion`` class "vibration 0.05 g, 10-45 Hz", the
Kalman xi RMSE was 1.39x the still base's on the same draws.

Observed instead is the mean over the step's samples of the computed velocity: a boxcar over the step,
with nulls at every multiple of the step rate (10, 20, 30, 40 Hz) and a bounded vibration averaging to
its displacement change over the step. With the step's specific-force integral ``S`` (i_p0) and
``c_k = int_{t_prev}^{t_k} C_p^{i_p0} f^p dt`` up to its sample k,

    mean_k v_k = v_end - C_{i_p0}^n lag,   lag = S - mean_k c_k,

(the modelled gravity has no horizontal part), and its error, with eq. 71 over the last part of the step,

    delta(mean_k v_k) = dV_end - tau (f^n x phi + C_p^n nabla + dg),   tau = mean_k (t_end - t_k),

which :func:`observation_matrix` writes as ``H``. On a turning base with a lever arm ``r`` (in b) the
IMU point's own velocity ``C_b^n [omega_b x] r`` is taken out the same way, averaged over the step:
``lever_rate = mean_k C_b^{i_p0}(t_k) [omega_b(t_k) x]``, so that velocity is ``C_{i_p0}^n lever_rate r``.
On a still base the mean and the end velocity differ by the VRW within one step (0.02 mm/s at Table 1's
sensors), and the still-base figures stay as they were (Kalman RMSE 0.211"/0.403" to 0.211"/0.404",
10 draws).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .kalman import DG, DV, N_STATES, NABLA, PHI
from .rotations import skew

__all__ = ["StepMeanObservation", "StepMeans", "observation_matrix", "step_means"]

Rows = NDArray[np.float64]
StepMeans = tuple[Rows, Rows, Rows]
"""Per step: ``lag`` (3,) in i_p0, ``tau`` (s) and ``lever_rate`` (3, 3): see the module docstring."""


def step_means(incr: Rows, t: Rows, starts: NDArray[np.intp], ends: NDArray[np.intp], Q: Rows,
               omega_b: Rows) -> StepMeans:
    """The step means of a block: ``incr`` (N, 3) the trapezoid increments of ``C_p^{i_p0} f^p dt``
    ending at each sample (the first from the sample before the block), ``t`` (N,) the sample times (s),
    each step the samples ``starts[j] .. ends[j]``, ``Q = C_b^{i_p0}`` (N, 3, 3) and ``omega_b`` (N, 3)."""
    count = (ends - starts + 1).astype(float)
    c = _cumsum_per_step(incr, starts, ends)
    lag = c[ends] - np.add.reduceat(c, starts, axis=0) / count[:, None]
    tau = t[ends] - np.add.reduceat(t, starts) / count
    W = np.zeros((len(t), 3, 3))  # [omega_b x] per sample
    W[:, 0, 1], W[:, 0, 2], W[:, 1, 2] = -omega_b[:, 2], omega_b[:, 1], -omega_b[:, 0]
    W[:, 1, 0], W[:, 2, 0], W[:, 2, 1] = omega_b[:, 2], -omega_b[:, 1], omega_b[:, 0]
    lever_rate = np.add.reduceat(np.matmul(Q, W), starts, axis=0) / count[:, None, None]
    return lag, tau, lever_rate


def _cumsum_per_step(incr: Rows, starts: NDArray[np.intp], ends: NDArray[np.intp]) -> Rows:
    """The running sum of ``incr`` from each step's start: summed one step at a time from zero, so a step's
    figures are the same to the bit however the samples were split into blocks."""
    c: Rows = np.array(incr, dtype=np.float64)
    length = ends - starts + 1
    for m in range(1, int(length.max()) if len(length) else 0):
        k = starts[length > m] + m
        c[k] += c[k - 1]
    return c


class StepMeanObservation:
    """``H`` (2, N_STATES) of the step-mean velocity ``[V_E, V_N]``: eq. 75's ``[0 I_2 0]`` on ``dV`` and,
    carried back ``tau`` seconds through eq. 71, ``-tau [f^n x]`` on ``phi``, ``-tau C_p^n`` on
    ``nabla`` and ``-tau I`` on ``dg`` (when those states are on). One per filter: a call rewrites the
    same array (read it before the next call)."""

    def __init__(self, f_n: Rows, dg_on: bool) -> None:
        self._H = np.zeros((2, N_STATES))
        self._H[0, DV.start] = self._H[1, DV.start + 1] = 1.0
        self._f_x = skew(f_n)[:2].copy()
        self._H_phi, self._H_nabla = self._H[:, PHI], self._H[:, NABLA]  # (views: set per step)
        self._dg_on = dg_on
        self._tau = math.nan

    def __call__(self, tau: float, C_p_n_mean: Rows) -> Rows:
        H = self._H
        if tau != self._tau:  # the parts of tau alone (the same for every full step)
            self._tau = tau
            np.multiply(self._f_x, -tau, out=self._H_phi)
            if self._dg_on:
                H[0, DG.start] = H[1, DG.start + 1] = -tau
        np.multiply(C_p_n_mean[:2], -tau, out=self._H_nabla)
        return H


def observation_matrix(tau: float, C_p_n_mean: Rows, f_n: Rows, dg_on: bool) -> Rows:
    """:class:`StepMeanObservation`'s ``H`` as a new array."""
    H: Rows = StepMeanObservation(f_n, dg_on)(tau, C_p_n_mean).copy()
    return H
