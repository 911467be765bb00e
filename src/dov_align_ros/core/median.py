"""The median of a few numbers, the value ``np.median`` gives, without its array machinery.

``np.median`` imports ``numpy.ma`` on its first call (about 25 ms of a replay's start) and builds arrays
for what are here a few hundred numbers at most; this sorts a list instead.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray

__all__ = ["median"]


def median(values: Iterable[float] | NDArray[np.float64]) -> float:
    """The middle value, or the mean of the two middle ones (as ``np.median``: ``(a + b) / 2``); NaN if
    any value is NaN, as ``np.median`` gives it. ``values`` must not be empty."""
    s = values.tolist() if isinstance(values, np.ndarray) else list(values)
    if any(v != v for v in s):
        return math.nan
    s.sort()
    n = len(s)
    if n % 2:
        return float(s[n // 2])
    return (s[n // 2 - 1] + s[n // 2]) / 2.0
