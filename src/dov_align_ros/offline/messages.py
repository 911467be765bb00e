"""Construction and reading of the few ROS messages the bag tools handle, with rosbags' typestore.

The typestore is ROS 2 Jazzy's; the four message types used here (``sensor_msgs/msg/Imu``,
``sensor_msgs/msg/JointState``, ``geometry_msgs/msg/QuaternionStamped``, ``sensor_msgs/msg/NavSatFix``)
have had the same definition in every ROS 2 distribution, so bags of older distributions decode too.
Stamps are int64 nanoseconds (``sec * 1e9 + nanosec``) everywhere outside the messages.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

from ..core import units
from ..core.units import sec_nanosec

__all__ = [
    "IMU", "JOINT_STATE", "NAVSATFIX", "QUATERNION_STAMPED", "TYPESTORE", "deserialize", "header",
    "imu_msg", "imu_sample", "joint_state_msg", "navsatfix_msg", "quaternion_stamped_msg", "quaternion_xyzw",
    "serialize", "time_msg",
]

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

from .msgtypes import IMU, JOINT_STATE, NAVSATFIX, QUATERNION_STAMPED  # noqa: E402

_T = TYPESTORE.types
_Time = _T["builtin_interfaces/msg/Time"]
_Header = _T["std_msgs/msg/Header"]
_Vector3 = _T["geometry_msgs/msg/Vector3"]
_Quaternion = _T["geometry_msgs/msg/Quaternion"]
_Imu = _T[IMU]
_JointState = _T[JOINT_STATE]
_QuaternionStamped = _T[QUATERNION_STAMPED]
_NavSatFix = _T[NAVSATFIX]
_NavSatStatus = _T["sensor_msgs/msg/NavSatStatus"]

_ZERO9 = np.zeros(9, dtype=np.float64)
_ORIENTATION_UNKNOWN = np.array([-1.0, 0, 0, 0, 0, 0, 0, 0, 0], dtype=np.float64)


# ------------------------------------------------------------------------------------------------
# stamps
def time_msg(stamp_ns: int) -> Any:
    """``builtin_interfaces/msg/Time`` of an int64 nanosecond stamp (floor division for negatives)."""
    sec, nanosec = sec_nanosec(stamp_ns)
    return _Time(sec=sec, nanosec=nanosec)


def header(stamp: int, frame_id: str) -> Any:
    return _Header(stamp=time_msg(stamp), frame_id=frame_id)


# ------------------------------------------------------------------------------------------------
# construction
def imu_msg(stamp: int, omega: Any, f: Any, frame_id: str = "imu_link") -> Any:
    """``sensor_msgs/msg/Imu`` with rates and specific force; orientation marked unknown (cov[0] = -1)."""
    return _Imu(
        header=header(stamp, frame_id),
        orientation=_Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=_ORIENTATION_UNKNOWN.copy(),
        angular_velocity=_Vector3(x=float(omega[0]), y=float(omega[1]), z=float(omega[2])),
        angular_velocity_covariance=_ZERO9.copy(),
        linear_acceleration=_Vector3(x=float(f[0]), y=float(f[1]), z=float(f[2])),
        linear_acceleration_covariance=_ZERO9.copy(),
    )


def joint_state_msg(stamp: int, names: list[str], position: Any, velocity: Any = (),
                    frame_id: str = "") -> Any:
    """``sensor_msgs/msg/JointState`` (effort left empty)."""
    return _JointState(
        header=header(stamp, frame_id),
        name=list(names),
        position=np.asarray(position, dtype=np.float64).reshape(-1),
        velocity=np.asarray(velocity, dtype=np.float64).reshape(-1),
        effort=np.zeros(0, dtype=np.float64),
    )


def quaternion_stamped_msg(stamp: int, q_xyzw: Any, frame_id: str = "enu") -> Any:
    """``geometry_msgs/msg/QuaternionStamped`` of a quaternion in ROS order (x, y, z, w)."""
    q = [float(v) for v in q_xyzw]
    return _QuaternionStamped(header=header(stamp, frame_id),
                              quaternion=_Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))


def navsatfix_msg(stamp: int, lat_deg: float, lon_deg: float, h_m: float,
                  frame_id: str = "gnss_link") -> Any:
    """``sensor_msgs/msg/NavSatFix`` of a surveyed site (status FIX, GPS service, covariance unknown)."""
    return _NavSatFix(
        header=header(stamp, frame_id),
        status=_NavSatStatus(status=0, service=1),
        latitude=float(lat_deg),
        longitude=float(lon_deg),
        altitude=float(h_m),
        position_covariance=_ZERO9.copy(),
        position_covariance_type=0,
    )


def serialize(msg: Any) -> bytes:
    """CDR bytes of a rosbags message object."""
    return bytes(TYPESTORE.serialize_cdr(msg, msg.__msgtype__))


def deserialize(data: bytes | memoryview, msgtype: str) -> Any:
    """A rosbags message object from CDR bytes."""
    return TYPESTORE.deserialize_cdr(data, msgtype)


# ------------------------------------------------------------------------------------------------
# reading
def imu_sample(msg: Any) -> tuple[int, np.ndarray, np.ndarray]:
    """(stamp_ns, omega (3,), f (3,)) of an Imu message."""
    w = msg.angular_velocity
    a = msg.linear_acceleration
    return (units.stamp_ns(msg.header.stamp), np.array([w.x, w.y, w.z], dtype=np.float64),
            np.array([a.x, a.y, a.z], dtype=np.float64))


def quaternion_xyzw(msg: Any) -> np.ndarray:
    """(x, y, z, w) of a QuaternionStamped message."""
    q = msg.quaternion
    return np.array([q.x, q.y, q.z, q.w], dtype=np.float64)
