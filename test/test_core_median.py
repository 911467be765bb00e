"""core.median gives np.median's value (to the bit) for the counts and kinds of numbers it is used on."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dov_align_ros.core.median import median


@pytest.mark.parametrize("n", [1, 2, 3, 4, 7, 10, 301, 1000])
def test_median_is_numpys_to_the_bit(n):
    rng = np.random.default_rng(n)
    for scale in (1e-9, 1.0, 3e7):
        x = rng.standard_normal(n) * scale + rng.uniform(-1, 1) * scale
        assert median(x) == float(np.median(x))
        assert median(x.tolist()) == float(np.median(x))
        assert median(np.sort(x)[::-1]) == float(np.median(x))


def test_integers_ties_and_nan():
    steps = [10_000_000, 10_000_001, 9_999_999, 10_000_001]
    assert int(median(steps)) == int(np.median(steps))
    assert median(iter([2.0, 2.0, 1.0])) == 2.0
    assert median([3.0, 1.0]) == 2.0
    assert math.isnan(median([1.0, math.nan, 2.0]))
    assert math.isnan(float(np.median([1.0, math.nan, 2.0])))
    assert median([math.inf, 1.0, 2.0]) == 2.0
