"""The node's result messages, built from :func:`dov_align_ros.core.published.published_values` (the rules:
NaN while invalid, the final result only on ``alignment/gravity_disturbance`` and ``alignment/pose``).

``alignment/gravity_disturbance`` (geometry_msgs/AccelWithCovarianceStamped) and ``alignment/pose``
(geometry_msgs/PoseWithCovarianceStamped) put the uncertainty beside the value in standard messages
(:mod:`dov_align_ros.core.gravity_disturbance`); the base attitude is a pose rather than ``imu/data``
because ``imu/data`` is the turning IMU frame p at the sample rate and volatile, while the base attitude
``b -> n`` (the one the DOV is referred to) is one latched value per alignment.
"""

from __future__ import annotations

from geometry_msgs.msg import (
    AccelWithCovarianceStamped,
    PoseWithCovarianceStamped,
    QuaternionStamped,
    Vector3Stamped,
)

from ..core.published import NAN3, OUTPUT_TOPICS, Published, published_values, restart_values
from ..core.result import AlignmentResult
from ..core.units import ARCSEC
from .conversions import fill_vector3, set_stamp

__all__ = ["NAN3", "OUTPUT_TOPICS", "OUTPUT_TYPES", "final_summary", "output_messages", "restart_messages"]

OUTPUT_TYPES = {
    "alignment/attitude": QuaternionStamped, "alignment/misalignment": Vector3Stamped,
    "alignment/dov": Vector3Stamped, "alignment/gyro_bias": Vector3Stamped,
    "alignment/accel_bias": Vector3Stamped, "alignment/gravity_disturbance": AccelWithCovarianceStamped,
    "alignment/pose": PoseWithCovarianceStamped,
}
_IMU_FRAME_TOPICS = ("alignment/gyro_bias", "alignment/accel_bias")


def _message(topic: str, value, frame: str, stamp: int):
    msg = OUTPUT_TYPES[topic]()
    msg.header.frame_id = frame
    set_stamp(msg.header.stamp, stamp)
    if topic == "alignment/attitude":
        q = msg.quaternion
        q.x, q.y, q.z, q.w = value
    elif topic == "alignment/gravity_disturbance":
        linear, cov = value
        fill_vector3(msg.accel.accel.linear, linear)
        fill_vector3(msg.accel.accel.angular, (0.0, 0.0, 0.0))
        msg.accel.covariance = [float(v) for v in cov]
    elif topic == "alignment/pose":
        q_xyzw, cov = value
        o = msg.pose.pose.orientation
        o.x, o.y, o.z, o.w = q_xyzw
        msg.pose.covariance = [float(v) for v in cov]
    else:
        fill_vector3(msg.vector, value)
    return msg


def _messages(values: Published, enu_frame: str, imu_frame: str, stamp: int) -> dict:
    return {topic: _message(topic, v, imu_frame if topic in _IMU_FRAME_TOPICS else enu_frame, stamp)
            for topic, v in values.items()}


def output_messages(res: AlignmentResult, g: float | None, enu_frame: str, imu_frame: str) -> dict:
    """{topic: message} for ``res`` (topics with nothing to publish yet are left out)."""
    return _messages(published_values(res, g), enu_frame, imu_frame, int(res.stamp_ns or 0))


def restart_messages(enu_frame: str, imu_frame: str, stamp: int) -> dict:
    """{topic: message} with NaN everywhere: what a restart publishes on every output."""
    return _messages(restart_values(), enu_frame, imu_frame, stamp)


def final_summary(res: AlignmentResult) -> str:
    """One log line: attitude, every DOV estimate, the validity."""
    parts = [f"heading {res.heading_deg:.5f} deg, pitch {res.pitch_deg:.5f} deg, roll {res.roll_deg:.5f} deg"]
    for name, est in sorted(res.dov.items()):
        parts.append(f"DOV[{name}] eta {est.eta_rad / ARCSEC:.3f}\" xi {est.xi_rad / ARCSEC:.3f}\" "
                     f"+-({est.eta_sigma_rad / ARCSEC:.3f}\", {est.xi_sigma_rad / ARCSEC:.3f}\")")
    parts.append("valid" if res.valid else "INVALID: " + "; ".join(res.invalid_reasons))
    return "; ".join(parts)
