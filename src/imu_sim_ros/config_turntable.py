"""The ``turntable`` section of the simulator configuration: a profile (static, continuous,
dual position) or an explicit sequence of rests and moves, expanded into segments whose finite
acceleration the configured ``accel_deg_s2`` must allow (pitfall 4: real turntables ramp)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from . import turntable as tt
from .config_values import ConfigError, _check_keys, _fmt, _get_float, _in_range, _number, _section

__all__ = ["PROFILE_KEYS", "TurntableConfig", "parse_turntable"]

PROFILE_KEYS: dict[str, tuple[str, ...]] = {
    "static": (),
    "sequence": ("sequence",),
    "continuous": ("start_s", "duration_s", "angle_deg"),
    "dual_position": ("rest_s", "move_s", "final_rest_s", "angle_deg"),
}


@dataclass(frozen=True)
class TurntableConfig:
    """Turntable: acceleration of every move (deg/s^2) and the expanded segment sequence."""

    accel_deg_s2: float
    sequence: tuple[tt.Segment, ...] = ()


def _parse_segment(item: Any, key: str) -> tt.Segment:
    if not isinstance(item, Mapping):
        raise ConfigError(
            f"{key} must be a mapping {{rest_s: T}} or {{move_deg: A, duration_s: T}}, got {_fmt(item)}"
        )
    keys = set(item)
    if keys == {"rest_s"}:
        return tt.rest(_in_range(_number(item["rest_s"], f"{key}.rest_s"), f"{key}.rest_s", 0.0))
    if keys == {"move_deg", "duration_s"}:
        ang = _number(item["move_deg"], f"{key}.move_deg")
        dur = _in_range(
            _number(item["duration_s"], f"{key}.duration_s"), f"{key}.duration_s", 0.0, lo_open=True
        )
        return tt.move(ang, dur)
    raise ConfigError(
        f"{key} must be {{rest_s: T}} or {{move_deg: A, duration_s: T}}, got keys {sorted(keys)}"
    )


def _expand_profile(sec: Mapping[str, Any]) -> tuple[str, tuple[tt.Segment, ...]]:
    profile = sec.get("profile", "sequence" if "sequence" in sec else "static")
    if profile not in PROFILE_KEYS:
        raise ConfigError(f"turntable.profile must be one of {', '.join(PROFILE_KEYS)}, got {_fmt(profile)}")
    _check_keys(sec, ("accel_deg_s2", "profile", *PROFILE_KEYS[profile]), "turntable")
    if profile == "static":
        return profile, tt.static_sequence()
    if profile == "sequence":
        seq = sec.get("sequence")
        if isinstance(seq, (str, bytes)) or not isinstance(seq, Sequence):
            raise ConfigError(f"turntable.sequence must be a list of segments, got {_fmt(seq)}")
        return profile, tuple(_parse_segment(it, f"turntable.sequence[{i}]") for i, it in enumerate(seq))
    if profile == "continuous":
        start = _get_float(sec, "start_s", "turntable", 60.0, 0.0)
        dur = _get_float(sec, "duration_s", "turntable", 300.0, 0.0, lo_open=True)
        ang = _get_float(sec, "angle_deg", "turntable", 3600.0)
        return profile, tt.continuous_sequence(start, dur, ang)
    rest_s = _get_float(sec, "rest_s", "turntable", 140.0, 0.0)
    move_s = _get_float(sec, "move_s", "turntable", 10.0, 0.0, lo_open=True)
    final_s = _get_float(sec, "final_rest_s", "turntable", 30.0, 0.0)
    ang = _get_float(sec, "angle_deg", "turntable", 180.0)
    return profile, tt.dual_position_sequence(rest_s, move_s, final_s, ang)


def parse_turntable(data: Mapping[str, Any], default_accel_deg_s2: float) -> TurntableConfig:
    sec = _section(data, "turntable")
    accel = _get_float(sec, "accel_deg_s2", "turntable", default_accel_deg_s2, 0.0, lo_open=True)
    profile, seq = _expand_profile(sec)
    for i, seg in enumerate(seq):
        if seg.kind == "move" and seg.angle_deg != 0.0:
            need = tt.min_accel_deg_s2(seg.angle_deg, seg.duration_s)
            if accel < need * (1.0 - 1e-12):
                src = "" if profile == "sequence" else f" (from profile {profile})"
                raise ConfigError(
                    f"turntable.sequence[{i}]{src}: move of {seg.angle_deg:g} deg in {seg.duration_s:g} s "
                    f"needs T^2 >= 4|A|/a, i.e. turntable.accel_deg_s2 >= {need:g}, got {accel:g}"
                )
    return TurntableConfig(accel_deg_s2=accel, sequence=seq)
