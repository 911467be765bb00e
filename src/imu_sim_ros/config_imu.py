"""The `imu` section of the simulator configuration: sensor and encoder errors in config units.

Every error source defaults to zero (the paper's Table 1 model has none of the extra ones):
- `gyro_bias_instability_dph`, `accel_bias_instability_ug` (3 each): stationary 1-sigma of a
  first-order Gauss-Markov bias on top of the constant one, correlation times
  `gyro_bias_corr_time_s`, `accel_bias_corr_time_s`;
- `mounting_misalignment_arcsec` (3): small rotation vector of the IMU case against the turntable
  platform (x, y: tilt of the sensor block on the table; z: an encoder zero offset);
- `encoder_resolution_arcsec`: the encoder reports `round(theta / q) q` (0: exact);
- `encoder_time_offset_ms`: the encoder is stamped late by this much, i.e. the angle stamped `t`
  is the true angle at `t - offset` (negative: early).
See imu_sim_ros.sensors for the model.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from .config_values import ConfigError, _check_keys, _fmt, _get_float, _get_vec, _row3, _section

IMU_DEFAULTS: dict[str, Any] = {
    "gyro_drift_dph": [0.01, 0.01, 0.01],
    "gyro_arw_dpsh": [0.001, 0.001, 0.001],
    "accel_bias_ug": [100.0, 100.0, 0.0],
    "accel_vrw_ug_rthz": [10.0, 10.0, 10.0],
    "gyro_scale_ppm": [0.0, 0.0, 0.0],
    "accel_scale_ppm": [0.0, 0.0, 0.0],
    "gyro_misalignment_arcsec": [0.0] * 6,
    "accel_misalignment_arcsec": [0.0] * 6,
    "accel_lever_arm_m": [[0.0] * 3, [0.0] * 3, [0.0] * 3],
    "gyro_bias_instability_dph": [0.0, 0.0, 0.0],
    "gyro_bias_corr_time_s": 300.0,
    "accel_bias_instability_ug": [0.0, 0.0, 0.0],
    "accel_bias_corr_time_s": 300.0,
    "mounting_misalignment_arcsec": [0.0, 0.0, 0.0],
    "encoder_noise_arcsec": 0.0,
    "encoder_resolution_arcsec": 0.0,
    "encoder_time_offset_ms": 0.0,
    "noise": True,
}


@dataclass(frozen=True)
class ImuConfig:
    """Sensor errors in config units (see imu_sim_ros.sensors for the model)."""

    gyro_drift_dph: tuple[float, ...]
    gyro_arw_dpsh: tuple[float, ...]
    accel_bias_ug: tuple[float, ...]
    accel_vrw_ug_rthz: tuple[float, ...]
    gyro_scale_ppm: tuple[float, ...]
    accel_scale_ppm: tuple[float, ...]
    gyro_misalignment_arcsec: tuple[float, ...]
    accel_misalignment_arcsec: tuple[float, ...]
    accel_lever_arm_m: tuple[tuple[float, ...], ...]
    encoder_noise_arcsec: float
    noise: bool
    gyro_bias_instability_dph: tuple[float, ...] = (0.0, 0.0, 0.0)
    gyro_bias_corr_time_s: float = 300.0
    accel_bias_instability_ug: tuple[float, ...] = (0.0, 0.0, 0.0)
    accel_bias_corr_time_s: float = 300.0
    mounting_misalignment_arcsec: tuple[float, ...] = (0.0, 0.0, 0.0)
    encoder_resolution_arcsec: float = 0.0
    encoder_time_offset_ms: float = 0.0


def parse_imu(data: Mapping[str, Any]) -> ImuConfig:
    sec, d = _section(data, "imu"), IMU_DEFAULTS
    _check_keys(sec, tuple(d), "imu")
    arm_raw = sec.get("accel_lever_arm_m", d["accel_lever_arm_m"])
    if isinstance(arm_raw, (str, bytes)) or not isinstance(arm_raw, Sequence) or len(arm_raw) != 3:
        raise ConfigError(f"imu.accel_lever_arm_m must be 3 rows [x, y, z] (m), got {_fmt(arm_raw)}")
    arm = tuple(_row3(row, f"imu.accel_lever_arm_m[{i}]") for i, row in enumerate(arm_raw))
    noise = sec.get("noise", d["noise"])
    if not isinstance(noise, bool):
        raise ConfigError(f"imu.noise must be true or false, got {_fmt(noise)}")

    def vec(name: str, n: int, nonneg: bool = False) -> tuple[float, ...]:
        return _get_vec(sec, name, "imu", n, d[name], nonneg=nonneg)

    def num(name: str, lo: float | None = None, hi: float | None = None, lo_open: bool = False) -> float:
        return _get_float(sec, name, "imu", d[name], lo, hi, lo_open)

    return ImuConfig(
        gyro_drift_dph=vec("gyro_drift_dph", 3),
        gyro_arw_dpsh=vec("gyro_arw_dpsh", 3, nonneg=True),
        accel_bias_ug=vec("accel_bias_ug", 3),
        accel_vrw_ug_rthz=vec("accel_vrw_ug_rthz", 3, nonneg=True),
        gyro_scale_ppm=vec("gyro_scale_ppm", 3),
        accel_scale_ppm=vec("accel_scale_ppm", 3),
        gyro_misalignment_arcsec=vec("gyro_misalignment_arcsec", 6),
        accel_misalignment_arcsec=vec("accel_misalignment_arcsec", 6),
        accel_lever_arm_m=arm,
        encoder_noise_arcsec=num("encoder_noise_arcsec", 0.0),
        noise=noise,
        gyro_bias_instability_dph=vec("gyro_bias_instability_dph", 3, nonneg=True),
        gyro_bias_corr_time_s=num("gyro_bias_corr_time_s", 0.0, 1e9, lo_open=True),
        accel_bias_instability_ug=vec("accel_bias_instability_ug", 3, nonneg=True),
        accel_bias_corr_time_s=num("accel_bias_corr_time_s", 0.0, 1e9, lo_open=True),
        mounting_misalignment_arcsec=vec("mounting_misalignment_arcsec", 3),
        encoder_resolution_arcsec=num("encoder_resolution_arcsec", 0.0, 3600.0),
        encoder_time_offset_ms=num("encoder_time_offset_ms", -1000.0, 1000.0),
    )


def imu_to_dict(imu: ImuConfig) -> dict[str, Any]:
    """The YAML-schema dict of the section (lists for vectors)."""
    out: dict[str, Any] = {}
    for name in IMU_DEFAULTS:
        v = getattr(imu, name)
        if name == "accel_lever_arm_m":
            out[name] = [list(r) for r in v]
        else:
            out[name] = list(v) if isinstance(v, tuple) else v
    return out
