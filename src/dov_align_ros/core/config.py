"""Alignment configuration: one flat set of named parameters shared by the node, replay and experiments.

The names are the ROS parameter names of ``config/alignment.yaml`` (``/**: ros__parameters:``), so the
node declares exactly these, ``dov-align replay --params-file`` reads the same file, and every value
is checked in one place (:meth:`AlignmentConfig.validate`). Units are in the names where not SI.
Defaults are the paper's Table 1 sensors and Section 6.1 timeline.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from .errors import ConfigError

__all__ = [
    "DOV_ESTIMATORS", "GRAVITY_MODELS", "HEADING_ESTIMATORS", "PARAM_SPECS", "AlignmentConfig", "check_param",
    "ParamSpec",
]

GRAVITY_MODELS = ("paper_eq2", "somigliana")
DOV_ESTIMATORS = ("best", "kalman", "lsq")
HEADING_ESTIMATORS = ("best", "kalman")


@dataclass(frozen=True)
class ParamSpec:
    """What the node needs to declare a parameter: description and numeric range (None: unbounded)."""

    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None


@dataclass(frozen=True)
class AlignmentConfig:
    """Parameters of the alignment pipeline (paper Sections 3.2, 5 and 6.1)."""

    # Site (NaN: not set; the node then takes it from `fix`, replay from the bag's `fix`).
    latitude_deg: float = math.nan
    longitude_deg: float = math.nan
    height_m: float = 0.0
    gravity_model: str = "paper_eq2"
    # Timeline (paper 6.1): coarse 3 min, fine 5 min whose first 2 min reuse the end of the coarse data.
    wait_s: float = 0.0
    coarse_s: float = 180.0
    fine_s: float = 300.0  # inf (`auto` in a parameters file): until the end of data or the target
    reuse_s: float = 120.0
    kf_interval_s: float = 0.1
    target_dov_sigma_arcsec: float = 0.0  # > 0: stop once the primary DOV 1-sigma is this small
    # Gyro/encoder pair (core/encoder_calib.py): encoder time offset, z-gyro scale and drift.
    encoder_calibration: bool = True  # safe on real hardware; the paper's experiments switch it off
    lsq_turning_only: bool = False
    # Sensor model of the Kalman filter (eqs. 70-75); defaults = paper Table 1.
    gyro_drift_sigma_dph: float = 0.01
    gyro_arw_dpsh: float = 0.001
    accel_bias_sigma_ug: float = 100.0
    accel_bias_z_sigma_ug: float = 0.0
    accel_vrw_ug_rthz: float = 10.0
    # Accelerometer errors inseparable from the DOV on a tilted single-axis table: declared, they widen
    # both estimators' DOV 1-sigma (core.dov_lsq.systematic_dov_sigma).
    accel_scale_diff_sigma_ppm: float = 0.0
    accel_z_rotation_sigma_arcsec: float = 0.0
    phi_level_sigma_arcsec: float = 60.0
    phi_heading_sigma_arcsec: float = 1800.0
    velocity_sigma_mps: float = 0.01
    gravity_disturbance_sigma_ugal: float = 0.0
    zero_velocity_sigma_mps: float = 1.0e-4
    # DOV compensation: known DOV and gravity anomaly enter the alignment's gravity model.
    compensate_dov: bool = False
    eta_arcsec: float = 0.0
    xi_arcsec: float = 0.0
    dg_mgal: float = 0.0
    dov_estimator: str = "best"
    heading_estimator: str = "best"
    # Input checks.
    gyro_saturation_rps: float = 20.0
    accel_saturation_mps2: float = 160.0
    gap_factor: float = 1.5
    max_gap_s: float = 5.0
    turntable_timeout_s: float = 12.0

    # ----------------------------------------------------------------------------------------------
    @classmethod
    def from_params(cls, params: dict[str, Any]) -> AlignmentConfig:
        """Build from flat parameter names; unknown names and bad values raise ``ConfigError``."""
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(params) - set(known))
        if unknown:
            raise ConfigError(f"unknown alignment parameter(s): {', '.join(unknown)}")
        values: dict[str, Any] = {}
        for name, value in params.items():
            values[name] = _coerce(name, known[name].type, value)
        cfg = cls(**values)
        cfg.validate()
        return cfg

    def replace(self, **changes: Any) -> AlignmentConfig:
        """A validated copy with some parameters changed."""
        cfg = replace(self, **changes)
        cfg.validate()
        return cfg

    def to_params(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def has_site(self) -> bool:
        return math.isfinite(self.latitude_deg) and math.isfinite(self.longitude_deg)

    def validate(self) -> None:
        """Raise :class:`~.errors.ConfigError` naming the first parameter out of its range."""
        for name, spec in PARAM_SPECS.items():
            value = getattr(self, name)
            check_param(name, value, spec)
        if self.reuse_s > self.coarse_s:
            raise ConfigError(f"reuse_s ({self.reuse_s}) must not exceed coarse_s ({self.coarse_s})")


def check_param(name: str, value: Any, spec: ParamSpec) -> None:
    """Raise :class:`~.errors.ConfigError` with the parameter's name if ``value`` is outside ``spec``."""
    if spec.choices is not None:
        if value not in spec.choices:
            raise ConfigError(f"{name} must be one of {', '.join(spec.choices)}, got {value!r}")
        return
    if isinstance(value, bool):
        return
    if isinstance(value, (int, float)):
        if math.isnan(value):
            if name in _NAN_ALLOWED:
                return
            raise ConfigError(f"{name} must be a number, got NaN")
        if spec.low is not None and value < spec.low:
            raise ConfigError(f"{name} must be >= {spec.low}, got {value}")
        if spec.high is not None and value > spec.high:
            raise ConfigError(f"{name} must be <= {spec.high}, got {value}")


def _coerce(name: str, type_name: Any, value: Any) -> Any:
    t = str(type_name)
    try:
        if t == "bool":
            if isinstance(value, str):
                if value.lower() in ("true", "1", "yes"):
                    return True
                if value.lower() in ("false", "0", "no"):
                    return False
                raise ValueError
            return bool(value)
        if t == "float":
            if isinstance(value, bool):
                raise ValueError
            if name in _AUTO_ALLOWED and isinstance(value, str) and value.strip().lower() == "auto":
                return math.inf
            return float(value)
        if t == "str":
            return str(value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{name} must be of type {t}, got {value!r}") from exc
    return value


_NAN_ALLOWED = {"latitude_deg", "longitude_deg"}
_AUTO_ALLOWED = {"fine_s"}

PARAM_SPECS: dict[str, ParamSpec] = {
    "latitude_deg": ParamSpec("geodetic latitude of the site, deg (NaN: from the fix topic)", -89.0, 89.0),
    "longitude_deg": ParamSpec("longitude of the site, deg (NaN: from the fix topic)", -180.0, 360.0),
    "height_m": ParamSpec("ellipsoidal height of the site, m", -1000.0, 10000.0),
    "gravity_model": ParamSpec("normal gravity: paper_eq2 or somigliana", choices=GRAVITY_MODELS),
    "wait_s": ParamSpec("samples skipped before coarse alignment starts, s", 0.0, 3600.0),
    "coarse_s": ParamSpec("inertial-frame coarse alignment duration, s", 10.0, 7200.0),
    "fine_s": ParamSpec("Kalman fine alignment duration, s (includes reuse_s); auto or .inf: until the "
                        "end of data or until target_dov_sigma_arcsec is reached", 0.0, math.inf),
    "reuse_s": ParamSpec("last seconds of coarse data replayed into the fine filter, s", 0.0, 7200.0),
    "kf_interval_s": ParamSpec("Kalman filter step, s", 0.005, 2.0),
    "target_dov_sigma_arcsec": ParamSpec(
        "stop the alignment once the published DOV estimator's 1-sigma (larger component) is at most "
        "this, arcsec; reported as time_to_target_s (0: off)", 0.0, 3600.0),
    "encoder_calibration": ParamSpec(
        "estimate the encoder time offset, z-gyro scale and z drift from the gyro/encoder pair and "
        "compensate them (offset in both estimators, z drift in the heading)"),
    "lsq_turning_only": ParamSpec(
        "lsq DOV from the samples taken while the table turns, when they alone separate the biases: "
        "robust to accelerometer triad errors and bias instability on a rest-then-rotate timeline "
        "(pitfall 5); on Table 1's timeline 10% noisier"),
    "gyro_drift_sigma_dph": ParamSpec("initial 1-sigma of gyro constant drift, deg/h", 0.0, 100.0),
    "gyro_arw_dpsh": ParamSpec("gyro angle random walk, deg/sqrt(h)", 1e-6, 10.0),
    "accel_bias_sigma_ug": ParamSpec("initial 1-sigma of x/y accelerometer bias, ug", 0.0, 1e5),
    "accel_bias_z_sigma_ug": ParamSpec(
        "initial 1-sigma of z accelerometer bias, ug (0: not estimated; its horizontal leak is "
        "inseparable from the DOV)", 0.0, 1e5),
    "accel_vrw_ug_rthz": ParamSpec("accelerometer velocity random walk, ug/sqrt(Hz)", 1e-3, 1e5),
    "accel_scale_diff_sigma_ppm": ParamSpec(
        "1-sigma of the accelerometers' horizontal-minus-vertical scale difference (s_x + s_y)/2 - s_z, "
        "ppm: moves the DOV by that times the base tilt, inseparably; added to both DOV 1-sigmas (0: none)",
        0.0, 1e5),
    "accel_z_rotation_sigma_arcsec": ParamSpec(
        "1-sigma of the accelerometer triad's turn about z against the encoder zero, arcsec: moves the DOV "
        "by that times sin(tilt), inseparably; added to both DOV 1-sigmas (0: none)", 0.0, 1e5),
    "phi_level_sigma_arcsec": ParamSpec("initial 1-sigma of level misalignment, arcsec", 0.01, 1e5),
    "phi_heading_sigma_arcsec": ParamSpec("initial 1-sigma of heading misalignment, arcsec", 0.01, 1e6),
    "velocity_sigma_mps": ParamSpec("initial 1-sigma of velocity error, m/s", 1e-6, 100.0),
    "gravity_disturbance_sigma_ugal": ParamSpec(
        "1-sigma of the gravity-disturbance states dg^n (eqs. 71-74), uGal (0: not estimated, as the "
        "paper does on a static base)", 0.0, 1e9),
    "zero_velocity_sigma_mps": ParamSpec("zero-velocity observation noise, m/s", 1e-7, 10.0),
    "compensate_dov": ParamSpec("use eta_arcsec, xi_arcsec, dg_mgal in the gravity model"),
    "eta_arcsec": ParamSpec("known east-west DOV for compensation, arcsec", -300.0, 300.0),
    "xi_arcsec": ParamSpec("known north-south DOV for compensation, arcsec", -300.0, 300.0),
    "dg_mgal": ParamSpec("known gravity anomaly for compensation, mGal", -1000.0, 1000.0),
    "dov_estimator": ParamSpec("estimator behind the published DOV: best (lsq when the turntable "
                               "separates the biases, else kalman), kalman or lsq",
                               choices=DOV_ESTIMATORS),
    "heading_estimator": ParamSpec("estimator behind the published heading: best (the x/y-gyro least "
                                   "squares over the encoder angle when the turntable separates the "
                                   "Earth rate from the biases, else kalman) or kalman (the paper's)",
                                   choices=HEADING_ESTIMATORS),
    "gyro_saturation_rps": ParamSpec("|omega| above this rejects the sample, rad/s", 0.01, 1000.0),
    "accel_saturation_mps2": ParamSpec("|f| above this rejects the sample, m/s^2", 1.0, 10000.0),
    "gap_factor": ParamSpec("a step longer than gap_factor nominal periods counts as a gap", 1.01, 100.0),
    "max_gap_s": ParamSpec("a gap longer than this restarts the alignment, s", 0.01, 3600.0),
    "turntable_timeout_s": ParamSpec(
        "a turntable pause longer than this (stamp time) leaves the IMU samples in it without an angle "
        "(not used, counted); also how far the IMU stream runs past a sample before it is decided without "
        "a covering turntable sample (none in its epoch yet: the base is taken as static), s", 0.01, 60.0),
}

assert set(PARAM_SPECS) == {f.name for f in fields(AlignmentConfig)}, "PARAM_SPECS out of date"

