"""The one units module of the alignment (``dov_align_ros.core.units``): factors and int-ns stamps."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from dov_align_ros.core import units as U


def test_unit_factors():
    assert U.ARCSEC == pytest.approx(math.radians(1.0) / 3600.0, rel=1e-15)
    assert 1296000 * U.ARCSEC == pytest.approx(2.0 * math.pi, rel=1e-15)
    assert U.DPH * 3600.0 == pytest.approx(math.radians(1.0), rel=1e-15)  # 1 deg/h in rad/s
    assert U.DPSH * 60.0 == pytest.approx(math.radians(1.0), rel=1e-15)  # 1 deg/sqrt(h) in rad/sqrt(s)
    assert U.UG == pytest.approx(9.80665e-6, rel=1e-15)
    assert U.MGAL == 1e-5 and U.UGAL == 1e-8 and U.MGAL == pytest.approx(1000 * U.UGAL, rel=1e-15)
    assert U.NS_PER_S == 10**9 and isinstance(U.NS_PER_S, int)


@pytest.mark.parametrize("ns", [0, 1, 999_999_999, 1_700_000_000_123_456_789, -1, -1_500_000_000])
def test_stamps_round_trip(ns):
    sec, nanosec = U.sec_nanosec(ns)
    assert 0 <= nanosec < U.NS_PER_S
    assert U.stamp_ns(SimpleNamespace(sec=sec, nanosec=nanosec)) == ns


def test_stamp_of_a_1_7e9_epoch_is_exact():
    """An epoch stamp loses nothing (a float of seconds would: 1.7e9 s has ~0.2 us resolution)."""
    assert U.stamp_ns(SimpleNamespace(sec=1_700_000_000, nanosec=1)) == 1_700_000_000_000_000_001
