"""The two high-rate messages straight from their serialized form (plain CDR): no ROS, struct only. The one
decoder of ``sensor_msgs/Imu`` and ``sensor_msgs/JointState`` for the node and ``dov-align replay``.

Serialized ROS 2 messages (what ``rclpy`` gives with ``raw=True`` and what a bag stores) are XCDR1: a
4-byte encapsulation header (``00 01 00 00`` for little-endian plain CDR, ``00 00 00 00`` for big-endian),
then the fields, each aligned to its own size counted from the end of that header. Layouts (offsets
after the header):

* ``std_msgs/Header``: ``int32 sec``, ``uint32 nanosec``, ``string frame_id`` (``uint32`` length with the
  terminating NUL, the bytes, the NUL);
* ``sensor_msgs/Imu``: header, then at 8-byte alignment ``orientation`` (4 float64), its covariance (9),
  ``angular_velocity`` (3), its covariance (9), ``linear_acceleration`` (3), its covariance (9): 296 bytes;
* ``sensor_msgs/JointState``: header, ``string[] name``, ``float64[] position, velocity, effort`` (each a
  ``uint32`` count, the doubles at 8-byte alignment when there are any).

The decoders raise :class:`CdrError` for anything that is not a whole message of the type in plain CDR of
either byte order (another encapsulation, truncated, a length running past the end, a string without
its NUL, text that is not UTF-8): never a value read from the wrong bytes. The caller counts such a
message as ``malformed`` and drops it. Stamps are int64 nanoseconds (``sec * 1e9 + nanosec``).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

from .errors import DovAlignError

__all__ = ["CdrError", "byte_order", "decode_imu", "decode_joint_state", "imu_with_orientation"]

Vec3 = tuple[float, float, float]

_ENCAPSULATION = 4
_IMU_BODY = 296  # bytes of the Imu after its header (8-byte aligned): 4 + 9 + 3 + 9 + 3 + 9 doubles
_W_OFFSET = 104  # angular_velocity from the start of orientation: 32 + 72
_F_OFFSET = 200  # linear_acceleration: 104 + 24 + 72


class _Structs:
    """The fixed-size reads of one byte order."""

    def __init__(self, order: str):
        self.order = order
        self.u32 = struct.Struct(order + "I")
        self.stamp = struct.Struct(order + "iI")
        self.vec3 = struct.Struct(order + "3d")
        self.quat_cov = struct.Struct(order + "4d9d")
        self.quat = struct.Struct(order + "4d")


_BY_FLAG = {1: _Structs("<"), 0: _Structs(">")}  # second encapsulation byte: 1 little endian, 0 big


class CdrError(DovAlignError, ValueError):
    """Data that is not a whole message of the expected type in plain CDR."""


def _structs(data: bytes | memoryview) -> _Structs:
    """The reads of the byte order of plain CDR (``00 01`` / ``00 00``); :class:`CdrError` otherwise."""
    if len(data) < _ENCAPSULATION:
        raise CdrError(f"truncated: {len(data)} bytes, shorter than the encapsulation header")
    s = _BY_FLAG.get(data[1]) if data[0] == 0 else None
    if s is None:
        raise CdrError(f"not plain CDR (encapsulation {bytes(data[:2]).hex()})")
    return s


def byte_order(data: bytes | memoryview) -> str:
    """``'<'`` or ``'>'`` for plain CDR; :class:`CdrError` for anything else."""
    return _structs(data).order


def _string(s: _Structs, data: bytes | memoryview, rel: int) -> tuple[str, int]:
    """(text, offset after it) of a CDR string at ``rel`` (already 4-aligned), relative offsets."""
    pos = _ENCAPSULATION + rel
    if pos + 4 > len(data):
        raise CdrError(f"truncated: string length at byte {pos} of {len(data)}")
    (n,) = s.u32.unpack_from(data, pos)
    end = pos + 4 + n
    if n == 0 or end > len(data):
        raise CdrError(f"bad string length {n} at byte {pos} of {len(data)}")
    raw = bytes(data[pos + 4:end])
    if raw[-1] != 0:
        raise CdrError(f"string at byte {pos} not NUL-terminated")
    try:
        return raw[:-1].decode("utf-8"), rel + 4 + n
    except UnicodeDecodeError as exc:
        raise CdrError(f"string at byte {pos} is not UTF-8: {exc}") from None


def _header(s: _Structs, data: bytes | memoryview) -> tuple[int, str, int]:
    """(stamp_ns, frame_id, relative offset after the header) of a message starting with a Header."""
    if len(data) < _ENCAPSULATION + 12:
        raise CdrError(f"truncated: {len(data)} bytes, shorter than a header")
    sec, nanosec = s.stamp.unpack_from(data, _ENCAPSULATION)
    frame_id, rel = _string(s, data, 8)
    return sec * 1_000_000_000 + nanosec, frame_id, rel


def _imu_body(s: _Structs, data: bytes | memoryview) -> tuple[int, str, int]:
    """(stamp_ns, frame_id, absolute offset of ``orientation``) of a serialized Imu."""
    stamp, frame_id, rel = _header(s, data)
    base = _ENCAPSULATION + ((rel + 7) & ~7)
    if len(data) < base + _IMU_BODY:
        raise CdrError(f"truncated Imu: {len(data)} bytes, needs {base + _IMU_BODY}")
    return stamp, frame_id, base


def decode_imu(data: bytes | memoryview) -> tuple[int, str, Vec3, Vec3]:
    """``(stamp_ns, frame_id, (wx, wy, wz), (fx, fy, fz))`` of a serialized ``sensor_msgs/Imu``;
    :class:`CdrError` when the data is not one."""
    s = _structs(data)
    stamp, frame_id, base = _imu_body(s, data)
    vec3 = s.vec3
    return stamp, frame_id, vec3.unpack_from(data, base + _W_OFFSET), vec3.unpack_from(data, base + _F_OFFSET)


def _doubles(s: _Structs, data: bytes | memoryview, rel: int) -> tuple[tuple[float, ...], int]:
    """(values, offset after) of a CDR ``float64[]`` whose count is at ``rel`` (4-aligned)."""
    pos = _ENCAPSULATION + rel
    if pos + 4 > len(data):
        raise CdrError(f"truncated: sequence length at byte {pos} of {len(data)}")
    (count,) = s.u32.unpack_from(data, pos)
    rel += 4
    if count == 0:
        return (), rel
    rel = (rel + 7) & ~7
    end = _ENCAPSULATION + rel + 8 * count
    if end > len(data):
        raise CdrError(f"truncated: {count} float64 at byte {_ENCAPSULATION + rel} of {len(data)}")
    return struct.unpack_from(f"{s.order}{count}d", data, _ENCAPSULATION + rel), rel + 8 * count


def decode_joint_state(data: bytes | memoryview
                       ) -> tuple[int, list[str], tuple[float, ...], tuple[float, ...]]:
    """``(stamp_ns, names, positions, velocities)`` of a serialized ``sensor_msgs/JointState``;
    :class:`CdrError` when the data is not one (the effort sequence is checked, not returned)."""
    s = _structs(data)
    stamp, _, rel = _header(s, data)
    rel = (rel + 3) & ~3
    pos = _ENCAPSULATION + rel
    if pos + 4 > len(data):
        raise CdrError(f"truncated JointState: name count at byte {pos} of {len(data)}")
    (count,) = s.u32.unpack_from(data, pos)
    if count > (len(data) - pos) // 5:  # each name takes at least 5 bytes
        raise CdrError(f"bad JointState name count {count} for {len(data)} bytes")
    rel += 4
    names = []
    for _ in range(count):
        name, rel = _string(s, data, (rel + 3) & ~3)
        names.append(name)
    position, rel = _doubles(s, data, (rel + 3) & ~3)
    velocity, rel = _doubles(s, data, (rel + 3) & ~3)
    _doubles(s, data, (rel + 3) & ~3)  # effort: unused, but it must be there
    return stamp, names, position, velocity


def imu_with_orientation(raw: bytes | memoryview, q_xyzw: Sequence[float] | None,
                         cov9: Sequence[float]) -> bytes:
    """The serialized Imu ``raw`` with ``orientation`` set to ``q_xyzw`` (kept when None) and
    ``orientation_covariance`` to ``cov9``, in the byte order of ``raw``: publishing ``imu/data``
    without deserializing. Raises :class:`CdrError` for data :func:`decode_imu` refuses."""
    s = _structs(raw)
    _, _, base = _imu_body(s, raw)
    out = bytearray(raw)
    if q_xyzw is None:
        q_xyzw = s.quat.unpack_from(out, base)
    s.quat_cov.pack_into(out, base, *q_xyzw, *cov9)
    return bytes(out)
