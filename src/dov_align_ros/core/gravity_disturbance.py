"""The result with its uncertainty beside it, as the standard messages carry it (ROS-free arithmetic, so
that the node and ``dov-align replay --out-bag`` publish the same numbers).

* ``alignment/gravity_disturbance`` (geometry_msgs/AccelWithCovarianceStamped, frame ``enu``): the
  paper's gravity disturbance ``dg^n = [-eta g, -xi g, dg]`` (interfaces.md; eq. 1 with the DOV as the
  horizontal part). Its horizontal covariance is the DOV covariance times ``g^2`` (the signs cancel):
  ``[[g^2 var(eta), g^2 cov(eta, xi)], [g^2 cov(eta, xi), g^2 var(xi)]]``. The alignment measures the
  direction of gravity, not its magnitude: ``dg`` (the gravity anomaly) has no estimate, so
  ``linear.z = 0`` with variance ``-1``; the angular part is not a quantity of this message's producer:
  ``angular = 0`` with ``-1`` on its first diagonal element.
* ``alignment/pose`` (geometry_msgs/PoseWithCovarianceStamped, frame ``enu``): the base attitude
  ``b -> n`` with the covariance of its small-angle errors about the fixed E, N, U axes (the
  misalignment ``phi``, rad^2) on the rotation block; the position has no estimate (``position = 0``,
  ``-1`` on the first element).

The marker follows REP-145 (``sensor_msgs/Imu``: "element 0 of the associated covariance matrix set to
-1: no estimate"), applied per component: ``-1`` on a diagonal element marks that component unknown,
and ``-1`` on the first element of a 3x3 block marks the whole block unknown. While the result is not
final and valid every value is NaN and every block is marked unknown.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .earth import normal_gravity
from .result import AlignmentResult, DovEstimate

__all__ = [
    "UNKNOWN", "disturbance_covariance", "gravity_disturbance", "nan_gravity_disturbance", "nan_pose",
    "pose_covariance", "pose_with_covariance", "site_gravity",
]

UNKNOWN = -1.0
"""REP-145's "no estimate" marker on a covariance diagonal element."""
_LIN_Z, _ANG, _POS, _ROT = 14, 21, 0, 21  # row-major indices into the 6x6 covariance


def site_gravity(gravity_model: str, latitude_deg: float, height_m: float) -> float:
    """Normal gravity (m/s^2) at the site, the scale of ``dg^n``'s horizontal part."""
    return float(normal_gravity(gravity_model, math.radians(latitude_deg), height_m))


def disturbance_covariance(est: DovEstimate, g: float) -> NDArray[np.float64]:
    """The 6x6 row-major covariance (36,) of ``dg^n = [-eta g, -xi g, dg]`` and the (unknown) angular
    part, (m/s^2)^2."""
    cov = np.zeros((6, 6))
    cov[:2, :2] = g * g * est.covariance_rad2()
    out = cov.reshape(36)
    out[_LIN_Z] = UNKNOWN
    out[_ANG] = UNKNOWN
    return out


def gravity_disturbance(est: DovEstimate, g: float) -> tuple[tuple[float, float, float], NDArray[np.float64]]:
    """(linear acceleration ``[-eta g, -xi g, 0]`` in ENU, m/s^2; its 6x6 covariance (36,))."""
    return (-est.eta_rad * g, -est.xi_rad * g, 0.0), disturbance_covariance(est, g)


def nan_gravity_disturbance() -> tuple[tuple[float, float, float], NDArray[np.float64]]:
    """The invalid / not-yet-final message content: NaN values, every block marked unknown."""
    cov = np.zeros(36)
    cov[0] = UNKNOWN
    cov[_ANG] = UNKNOWN
    return (math.nan, math.nan, math.nan), cov


def pose_covariance(attitude_sigma_rad: ArrayLike) -> NDArray[np.float64]:
    """6x6 row-major (36,): position unknown, rotation block ``diag(sigma_E^2, sigma_N^2, sigma_U^2)``
    (the misalignment angles about E, N, U); the rotation block is marked unknown if a sigma is not finite."""
    s = np.asarray(attitude_sigma_rad, dtype=float).reshape(3)
    cov = np.zeros((6, 6))
    if np.isfinite(s).all():
        cov[3:, 3:] = np.diag(s * s)
    out = cov.reshape(36)
    out[_POS] = UNKNOWN
    if not np.isfinite(s).all():
        out[_ROT] = UNKNOWN
    return out


def pose_with_covariance(res: AlignmentResult
                         ) -> tuple[tuple[float, float, float, float], NDArray[np.float64]]:
    """(quaternion b -> n (x, y, z, w), covariance (36,)) of a final, valid result's attitude."""
    if res.q_bn_xyzw is None:
        raise ValueError("pose_with_covariance: the result has no attitude")
    x, y, z, w = (float(v) for v in res.q_bn_xyzw)
    return (x, y, z, w), pose_covariance(res.attitude_sigma_rad)


def nan_pose() -> tuple[tuple[float, float, float, float], NDArray[np.float64]]:
    cov = np.zeros(36)
    cov[_POS] = UNKNOWN
    cov[_ROT] = UNKNOWN
    return (math.nan,) * 4, cov
