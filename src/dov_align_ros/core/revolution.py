"""Average of the computed base attitude over the last whole turntable revolution.

Under rotation modulation the errors of the horizontal sensors make the computed frame oscillate at
the table's period (paper eqs. 67-69: "the integration of the horizontal misalignment angle caused
by IMU errors during a rotation period is zero"). With ``[0.01 deg/h`` drift at 12 deg/s the
oscillation is about ``eps / omega_table = 0.05"``, which the filter cannot tell from a bias. The
attitude reported once a revolution is complete is the mean over the last one, weighted by angle
(uniform in angle: pitfall 5); before that, or without rotation, the latest attitude.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

import numpy as np

from .rotations import orthonormalize

__all__ = ["FULL_TURN", "RevolutionAverage"]

FULL_TURN = 2.0 * math.pi


class RevolutionAverage:
    """The stored attitudes are kept as the factors they are a product of and multiplied out (left to
    right, as the caller would) only when the mean asks for them: most are dropped a revolution later
    without ever being needed."""

    def __init__(self) -> None:
        self._hist: deque[tuple[float, np.ndarray | tuple[np.ndarray, ...]]] = deque()

    def add(self, theta: float, *C_b_n: np.ndarray) -> None:
        """One filter step: the encoder angle and the computed ``C_b^n`` after feedback, or the matrices
        whose product it is (the arrays must not change afterwards)."""
        h = self._hist
        if h and (theta - h[-1][0]) * (h[-1][0] - h[0][0]) < 0.0:
            h.clear()  # the table reversed: a new monotonic run starts
        h.append((theta, C_b_n[0] if len(C_b_n) == 1 else C_b_n))
        while len(h) > 2 and abs(theta - h[1][0]) >= FULL_TURN:
            h.popleft()

    def _attitudes(self) -> list[tuple[float, np.ndarray]]:
        """The stored entries with every product formed (and kept formed)."""
        h = [(th, C if isinstance(C, np.ndarray) else _product(C)) for th, C in self._hist]
        self._hist = deque(h)
        return h

    def transform(self, fn: Callable[[float, float, np.ndarray], np.ndarray]) -> None:
        """Replace every stored ``C_b^n`` by ``fn(theta, dtheta, C_b^n)``; ``dtheta`` is the angle step
        to that entry from the previous one (the first entry takes its successor's)."""
        h = self._attitudes()
        steps = [h[k][0] - h[k - 1][0] for k in range(1, len(h))]
        steps = steps[:1] + steps if steps else [0.0] * len(h)
        self._hist = deque((th, fn(th, d, C)) for (th, C), d in zip(h, steps))

    def mean(self, latest: np.ndarray) -> np.ndarray:
        """Angle-weighted mean over exactly the last revolution, or ``latest`` when there is none."""
        if len(self._hist) < 3 or abs(self._hist[-1][0] - self._hist[0][0]) < FULL_TURN:
            return latest
        h = self._attitudes()
        theta = np.array([a for a, _ in h])
        C = np.array([c for _, c in h])
        start = theta[-1] - math.copysign(FULL_TURN, theta[-1] - theta[0])
        # Trapezoid in angle over [start, theta_end]; the first interval is cut at `start`.
        d = np.abs(np.diff(theta))
        mids = 0.5 * (C[1:] + C[:-1])
        overshoot = abs(theta[1] - start)
        w = d.copy()
        w[0] = overshoot
        frac = overshoot / d[0] if d[0] > 0 else 0.0
        C_start = C[1] + (C[0] - C[1]) * frac
        mids[0] = 0.5 * (C_start + C[1])
        M = np.einsum("k,kij->ij", w, mids) / w.sum()
        return orthonormalize(M)


def _product(factors: tuple[np.ndarray, ...]) -> np.ndarray:
    out = factors[0]
    for f in factors[1:]:
        out = out.dot(f)
    return out
