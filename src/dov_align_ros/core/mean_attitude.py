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

``mean_k F_k = sum_k n_k E_k A_end B_k / n`` with ``E_k = C_{i_n0}^n(t_k)``, ``B_k = A_k^T E_k^T``, kept
per step (18 numbers), so ``A_end`` enters only at the end.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FrameHistory"]


class FrameHistory:
    """Per filter step (and the data before the filter): ``n_k``, ``E_k`` and ``A_k``; ``B_k = A_k^T E_k^T``
    and the sum ``sum_k n_k E_k A_end B_k`` are formed when asked for."""

    def __init__(self) -> None:
        self._E: list[np.ndarray] = []
        self._A: list[np.ndarray] = []
        self._n: list[float] = []
        self._arrays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def add(self, E: np.ndarray, A_k: np.ndarray, n: int) -> None:
        """One step of ``n`` samples computed in frame ``A_k`` at a moment where ``C_{i_n0}^n = E``."""
        self._E.append(E)
        self._A.append(A_k)
        self._n.append(float(n))
        self._arrays = None

    @property
    def n(self) -> int:
        return int(round(sum(self._n)))

    def mean_feedback(self, A_end: np.ndarray) -> np.ndarray:
        """``mean_k f_k`` (rad, in n): the antisymmetric part of ``mean_k F_k``."""
        if not self._n:
            return np.zeros(3)
        if self._arrays is None:
            E_k = np.array(self._E)
            B_k = np.swapaxes(np.array(self._A), 1, 2) @ np.swapaxes(E_k, 1, 2)
            self._arrays = (E_k, B_k, np.array(self._n))
        E, B, n = self._arrays
        X = np.einsum("k,kij,jl,klm->im", n, E, A_end, B) / n.sum()
        W = 0.5 * (X - X.T)
        return np.array([W[2, 1], W[0, 2], W[1, 0]])
