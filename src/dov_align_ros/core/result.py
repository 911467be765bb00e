"""What the pipeline reports at any moment, and its JSON form (keys fixed by the interface spec)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .ingest import Counts
from .units import ARCSEC, DPH, UG

__all__ = ["ESTIMATOR_NAMES", "AlignmentResult", "DovEstimate"]

ESTIMATOR_NAMES = ("kalman", "lsq")


@dataclass(frozen=True)
class DovEstimate:
    """Deflection of the vertical (geodetic sign), rad, with 1-sigma and the correlation of eta and xi."""

    eta_rad: float
    xi_rad: float
    eta_sigma_rad: float
    xi_sigma_rad: float
    eta_xi_corr: float = 0.0

    def covariance_rad2(self) -> np.ndarray:
        """2x2 covariance of (eta, xi), rad^2."""
        c = self.eta_xi_corr * self.eta_sigma_rad * self.xi_sigma_rad
        return np.array([[self.eta_sigma_rad ** 2, c], [c, self.xi_sigma_rad ** 2]])

    def arcsec_dict(self) -> dict[str, float]:
        return {
            "eta_arcsec": self.eta_rad / ARCSEC,
            "xi_arcsec": self.xi_rad / ARCSEC,
            "eta_sigma_arcsec": self.eta_sigma_rad / ARCSEC,
            "xi_sigma_arcsec": self.xi_sigma_rad / ARCSEC,
            "eta_xi_corr": self.eta_xi_corr,
        }


@dataclass
class AlignmentResult:
    phase: str
    stamp_ns: int | None = None
    q_bn_xyzw: np.ndarray | None = None
    q_pn_xyzw: np.ndarray | None = None
    pitch_deg: float = math.nan
    roll_deg: float = math.nan
    heading_deg: float = math.nan
    attitude_sigma_rad: np.ndarray = field(default_factory=lambda: np.full(3, math.nan))
    misalignment_rad: np.ndarray | None = None
    dov: dict[str, DovEstimate] = field(default_factory=dict)
    dov_primary: str | None = None
    gyro_bias_rps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gyro_bias_sigma_rps: np.ndarray = field(default_factory=lambda: np.full(3, math.nan))
    accel_bias_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_bias_sigma_mps2: np.ndarray = field(default_factory=lambda: np.full(3, math.nan))
    covariance: np.ndarray | None = None
    stats: Counts = field(default_factory=Counts)  # core.ingest: every count, one name each
    theta_rad: float = 0.0
    fine_time_s: float = 0.0
    coarse_time_s: float = 0.0
    time_to_target_s: float | None = None  # when target_dov_sigma_arcsec was reached (s from coarse start)
    encoder_calibration: dict[str, Any] | None = None  # core.encoder_calib.EncoderCalibration.as_dict()
    lsq_chi2_dof: float = math.nan  # horizontal residuals of the lsq model per dof (1 expected)
    lsq_lf_ratio: float = math.nan  # their low-frequency variance over the white noise (core.tapered_sums)
    kalman_nis: float = math.nan  # mean normalised innovation squared per dof (1 expected)
    heading_estimator: str | None = None  # "kalman" or "lsq" (core.heading_lsq): behind the heading
    heading_lsq_chi2_dof: float = math.nan  # x/y-gyro residuals of the heading lsq per dof (1 expected)
    base_model: str = "still"  # core.base_motion.base_model: "still" or "moving"
    base_motion: dict[str, Any] = field(default_factory=dict)  # core.base_reference.MotionFigures.as_dict()
    # Validity (core.health): a result is right within its 1-sigma or marked invalid with reasons.
    valid: bool = False
    attitude_valid: bool = False  # attitude and misalignment sound (Kalman filter; lsq heading checks)
    invalid_reasons: list[str] = field(default_factory=list)
    estimator_reasons: dict[str, list[str]] = field(default_factory=dict)  # spoiled estimators only
    checks: dict[str, float | int] = field(default_factory=dict)

    @property
    def primary_dov(self) -> DovEstimate | None:
        return self.dov.get(self.dov_primary) if self.dov_primary else None

    def to_json_dict(self) -> dict[str, Any]:
        """The replay JSON: the spec's keys (``dov``, ``misalignment_arcsec``, ``attitude``, ``samples``)
        plus ``estimators`` (every DOV estimator side by side), biases, phase and 1-sigmas."""
        prim = self.primary_dov
        nan4 = {"eta_arcsec": None, "xi_arcsec": None, "eta_sigma_arcsec": None, "xi_sigma_arcsec": None,
                "eta_xi_corr": None}
        dov: dict[str, float | str | None] = {**(_clean(prim.arcsec_dict()) if prim else nan4)}
        dov["estimator"] = self.dov_primary
        mis = None
        if self.misalignment_rad is not None:
            m = self.misalignment_rad / ARCSEC
            mis = {"east": float(m[0]), "north": float(m[1]), "up": float(m[2])}
        att = {
            "quaternion_xyzw": None if self.q_bn_xyzw is None else [float(v) for v in self.q_bn_xyzw],
            "pitch_deg": _num(self.pitch_deg), "roll_deg": _num(self.roll_deg),
            "heading_deg": _num(self.heading_deg), "heading_estimator": self.heading_estimator,
            "sigma_arcsec": {k: _num(v / ARCSEC) for k, v in zip(("east", "north", "up"),
                                                                 self.attitude_sigma_rad)},
            "imu_quaternion_xyzw": None if self.q_pn_xyzw is None else [float(v) for v in self.q_pn_xyzw],
        }
        return {
            "valid": bool(self.valid),
            "attitude_valid": bool(self.attitude_valid),
            "invalid_reasons": list(self.invalid_reasons),
            "dov": dov,
            "misalignment_arcsec": mis,
            "attitude": att,
            "samples": self.stats.as_dict(),
            "estimators": {name: {**_clean(est.arcsec_dict()), "valid": name not in self.estimator_reasons,
                                  "invalid_reasons": list(self.estimator_reasons.get(name, []))}
                           for name, est in self.dov.items()},
            "checks": {k: _num(v) if isinstance(v, float) else v for k, v in self.checks.items()},
            "gyro_bias_dph": [float(v / DPH) for v in self.gyro_bias_rps],
            "gyro_bias_sigma_dph": [_num(v / DPH) for v in self.gyro_bias_sigma_rps],
            "accel_bias_ug": [float(v / UG) for v in self.accel_bias_mps2],
            "accel_bias_sigma_ug": [_num(v / UG) for v in self.accel_bias_sigma_mps2],
            "phase": self.phase,
            "coarse_time_s": self.coarse_time_s,
            "fine_time_s": self.fine_time_s,
            "time_to_target_s": self.time_to_target_s,
            "base_motion": {"model": self.base_model, **self.base_motion},
            **_calibration_keys(self.encoder_calibration),
        }


def _calibration_keys(cal: dict[str, Any] | None) -> dict[str, Any]:
    """``encoder_offset_ms`` (None without the gyro/encoder calibration) and its details."""
    if cal is None:
        return {"encoder_offset_ms": None}
    return {"encoder_offset_ms": cal["encoder_offset_ms"],
            "encoder_offset_sigma_ms": cal["encoder_offset_sigma_ms"],
            "encoder_offset_observable": cal["encoder_offset_observable"],
            "encoder_calibration": dict(cal)}


def _num(v: float) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _clean(d: dict[str, float]) -> dict[str, float | None]:
    return {k: _num(v) for k, v in d.items()}


def covariance_diag(sigmas: ArrayLike) -> NDArray[np.float64]:
    """A 3x3 row-major covariance (9,) with ``sigmas**2`` on the diagonal; NaN sigmas give -1 (unknown)."""
    out = np.zeros(9)
    s = np.asarray(sigmas, dtype=float)
    if s.shape != (3,) or not np.isfinite(s).all():
        out[0] = -1.0
        return out
    out[0], out[4], out[8] = s * s
    return out
