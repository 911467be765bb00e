"""The ``motion`` section of the simulator configuration: base motion in config units (all off by default).

Schema (every list may be empty or absent; ``phase_deg`` defaults to 0):
  motion:
    sway:               [{axis: pitch | roll | yaw, amplitude_deg, period_s, phase_deg}, ...]
    random_sway:        {sigma_deg: [pitch, roll, yaw], period_band_s: [lo, hi], components, seed}
    angular_vibration:  [{axis: pitch | roll | yaw, amplitude_arcsec, frequency_hz, phase_deg}, ...]
    linear_vibration:   [{axis: x | y | z, amplitude_g, frequency_hz, phase_deg}, ...]
    translation:        [{axis: east | north | up, amplitude_m, period_s, phase_deg}, ...]
    bumps:              [{time_s, duration_s, rotation_arcsec: [x, y, z]}, ...]
    lever_arm_m:        [x, y, z]

Angles are the project's Euler angles about the configured (centre) attitude, `yaw` increasing the
heading; `amplitude_g` is an acceleration amplitude in standard g (9.80665 m/s^2) along a base axis;
`random_sway.seed` null takes the run's seed. A term whose amplitude is 0 is kept (the dict round-trips)
but moves nothing. See imu_sim_ros.motion for the model.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

from .config_values import ConfigError, _check_keys, _fmt, _get_float, _get_vec, _in_range, _number, _section

__all__ = ["MOTION_DEFAULTS", "MotionConfig", "parse_motion", "motion_to_dict"]

EULER_AXES: tuple[str, ...] = ("pitch", "roll", "yaw")
BASE_AXES: tuple[str, ...] = ("x", "y", "z")
ENU_AXES: tuple[str, ...] = ("east", "north", "up")

RANDOM_SWAY_DEFAULTS: dict[str, Any] = {
    "sigma_deg": [0.0, 0.0, 0.0],
    "period_band_s": [5.0, 30.0],
    "components": 64,
    "seed": None,
}
MOTION_DEFAULTS: dict[str, Any] = {
    "sway": [],
    "random_sway": RANDOM_SWAY_DEFAULTS,
    "angular_vibration": [],
    "linear_vibration": [],
    "translation": [],
    "bumps": [],
    "lever_arm_m": [0.0, 0.0, 0.0],
}


@dataclass(frozen=True)
class SwayTerm:
    """One sinusoidal Euler angle of the base: amplitude_deg sin(2 pi t / period_s + phase)."""

    axis: str
    amplitude_deg: float
    period_s: float
    phase_deg: float = 0.0


@dataclass(frozen=True)
class AngularVibrationTerm:
    """One fast sinusoidal Euler angle: amplitude_arcsec sin(2 pi frequency_hz t + phase)."""

    axis: str
    amplitude_arcsec: float
    frequency_hz: float
    phase_deg: float = 0.0


@dataclass(frozen=True)
class LinearVibrationTerm:
    """Translational vibration along a base axis: acceleration amplitude_g g sin(2 pi f t + phase)."""

    axis: str
    amplitude_g: float
    frequency_hz: float
    phase_deg: float = 0.0


@dataclass(frozen=True)
class TranslationTerm:
    """Displacement of the pivot along an ENU axis: amplitude_m sin(2 pi t / period_s + phase)."""

    axis: str
    amplitude_m: float
    period_s: float
    phase_deg: float = 0.0


@dataclass(frozen=True)
class BumpConfig:
    """A lasting base rotation (rotation vector in b, arcsec) that ramps in over duration_s from time_s."""

    time_s: float
    duration_s: float
    rotation_arcsec: tuple[float, float, float]


@dataclass(frozen=True)
class RandomSwayConfig:
    """Band-limited random sway: per Euler angle a sum of `components` sinusoids of long-run RMS sigma."""

    sigma_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    period_band_s: tuple[float, float] = (5.0, 30.0)
    components: int = 64
    seed: int | None = None


@dataclass(frozen=True)
class MotionConfig:
    """The base motion (see the module docstring); the default moves nothing."""

    sway: tuple[SwayTerm, ...] = ()
    random_sway: RandomSwayConfig = RandomSwayConfig()
    angular_vibration: tuple[AngularVibrationTerm, ...] = ()
    linear_vibration: tuple[LinearVibrationTerm, ...] = ()
    translation: tuple[TranslationTerm, ...] = ()
    bumps: tuple[BumpConfig, ...] = ()
    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def active(self) -> bool:
        """True when anything moves (a lever arm alone moves nothing)."""
        return (
            any(t.amplitude_deg != 0.0 for t in self.sway)
            or any(s != 0.0 for s in self.random_sway.sigma_deg)
            or any(t.amplitude_arcsec != 0.0 for t in self.angular_vibration)
            or any(t.amplitude_g != 0.0 for t in self.linear_vibration)
            or any(t.amplitude_m != 0.0 for t in self.translation)
            or any(any(v != 0.0 for v in b.rotation_arcsec) for b in self.bumps)
        )


# (class, allowed axes, amplitude key and its range, time key and its range)
_TERMS: dict[str, tuple[type, tuple[str, ...], str, float, str, float]] = {
    "sway": (SwayTerm, EULER_AXES, "amplitude_deg", 90.0, "period_s", 1e7),
    "angular_vibration": (AngularVibrationTerm, EULER_AXES, "amplitude_arcsec", 36000.0, "frequency_hz", 1e5),
    "linear_vibration": (LinearVibrationTerm, BASE_AXES, "amplitude_g", 100.0, "frequency_hz", 1e5),
    "translation": (TranslationTerm, ENU_AXES, "amplitude_m", 1e5, "period_s", 1e7),
}


def _items(sec: Mapping[str, Any], name: str) -> list[tuple[str, Mapping[str, Any]]]:
    raw = sec.get(name)
    key = f"motion.{name}"
    if raw is None:
        return []
    if isinstance(raw, (str, bytes, Mapping)) or not isinstance(raw, Sequence):
        raise ConfigError(f"{key} must be a list of mappings, got {_fmt(raw)}")
    out = []
    for i, item in enumerate(raw):
        if not isinstance(item, Mapping):
            raise ConfigError(f"{key}[{i}] must be a mapping, got {_fmt(item)}")
        out.append((f"{key}[{i}]", item))
    return out


def _required(item: Mapping[str, Any], name: str, key: str) -> Any:
    if name not in item:
        raise ConfigError(f"{key}.{name} is required")
    return item[name]


def _parse_terms(sec: Mapping[str, Any], name: str) -> tuple[Any, ...]:
    cls, axes, amp_key, amp_hi, time_key, time_hi = _TERMS[name]
    out = []
    for key, item in _items(sec, name):
        _check_keys(item, [f.name for f in fields(cls)], key)
        axis = _required(item, "axis", key)
        if axis not in axes:
            raise ConfigError(f"{key}.axis must be one of {', '.join(axes)}, got {_fmt(axis)}")
        amp = _in_range(_number(_required(item, amp_key, key), f"{key}.{amp_key}"), f"{key}.{amp_key}",
                        0.0, amp_hi)
        per = _in_range(_number(_required(item, time_key, key), f"{key}.{time_key}"), f"{key}.{time_key}",
                        0.0, time_hi, lo_open=True)
        phase = _get_float(item, "phase_deg", key, 0.0, -36000.0, 36000.0)
        out.append(cls(str(axis), amp, per, phase))
    return tuple(out)


def _parse_bumps(sec: Mapping[str, Any]) -> tuple[BumpConfig, ...]:
    out = []
    for key, item in _items(sec, "bumps"):
        _check_keys(item, ("time_s", "duration_s", "rotation_arcsec"), key)
        t0 = _in_range(_number(_required(item, "time_s", key), f"{key}.time_s"), f"{key}.time_s",
                       0.0, 1e7, lo_open=True)
        dur = _in_range(_number(_required(item, "duration_s", key), f"{key}.duration_s"), f"{key}.duration_s",
                        0.0, 1e5, lo_open=True)
        _required(item, "rotation_arcsec", key)
        rho = _get_vec(item, "rotation_arcsec", key, 3, None)
        norm = sum(v * v for v in rho) ** 0.5
        if norm > 648000.0:
            raise ConfigError(f"{key}.rotation_arcsec must have a norm <= 648000 (180 deg), got {norm:g}")
        out.append(BumpConfig(t0, dur, (rho[0], rho[1], rho[2])))
    return tuple(out)


def _parse_random_sway(sec: Mapping[str, Any]) -> RandomSwayConfig:
    prefix, d = "motion.random_sway", RANDOM_SWAY_DEFAULTS
    rs = sec.get("random_sway")
    if rs is None:
        rs = {}
    if not isinstance(rs, Mapping):
        raise ConfigError(f"{prefix} must be a mapping, got {_fmt(rs)}")
    _check_keys(rs, tuple(d), prefix)
    sigma = _get_vec(rs, "sigma_deg", prefix, 3, d["sigma_deg"], nonneg=True)
    for i, v in enumerate(sigma):
        _in_range(v, f"{prefix}.sigma_deg[{i}]", 0.0, 30.0)
    band = _get_vec(rs, "period_band_s", prefix, 2, d["period_band_s"])
    _in_range(band[0], f"{prefix}.period_band_s[0]", 0.0, 1e7, lo_open=True)
    _in_range(band[1], f"{prefix}.period_band_s[1]", band[0], 1e7)
    comps = rs.get("components", d["components"])
    if isinstance(comps, bool) or not isinstance(comps, int) or not 1 <= comps <= 10000:
        raise ConfigError(f"{prefix}.components must be an integer in [1, 10000], got {_fmt(comps)}")
    seed = rs.get("seed", d["seed"])
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise ConfigError(f"{prefix}.seed must be null or an integer >= 0, got {_fmt(seed)}")
    return RandomSwayConfig((sigma[0], sigma[1], sigma[2]), (band[0], band[1]), comps, seed)


def parse_motion(data: Mapping[str, Any]) -> MotionConfig:
    """The validated ``motion`` section (absent: no motion)."""
    sec = _section(data, "motion")
    _check_keys(sec, tuple(MOTION_DEFAULTS), "motion")
    arm = _get_vec(sec, "lever_arm_m", "motion", 3, MOTION_DEFAULTS["lever_arm_m"])
    for i, v in enumerate(arm):
        _in_range(v, f"motion.lever_arm_m[{i}]", -1000.0, 1000.0)
    return MotionConfig(
        sway=_parse_terms(sec, "sway"),
        random_sway=_parse_random_sway(sec),
        angular_vibration=_parse_terms(sec, "angular_vibration"),
        linear_vibration=_parse_terms(sec, "linear_vibration"),
        translation=_parse_terms(sec, "translation"),
        bumps=_parse_bumps(sec),
        lever_arm_m=(arm[0], arm[1], arm[2]),
    )


def _plain(obj: Any) -> dict[str, Any]:
    return {f.name: (list(v) if isinstance(v := getattr(obj, f.name), tuple) else v) for f in fields(obj)}


def motion_to_dict(m: MotionConfig) -> dict[str, Any]:
    """The YAML-schema dict of the section (lists for vectors); parse_motion round-trips it."""
    return {
        "sway": [_plain(t) for t in m.sway],
        "random_sway": _plain(m.random_sway),
        "angular_vibration": [_plain(t) for t in m.angular_vibration],
        "linear_vibration": [_plain(t) for t in m.linear_vibration],
        "translation": [_plain(t) for t in m.translation],
        "bumps": [_plain(b) for b in m.bumps],
        "lever_arm_m": list(m.lever_arm_m),
    }
