"""Serialized Imu / JointState seen through the attributes the node reads (``header.stamp.sec``,
``angular_velocity.x``, ``name``, ``position``...), decoded by :mod:`..core.cdr`: no rclpy message
is built on the input path. An :class:`ImuView` keeps its bytes, so ``imu/data`` is published from them
with the orientation written in (:func:`~..core.cdr.imu_with_orientation`).

Data the fast decoders do not handle (big-endian) goes through ``rclpy.serialization`` instead; data
that is not a whole message raises :class:`~..core.cdr.CdrError`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from ..core import cdr

NS_PER_S = 1_000_000_000


class Stamp(NamedTuple):
    sec: int
    nanosec: int


class Header(NamedTuple):
    stamp: Stamp
    frame_id: str


class Vector3(NamedTuple):
    x: float
    y: float
    z: float


class ImuView(NamedTuple):
    header: Header
    angular_velocity: Vector3
    linear_acceleration: Vector3
    raw: bytes


class JointStateView(NamedTuple):
    header: Header
    name: list[str]
    position: tuple[float, ...]
    velocity: tuple[float, ...]


def _header(stamp_ns: int, frame_id: str) -> Header:
    return Header(Stamp(*divmod(stamp_ns, NS_PER_S)), frame_id)


def imu_view(raw: bytes, imu_type: Any = None) -> Any:
    """An :class:`ImuView` of serialized Imu bytes; a deserialized ``imu_type`` message for big-endian."""
    got = cdr.decode_imu(raw)
    if got is None:
        from rclpy.serialization import deserialize_message

        return deserialize_message(raw, imu_type)
    stamp, frame_id, w, f = got
    return ImuView(_header(stamp, frame_id), Vector3._make(w), Vector3._make(f), raw)


def joint_state_view(raw: bytes, joint_type: Any = None) -> Any:
    """A :class:`JointStateView` of serialized JointState bytes (a ``joint_type`` message for big-endian)."""
    got = cdr.decode_joint_state(raw)
    if got is None:
        from rclpy.serialization import deserialize_message

        return deserialize_message(raw, joint_type)
    stamp, names, position, velocity = got
    return JointStateView(_header(stamp, ""), names, position, velocity)
