"""The base's mean attitude from the Kalman filter (beyond the paper: a moving base).

On a moving base the attitude to report is the base's mean over the alignment's data (the reference,
../shared/spec/interfaces.md), not the attitude of the last sample. With the filter's final frame
``A_end`` every sample's base attitude is ``C_b^n'(t_k) = C_{i_n0}^n(t_k) A_end C_b^{i_p0}(t_k)``, and
their chordal mean is ``A_end P`` with ``P`` from the tracked base attitude
(:meth:`~.base_reference.BaseReference.reference`, bumps carried back). Its misalignment is the mean,
over the samples, of the misalignment ``delta_k`` of the final frame carried back to ``t_k``.

The filter's integral state ``psi = int phi dt`` (:mod:`.kalman`) holds the mean misalignment of the
frames it computed on the way (``A_k`` at step k, the coarse frame before it), estimated from all the
data. Frame k and the final frame differ by the feedback still to come,
``F_k = C_{i_n0}^n(t_k) A_end A_k^T C_{i_n0}^n(t_k)^T = exp([f_k x])`` (known), so
``delta_k = phi_k - f_k`` to second order in the small ``phi_k - f_k`` (the large coarse-frame errors
``phi_k ~ f_k`` cancel in the second-order term), and the mean attitude is

    R = exp([(psi / T - mean_k f_k) x]) A_end P.

``mean_k F_k`` is linear in ``A_end``: ``sum_k n_k E_k A_end B_k`` with ``E_k = C_{i_n0}^n(t_k)``,
``B_k = A_k^T E_k^T`` is ``K vec(A_end)`` with ``K = sum_k n_k (B_k^T kron E_k)``, accumulated per
step (81 numbers), so ``A_end`` enters only at the end.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FrameHistory"]


class FrameHistory:
    """``K = sum_k n_k (B_k^T kron E_k)`` over the filter steps (and the data before the filter)."""

    def __init__(self) -> None:
        self.K = np.zeros((9, 9))
        self.n = 0

    def add(self, E: np.ndarray, A_k: np.ndarray, n: int) -> None:
        """One step of ``n`` samples computed in frame ``A_k`` at a moment where ``C_{i_n0}^n = E``."""
        B = A_k.T @ E.T
        self.K += n * np.kron(B.T, E)
        self.n += int(n)

    def mean_feedback(self, A_end: np.ndarray) -> np.ndarray:
        """``mean_k f_k`` (rad, in n): the antisymmetric part of ``mean_k F_k``."""
        if not self.n:
            return np.zeros(3)
        X = (self.K @ A_end.reshape(-1, order="F")).reshape(3, 3, order="F") / self.n
        W = 0.5 * (X - X.T)
        return np.array([W[2, 1], W[0, 2], W[1, 0]])
