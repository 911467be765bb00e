"""Simulator configuration: the YAML schema of config/sim_table1.yaml, validated into frozen dataclasses.

Load with `load_sim_config(path_or_dict, overrides=None)`. Every key missing from the input takes the
value of config/sim_table1.yaml (`DEFAULTS`), except the turntable: a missing `turntable` section (or one
without `profile`/`sequence`) means a static table. Invalid values raise `ConfigError` whose message
starts with the dotted key, e.g. `time.rate_hz must be in [1, 2000], got 5000`. Unknown keys inside the
known sections are errors (typos); unknown top-level sections are kept, unvalidated, in
`SimConfig.extra` (for ROS-side settings).

Modified copies: `cfg.replace(**{"time.rate_hz": 200.0, "imu.noise": False}, seed=3)` takes dotted
keys (or section names with a dict, merged into the section) and re-validates the result.
`dataclasses.replace` on the nested dataclasses also works but skips validation. Rules when merging:
giving `turntable.profile` or `turntable.sequence` replaces the previous profile (the acceleration
is kept); giving Euler angles to a quaternion attitude (or a quaternion to an Euler attitude)
replaces the other form.

Schema (units in the key names):
  site: {latitude_deg, longitude_deg, height_m}
  attitude: {pitch_deg, roll_deg, heading_deg} | {q_bn_xyzw: [x, y, z, w]}
  gravity: {model: paper_eq2 | somigliana, anomaly_mgal}
  dov: {eta_arcsec, xi_arcsec}
  time: {rate_hz (1..2000), duration_s, start_time_s}
  turntable: {accel_deg_s2, sequence: [{rest_s: T} | {move_deg: A, duration_s: T}, ...]}
           | {accel_deg_s2, profile: static}
           | {accel_deg_s2, profile: continuous, start_s, duration_s, angle_deg}
           | {accel_deg_s2, profile: dual_position, rest_s, move_s, final_rest_s, angle_deg}
           | {accel_deg_s2, profile: sequence, sequence: [...]}
  imu: {gyro_drift_dph, gyro_arw_dpsh, accel_bias_ug, accel_vrw_ug_rthz, gyro_scale_ppm, accel_scale_ppm
        (3 each, or a scalar for all axes), gyro_misalignment_arcsec, accel_misalignment_arcsec
        (6: [xy, xz, yx, yz, zx, zy]), accel_lever_arm_m (3x3, row i = position of accel axis i in p),
        encoder_noise_arcsec, noise (bool), gyro_bias_instability_dph, accel_bias_instability_ug (3 each),
        gyro_bias_corr_time_s, accel_bias_corr_time_s, mounting_misalignment_arcsec (3),
        encoder_resolution_arcsec, encoder_time_offset_ms}  (imu_sim_ros.config_imu; new ones default 0)
  motion: {sway, random_sway, angular_vibration, linear_vibration, translation, bumps, lever_arm_m}
        base motion about the `attitude` (its centre), all off when absent (imu_sim_ros.config_motion;
        model in imu_sim_ros.motion; config/sim_sway.yaml, sim_boat.yaml, sim_vibration.yaml,
        sim_bump.yaml are examples)
  seed: int >= 0

Ranges checked: latitude [-90, 90], longitude [-180, 360], height [-12000, 100000] m, pitch
(-90, 90), roll [-180, 180], heading [-360, 720] (reported in [0, 360)), quaternion normalised (norm
must be in (0.5, 2)), anomaly within +-10000 mGal, eta/xi within +-3600 arcsec, rate [1, 2000] Hz,
duration > 0 with at least one sample, start_time_s in [0, 9.2e9], accel_deg_s2 > 0, every move
feasible (T^2 >= 4|A|/a), noise densities, encoder noise and rests >= 0, move durations > 0.
A sequence longer than time.duration_s is simply cut by the end of the run.
"""

from __future__ import annotations

import copy
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from .attitude import dcm_from_quat, euler_deg_from_dcm
from .config_imu import IMU_DEFAULTS, ImuConfig, imu_to_dict, parse_imu
from .config_motion import MOTION_DEFAULTS, MotionConfig, motion_to_dict, parse_motion
from .config_turntable import TurntableConfig, parse_turntable
from .config_values import (
    ConfigError,
    _check_keys,
    _fmt,
    _get_float,
    _number,
    _section,
)
from .earth import GRAVITY_MODELS

__all__ = ["ConfigError", "ImuConfig", "MotionConfig", "SimConfig", "load_sim_config", "DEFAULTS"]


DEFAULTS: dict[str, Any] = {
    "site": {"latitude_deg": 34.03, "longitude_deg": 108.76444444444444, "height_m": 0.0},
    "attitude": {"pitch_deg": 10.0, "roll_deg": 0.0, "heading_deg": 30.0},
    "gravity": {"model": "paper_eq2", "anomaly_mgal": 0.0},
    "dov": {"eta_arcsec": 5.0, "xi_arcsec": 18.0},
    "time": {"rate_hz": 100.0, "duration_s": 360.0, "start_time_s": 1700000000.0},
    "turntable": {"accel_deg_s2": 12.0, "profile": "static"},
    "imu": IMU_DEFAULTS,
    "motion": MOTION_DEFAULTS,
    "seed": 1,
}

RATE_HZ_RANGE: tuple[float, float] = (1.0, 2000.0)
EULER_KEYS: tuple[str, ...] = ("pitch_deg", "roll_deg", "heading_deg")


# ----------------------------------------------------------------------------------------------
# dataclasses


@dataclass(frozen=True)
class SiteConfig:
    """Geodetic site (WGS-84): latitude, longitude (deg), ellipsoidal height (m)."""

    latitude_deg: float
    longitude_deg: float
    height_m: float


@dataclass(frozen=True)
class AttitudeConfig:
    """Base attitude b -> n: Euler angles (deg, C_b^n = Rz(-heading) Rx(pitch) Ry(roll)) or a quaternion.

    When `q_bn_xyzw` is set it is authoritative and the Euler fields hold the angles derived from it.
    """

    pitch_deg: float
    roll_deg: float
    heading_deg: float
    q_bn_xyzw: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class GravityConfig:
    """Normal gravity model (`paper_eq2` | `somigliana`) and gravity anomaly (mGal, paper eq. 3)."""

    model: str
    anomaly_mgal: float


@dataclass(frozen=True)
class DovConfig:
    """Deflection of the vertical, geodetic sign (arcsec): eta east-west, xi north-south."""

    eta_arcsec: float
    xi_arcsec: float


@dataclass(frozen=True)
class TimeConfig:
    """Sampling: rate (Hz), duration (s), epoch of sample 0 (s)."""

    rate_hz: float
    duration_s: float
    start_time_s: float

    @property
    def n_samples(self) -> int:
        """round(duration_s * rate_hz): samples k = 0 .. n-1 cover [0, duration_s)."""
        return int(round(self.duration_s * self.rate_hz))

    @property
    def start_ns(self) -> int:
        """Epoch of sample 0 in integer ns (integer seconds kept exact)."""
        sec = math.floor(self.start_time_s)
        return int(sec) * 1_000_000_000 + int(round((self.start_time_s - sec) * 1e9))


@dataclass(frozen=True)
class SimConfig:
    """The whole simulator configuration (validated). See the module docstring."""

    site: SiteConfig
    attitude: AttitudeConfig
    gravity: GravityConfig
    dov: DovConfig
    time: TimeConfig
    turntable: TurntableConfig
    imu: ImuConfig
    seed: int
    motion: MotionConfig = MotionConfig()
    extra: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SimConfig:
        """Validate a YAML-schema dict (missing keys from DEFAULTS)."""
        return _parse(data)

    def to_dict(self) -> dict[str, Any]:
        """The canonical YAML-schema dict (turntable as an explicit sequence); from_dict round-trips."""
        return _to_dict(self)

    def replace(self, **changes: Any) -> SimConfig:
        """A validated modified copy: `cfg.replace(**{"dov.eta_arcsec": 1.0}, imu={"noise": False})`."""
        return _parse(merge_overrides(self.to_dict(), changes))


# ----------------------------------------------------------------------------------------------
# public loading


def load_sim_config(
    source: str | os.PathLike[str] | Mapping[str, Any], overrides: Mapping[str, Any] | None = None
) -> SimConfig:
    """Load a SimConfig from a YAML file path or a dict, then apply `overrides` (dotted keys allowed)."""
    if isinstance(source, Mapping):
        data: Mapping[str, Any] = source
    else:
        data = _read_yaml(os.fspath(source))
    if overrides:
        data = merge_overrides(data, overrides)
    return _parse(data)


def _read_yaml(path: str) -> Mapping[str, Any]:
    import yaml

    try:
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: invalid YAML ({exc})") from None
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


def merge_overrides(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Deep copy of `base` with `overrides` merged in (keys may be dotted: `"time.rate_hz"`)."""
    out: dict[str, Any] = copy.deepcopy(dict(base))
    for key, value in overrides.items():
        path = str(key).split(".")
        nested: Any = copy.deepcopy(value)
        for part in reversed(path[1:]):
            nested = {part: nested}
        _merge_section(out, path[0], nested)
    return out


def _merge_section(out: dict[str, Any], name: str, value: Any) -> None:
    old = out.get(name)
    if not (isinstance(old, Mapping) and isinstance(value, Mapping)):
        out[name] = value
        return
    old = dict(old)
    if name == "turntable" and ("profile" in value or "sequence" in value):
        old = {k: v for k, v in old.items() if k == "accel_deg_s2"}
    if name == "attitude":
        if "q_bn_xyzw" in value:
            old = {k: v for k, v in old.items() if k not in EULER_KEYS}
        elif any(k in value for k in EULER_KEYS) and old.get("q_bn_xyzw") is not None:
            try:
                p, r, h = euler_deg_from_dcm(dcm_from_quat(old["q_bn_xyzw"]))
                old = {"pitch_deg": p, "roll_deg": r, "heading_deg": h}
            except Exception:  # invalid old quaternion: let the parser report the new value
                old = {}
    out[name] = _deep_merge(old, value)


def _deep_merge(old: Mapping[str, Any], new: Mapping[str, Any]) -> dict[str, Any]:
    res = dict(old)
    for k, v in new.items():
        if isinstance(v, Mapping) and isinstance(res.get(k), Mapping):
            res[k] = _deep_merge(res[k], v)
        else:
            res[k] = v
    return res


# ----------------------------------------------------------------------------------------------
# sections


def _parse_site(data: Mapping[str, Any]) -> SiteConfig:
    sec, d = _section(data, "site"), DEFAULTS["site"]
    _check_keys(sec, tuple(d), "site")
    return SiteConfig(
        latitude_deg=_get_float(sec, "latitude_deg", "site", d["latitude_deg"], -90.0, 90.0),
        longitude_deg=_get_float(sec, "longitude_deg", "site", d["longitude_deg"], -180.0, 360.0),
        height_m=_get_float(sec, "height_m", "site", d["height_m"], -12000.0, 100000.0),
    )


def _parse_attitude(data: Mapping[str, Any]) -> AttitudeConfig:
    sec, d = _section(data, "attitude"), DEFAULTS["attitude"]
    _check_keys(sec, (*EULER_KEYS, "q_bn_xyzw"), "attitude")
    q_raw = sec.get("q_bn_xyzw")
    if q_raw is not None:
        given = [k for k in EULER_KEYS if k in sec]
        if given:
            raise ConfigError(
                f"attitude.q_bn_xyzw: give either a quaternion or Euler angles, not both ({given})"
            )
        if isinstance(q_raw, (str, bytes)) or not isinstance(q_raw, Sequence) or len(q_raw) != 4:
            raise ConfigError(
                f"attitude.q_bn_xyzw must be a list of 4 numbers [x, y, z, w], got {_fmt(q_raw)}"
            )
        q = [_number(v, f"attitude.q_bn_xyzw[{i}]") for i, v in enumerate(q_raw)]
        norm = math.sqrt(sum(v * v for v in q))
        if not 0.5 < norm < 2.0:
            raise ConfigError(f"attitude.q_bn_xyzw must be a unit quaternion, got norm {norm:g}")
        qn = [v / norm for v in q]
        if qn[3] < 0:
            qn = [-v for v in qn]
        p, r, h = euler_deg_from_dcm(dcm_from_quat(qn))
        return AttitudeConfig(p, r, h, (qn[0], qn[1], qn[2], qn[3]))
    return AttitudeConfig(
        pitch_deg=_get_float(sec, "pitch_deg", "attitude", d["pitch_deg"], -89.999, 89.999),
        roll_deg=_get_float(sec, "roll_deg", "attitude", d["roll_deg"], -180.0, 180.0),
        heading_deg=_get_float(sec, "heading_deg", "attitude", d["heading_deg"], -360.0, 720.0),
    )


def _parse_gravity(data: Mapping[str, Any]) -> GravityConfig:
    sec, d = _section(data, "gravity"), DEFAULTS["gravity"]
    _check_keys(sec, tuple(d), "gravity")
    model = sec.get("model", d["model"])
    if model not in GRAVITY_MODELS:
        raise ConfigError(f"gravity.model must be one of {', '.join(GRAVITY_MODELS)}, got {_fmt(model)}")
    anomaly = _get_float(sec, "anomaly_mgal", "gravity", d["anomaly_mgal"], -10000.0, 10000.0)
    return GravityConfig(model=str(model), anomaly_mgal=anomaly)


def _parse_dov(data: Mapping[str, Any]) -> DovConfig:
    sec, d = _section(data, "dov"), DEFAULTS["dov"]
    _check_keys(sec, tuple(d), "dov")
    return DovConfig(
        eta_arcsec=_get_float(sec, "eta_arcsec", "dov", d["eta_arcsec"], -3600.0, 3600.0),
        xi_arcsec=_get_float(sec, "xi_arcsec", "dov", d["xi_arcsec"], -3600.0, 3600.0),
    )


def _parse_time(data: Mapping[str, Any]) -> TimeConfig:
    sec, d = _section(data, "time"), DEFAULTS["time"]
    _check_keys(sec, tuple(d), "time")
    rate = _get_float(sec, "rate_hz", "time", d["rate_hz"], *RATE_HZ_RANGE)
    dur = _get_float(sec, "duration_s", "time", d["duration_s"], 0.0, 1e7, lo_open=True)
    start = _get_float(sec, "start_time_s", "time", d["start_time_s"], 0.0, 9.2e9)
    cfg = TimeConfig(rate_hz=rate, duration_s=dur, start_time_s=start)
    if cfg.n_samples < 1:
        raise ConfigError(f"time.duration_s must give at least one sample at {rate:g} Hz, got {dur:g}")
    return cfg


def _parse_seed(data: Mapping[str, Any]) -> int:
    seed = data.get("seed", DEFAULTS["seed"])
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed must be an integer >= 0, got {_fmt(seed)}")
    return seed


def _parse(data: Mapping[str, Any]) -> SimConfig:
    if not isinstance(data, Mapping):
        raise ConfigError(f"config must be a mapping, got {type(data).__name__}")
    known = ("site", "attitude", "gravity", "dov", "time", "turntable", "imu", "motion", "seed")
    return SimConfig(
        site=_parse_site(data),
        attitude=_parse_attitude(data),
        gravity=_parse_gravity(data),
        dov=_parse_dov(data),
        time=_parse_time(data),
        turntable=parse_turntable(data, DEFAULTS["turntable"]["accel_deg_s2"]),
        imu=parse_imu(data),
        seed=_parse_seed(data),
        motion=parse_motion(data),
        extra={k: copy.deepcopy(v) for k, v in data.items() if k not in known},
    )


def _to_dict(cfg: SimConfig) -> dict[str, Any]:
    a = cfg.attitude
    att: dict[str, Any] = (
        {"q_bn_xyzw": list(a.q_bn_xyzw)}
        if a.q_bn_xyzw is not None
        else {"pitch_deg": a.pitch_deg, "roll_deg": a.roll_deg, "heading_deg": a.heading_deg}
    )
    out: dict[str, Any] = {
        "site": vars_dict(cfg.site),
        "attitude": att,
        "gravity": vars_dict(cfg.gravity),
        "dov": vars_dict(cfg.dov),
        "time": vars_dict(cfg.time),
        "turntable": {
            "accel_deg_s2": cfg.turntable.accel_deg_s2,
            "sequence": [s.to_dict() for s in cfg.turntable.sequence],
        },
        "imu": imu_to_dict(cfg.imu),
        "motion": motion_to_dict(cfg.motion),
        "seed": cfg.seed,
    }
    out.update(copy.deepcopy(dict(cfg.extra)))
    return out


def vars_dict(obj: Any) -> dict[str, Any]:
    """Fields of a config dataclass as a plain dict (shallow)."""
    return {k: getattr(obj, k) for k in obj.__dataclass_fields__}
