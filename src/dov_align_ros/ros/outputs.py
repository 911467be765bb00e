"""The node's result messages: a number that fails its checks is published as NaN (interfaces.md,
"Validity")."""

from __future__ import annotations

import math

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped

from ..core.result import AlignmentResult
from ..core.units import ARCSEC
from .conversions import fill_vector3, set_stamp

__all__ = ["NAN3", "final_summary", "result_messages"]

NAN3 = (math.nan, math.nan, math.nan)


def _vector(values, frame: str, stamp: int) -> Vector3Stamped:
    m = Vector3Stamped()
    m.header.frame_id = frame
    set_stamp(m.header.stamp, stamp)
    fill_vector3(m.vector, values)
    return m


def result_messages(res: AlignmentResult, enu_frame: str, imu_frame: str) -> tuple:
    """(attitude, misalignment, dov, gyro_bias, accel_bias) messages, None where there is nothing yet."""
    if res.q_bn_xyzw is None:
        return None, None, None, None, None
    stamp = res.stamp_ns or 0
    att = QuaternionStamped()
    att.header.frame_id = enu_frame
    set_stamp(att.header.stamp, stamp)
    q = att.quaternion
    q.x, q.y, q.z, q.w = (float(v) for v in res.q_bn_xyzw) if res.attitude_valid else (math.nan,) * 4
    mis = None
    if res.misalignment_rad is not None:
        mis = _vector(res.misalignment_rad if res.attitude_valid else NAN3, enu_frame, stamp)
    dov = None
    prim = res.primary_dov
    if res.dov:
        dov = _vector((prim.eta_rad, prim.xi_rad, 0.0) if res.valid and prim is not None else NAN3,
                      enu_frame, stamp)
    gb = ab = None
    if res.phase in ("fine", "done"):  # sensor errors are Kalman states: none before the fine alignment
        gb = _vector(res.gyro_bias_rps, imu_frame, stamp)
        ab = _vector(res.accel_bias_mps2, imu_frame, stamp)
    return att, mis, dov, gb, ab


def final_summary(res: AlignmentResult) -> str:
    """One log line: attitude, every DOV estimate, the validity."""
    parts = [f"heading {res.heading_deg:.5f} deg, pitch {res.pitch_deg:.5f} deg, roll {res.roll_deg:.5f} deg"]
    for name, est in sorted(res.dov.items()):
        parts.append(f"DOV[{name}] eta {est.eta_rad / ARCSEC:.3f}\" xi {est.xi_rad / ARCSEC:.3f}\"")
    parts.append("valid" if res.valid else "INVALID: " + "; ".join(res.invalid_reasons))
    return "; ".join(parts)
