"""Unit conversions to SI used by the simulator (multiply a value in the named unit to get SI).

Config values keep their unit in the key name (`_deg`, `_arcsec`, `_dph`, `_ug`, ...); everything
inside the physics is SI (rad, rad/s, m/s^2, s).
"""

from __future__ import annotations

import math

DEG: float = math.pi / 180.0
"""degree -> rad"""
ARCSEC: float = DEG / 3600.0
"""arcsecond -> rad"""
DPH: float = DEG / 3600.0
"""deg/h -> rad/s"""
DPSH: float = DEG / 60.0
"""deg/sqrt(h) -> rad/sqrt(s) (= rad/s/sqrt(Hz)), angle random walk"""
G_STD: float = 9.80665
"""standard gravity (m/s^2), defines the micro-g"""
UG: float = 1e-6 * G_STD
"""micro-g -> m/s^2 (1 ug = 9.80665e-6 m/s^2); also ug/sqrt(Hz) -> m/s^2/sqrt(Hz)"""
MGAL: float = 1e-5
"""mGal -> m/s^2"""
PPM: float = 1e-6
"""parts per million -> unitless"""
NS_PER_S: int = 1_000_000_000
