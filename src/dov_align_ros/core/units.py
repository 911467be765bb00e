"""Units of the alignment and its tools, as SI factors (``value_si = value_unit * UNIT``), and stamps.

One place for every non-SI unit the project prints or reads (names carry the unit: ``_arcsec``,
``_dph``, ``_ug``, ``_ugal``). The simulator keeps its own copy (``imu_sim_ros.units``) on purpose:
its physics is written independently of the estimator, so a wrong factor cannot cancel out.

Stamps cross every seam as int64 nanoseconds (``sec * 1e9 + nanosec`` of ``builtin_interfaces/Time``).
"""

from __future__ import annotations

import math
from typing import Any

__all__ = [
    "ARCSEC", "DPH", "DPSH", "G_STANDARD", "MGAL", "NS_PER_S", "UG", "UGAL", "sec_nanosec", "stamp_ns",
]

ARCSEC = math.pi / 180.0 / 3600.0
"""One arcsecond in radians."""
DPH = math.pi / 180.0 / 3600.0
"""One degree per hour in rad/s."""
DPSH = math.pi / 180.0 / 60.0
"""One deg/sqrt(h) (angle random walk) in rad/sqrt(s)."""
G_STANDARD = 9.80665
"""Standard gravity, m/s^2: the g of micro-g units."""
UG = 1e-6 * G_STANDARD
"""One micro-g in m/s^2."""
MGAL = 1e-5
"""One milligal in m/s^2."""
UGAL = 1e-8
"""One microgal in m/s^2."""
NS_PER_S = 1_000_000_000
"""Nanoseconds per second (stamps are int ns)."""


def stamp_ns(stamp: Any) -> int:
    """int ns of a ``builtin_interfaces/Time`` (rclpy or rosbags: anything with ``sec`` and ``nanosec``)."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def sec_nanosec(ns: int) -> tuple[int, int]:
    """``(sec, nanosec)`` of an int ns stamp (floor division: ``nanosec`` in [0, 1e9) for negatives too)."""
    return divmod(int(ns), NS_PER_S)
