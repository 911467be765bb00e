"""Closed-form turntable angle profile: rests and trapezoidal-rate moves.

The table angle theta (rad) is positive counter-clockwise about +z, `C_p^b = Rz(theta)`, theta = 0 at
t = 0 (p == b). A profile is a sequence of segments starting at t = 0:

- `rest(T)`: theta constant for T seconds;
- `move(A, T)`: turn by the signed angle A in exactly T seconds with a trapezoidal rate: accelerate at
  the profile-wide `a`, cruise at `w = (T - sqrt(T^2 - 4|A|/a)) a / 2`, decelerate at `a`
  (needs `T^2 >= 4|A|/a`; equality is a triangle profile).

Before t = 0 and after the last segment the table rests. theta, theta_dot and theta_ddot are exact
piecewise polynomials, evaluated vectorised (no numerical integration); theta_dot is continuous and
|theta_ddot| <= a.

Shortcut profiles (paper Sec. 6.1 and 6.4) expand to sequences: `static_sequence`,
`continuous_sequence`, `dual_position_sequence`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .units import DEG


@dataclass(frozen=True)
class Segment:
    """One turntable segment; `kind` is `rest` or `move` (angle_deg signed, 0 for a rest)."""

    kind: str
    duration_s: float
    angle_deg: float = 0.0

    def to_dict(self) -> dict[str, float]:
        """The YAML form: `{rest_s: T}` or `{move_deg: A, duration_s: T}`."""
        if self.kind == "rest":
            return {"rest_s": self.duration_s}
        return {"move_deg": self.angle_deg, "duration_s": self.duration_s}


def rest(duration_s: float) -> Segment:
    """A rest segment of `duration_s` seconds."""
    return Segment("rest", float(duration_s))


def move(angle_deg: float, duration_s: float) -> Segment:
    """A move by the signed `angle_deg` in exactly `duration_s` seconds."""
    return Segment("move", float(duration_s), float(angle_deg))


def min_accel_deg_s2(angle_deg: float, duration_s: float) -> float:
    """Smallest acceleration (deg/s^2) that turns |A| in T: 4|A| / T^2 (triangle profile)."""
    return 4.0 * abs(angle_deg) / duration_s**2


def cruise_rate(angle_abs: float, duration_s: float, accel: float) -> float:
    """Cruise rate w = (T - sqrt(T^2 - 4|A|/a)) a / 2 of a trapezoidal move (any consistent units).

    Raises ValueError when T^2 < 4|A|/a (the move cannot be done at this acceleration).
    """
    if angle_abs == 0.0:
        return 0.0
    disc = duration_s**2 - 4.0 * angle_abs / accel
    if disc < 0.0:
        # Allow the triangle limit within rounding.
        if disc > -1e-12 * duration_s**2:
            disc = 0.0
        else:
            raise ValueError(
                f"move of {angle_abs:g} in {duration_s:g} s needs T^2 >= 4|A|/a "
                f"(a >= {4 * angle_abs / duration_s**2:g})"
            )
    return (duration_s - math.sqrt(disc)) * accel / 2.0


def static_sequence() -> tuple[Segment, ...]:
    """No motion: an empty sequence (the table rests at theta = 0)."""
    return ()


def continuous_sequence(
    start_s: float = 60.0, duration_s: float = 300.0, angle_deg: float = 3600.0
) -> tuple[Segment, ...]:
    """Paper Sec. 6.1 continuous rotation: rest `start_s`, then turn `angle_deg` in `duration_s`."""
    segs = [rest(start_s)] if start_s > 0 else []
    return tuple(segs + [move(angle_deg, duration_s)])


def dual_position_sequence(
    rest_s: float = 140.0, move_s: float = 10.0, final_rest_s: float = 30.0, angle_deg: float = 180.0
) -> tuple[Segment, ...]:
    """Paper Sec. 6.4 dual-position sequence: 140 s, +180 deg in 10 s, 140 s, -180 deg in 10 s, 30 s."""
    return (
        rest(rest_s),
        move(angle_deg, move_s),
        rest(rest_s),
        move(-angle_deg, move_s),
        rest(final_rest_s),
    )


@dataclass(frozen=True)
class TurntableState:
    """theta (rad), theta_dot (rad/s), theta_ddot (rad/s^2) at the requested times."""

    theta: np.ndarray
    theta_dot: np.ndarray
    theta_ddot: np.ndarray


class TurntableProfile:
    """Exact theta(t) of a segment sequence with the acceleration `accel_deg_s2` for every move."""

    def __init__(self, segments: Sequence[Segment], accel_deg_s2: float) -> None:
        if not accel_deg_s2 > 0.0:
            raise ValueError(f"accel_deg_s2 must be > 0, got {accel_deg_s2}")
        self.segments: tuple[Segment, ...] = tuple(segments)
        self.accel_rad_s2: float = accel_deg_s2 * DEG
        n = len(self.segments) + 1  # + final rest of infinite length
        self._t0 = np.zeros(n)
        self._dur = np.full(n, np.inf)
        self._theta0 = np.zeros(n)
        self._sign = np.zeros(n)
        self._amp = np.zeros(n)  # |A| (rad)
        self._w = np.zeros(n)  # cruise rate (rad/s)
        self._ta = np.zeros(n)  # ramp time (s)
        self._a = np.zeros(n)  # accel (rad/s^2), 0 for rests
        t, angle_deg = 0.0, 0.0
        for i, seg in enumerate(self.segments):
            self._t0[i], self._dur[i], self._theta0[i] = t, seg.duration_s, angle_deg * DEG
            if seg.kind == "move" and seg.angle_deg != 0.0:
                amp = abs(seg.angle_deg) * DEG
                try:
                    w = cruise_rate(amp, seg.duration_s, self.accel_rad_s2)
                except ValueError as exc:
                    raise ValueError(f"segment[{i}]: {exc}") from None
                self._sign[i], self._amp[i], self._w[i] = math.copysign(1.0, seg.angle_deg), amp, w
                self._ta[i] = min(w / self.accel_rad_s2, seg.duration_s / 2.0)
                self._a[i] = self.accel_rad_s2
            t += seg.duration_s
            angle_deg += seg.angle_deg
        self._t0[-1], self._theta0[-1] = t, angle_deg * DEG
        self.end_s: float = t
        self.final_theta_rad: float = angle_deg * DEG

    def rest_angles_rad(self) -> list[tuple[float, float, float]]:
        """(start_s, end_s, theta_rad) of every rest, including the final rest (end_s = inf)."""
        out = []
        for i in range(len(self._t0)):
            if i == len(self.segments) or self._a[i] == 0.0:
                out.append((float(self._t0[i]), float(self._t0[i] + self._dur[i]), float(self._theta0[i])))
        return out

    def evaluate(self, t_s: np.ndarray | float) -> TurntableState:
        """theta, theta_dot, theta_ddot at times t_s (s since sample 0), closed form, vectorised."""
        t = np.asarray(t_s, dtype=float)
        i = np.clip(np.searchsorted(self._t0, t, side="right") - 1, 0, len(self._t0) - 1)
        tau = t - self._t0[i]
        dur, ta, w, a, amp = self._dur[i], self._ta[i], self._w[i], self._a[i], self._amp[i]
        acc_ph = tau < ta
        dec_ph = tau > dur - ta
        rem = dur - tau  # time left in the move (finite wherever dec_ph holds)
        ang = np.where(acc_ph, 0.5 * a * tau**2, 0.5 * a * ta**2 + w * (tau - ta))
        ang = np.where(dec_ph, amp - 0.5 * a * np.where(dec_ph, rem, 0.0) ** 2, ang)
        rate = np.where(acc_ph, a * tau, np.where(dec_ph, a * np.where(dec_ph, rem, 0.0), w))
        accel = np.where(acc_ph, a, np.where(dec_ph, -a, 0.0))
        s = self._sign[i]
        before = t < 0.0
        theta = np.where(before, 0.0, self._theta0[i] + s * ang)
        theta_dot = np.where(before, 0.0, s * rate)
        theta_ddot = np.where(before, 0.0, s * accel)
        return TurntableState(theta, theta_dot + 0.0, theta_ddot + 0.0)

    def theta(self, t_s: np.ndarray | float) -> np.ndarray:
        """theta (rad) at t_s."""
        return self.evaluate(t_s).theta

    def theta_dot(self, t_s: np.ndarray | float) -> np.ndarray:
        """theta_dot (rad/s) at t_s."""
        return self.evaluate(t_s).theta_dot

    def theta_ddot(self, t_s: np.ndarray | float) -> np.ndarray:
        """theta_ddot (rad/s^2) at t_s."""
        return self.evaluate(t_s).theta_ddot
