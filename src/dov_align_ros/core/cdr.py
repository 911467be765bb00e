"""The two high-rate messages straight from their serialized form (CDR, little endian): no ROS, struct only.

Serialized ROS 2 messages (what ``rclpy`` gives with ``raw=True`` and what a bag stores) are XCDR1: a
4-byte encapsulation header (``00 01 00 00`` for little-endian plain CDR), then the fields, each aligned
to its own size counted from the end of that header. Layouts (offsets after the header):

* ``std_msgs/Header``: ``int32 sec``, ``uint32 nanosec``, ``string frame_id`` (``uint32`` length with the
  terminating NUL, the bytes, the NUL);
* ``sensor_msgs/Imu``: header, then at 8-byte alignment ``orientation`` (4 float64), its covariance (9),
  ``angular_velocity`` (3), its covariance (9), ``linear_acceleration`` (3), its covariance (9): 296 bytes;
* ``sensor_msgs/JointState``: header, ``string[] name``, ``float64[] position, velocity, effort`` (each a
  ``uint32`` count, the doubles at 8-byte alignment when there are any).

The decoders return None for data they do not handle (big-endian or another encapsulation: the caller
uses the general decoder) and raise :class:`CdrError` for little-endian data that does not hold a whole
message (truncated, a length running past the end, a string without its NUL, names not UTF-8): never a
value read from the wrong bytes. Stamps are int64 nanoseconds (``sec * 1e9 + nanosec``).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

__all__ = ["CdrError", "decode_imu", "decode_joint_state", "imu_with_orientation", "little_endian"]

Vec3 = tuple[float, float, float]

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_VEC3 = struct.Struct("<3d")
_QUAT_COV = struct.Struct("<4d9d")
_ENCAPSULATION = 4
_IMU_BODY = 296  # bytes of the Imu after its header (8-byte aligned): 4 + 9 + 3 + 9 + 3 + 9 doubles
_W_OFFSET = 104  # angular_velocity from the start of orientation: 32 + 72
_F_OFFSET = 200  # linear_acceleration: 104 + 24 + 72


class CdrError(ValueError):
    """Little-endian CDR that does not hold a whole message of the expected type."""


def little_endian(data: bytes | memoryview) -> bool:
    """True for the encapsulation these decoders handle: plain CDR, little endian (``00 01``)."""
    return len(data) >= _ENCAPSULATION and data[0] == 0 and data[1] == 1


def _string(data: bytes | memoryview, rel: int) -> tuple[str, int]:
    """(text, offset after it) of a CDR string at ``rel`` (already 4-aligned), relative offsets."""
    pos = _ENCAPSULATION + rel
    if pos + 4 > len(data):
        raise CdrError(f"truncated: string length at byte {pos} of {len(data)}")
    (n,) = _U32.unpack_from(data, pos)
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


def _header(data: bytes | memoryview) -> tuple[int, str, int]:
    """(stamp_ns, frame_id, relative offset after the header) of a message starting with a Header."""
    if len(data) < _ENCAPSULATION + 12:
        raise CdrError(f"truncated: {len(data)} bytes, shorter than a header")
    sec, nanosec = _STAMP.unpack_from(data, _ENCAPSULATION)
    frame_id, rel = _string(data, 8)
    return sec * 1_000_000_000 + nanosec, frame_id, rel


def _imu_body(data: bytes | memoryview) -> tuple[int, str, int]:
    """(stamp_ns, frame_id, absolute offset of ``orientation``) of a serialized Imu."""
    stamp, frame_id, rel = _header(data)
    base = _ENCAPSULATION + ((rel + 7) & ~7)
    if len(data) < base + _IMU_BODY:
        raise CdrError(f"truncated Imu: {len(data)} bytes, needs {base + _IMU_BODY}")
    return stamp, frame_id, base


def decode_imu(data: bytes | memoryview) -> tuple[int, str, Vec3, Vec3] | None:
    """``(stamp_ns, frame_id, (wx, wy, wz), (fx, fy, fz))`` of a serialized ``sensor_msgs/Imu``.

    None when the data is not little-endian plain CDR; :class:`CdrError` when it is but is not a whole Imu.
    """
    if not little_endian(data):
        return None
    stamp, frame_id, base = _imu_body(data)
    w = _VEC3.unpack_from(data, base + _W_OFFSET)
    return stamp, frame_id, w, _VEC3.unpack_from(data, base + _F_OFFSET)


def _doubles(data: bytes | memoryview, rel: int) -> tuple[tuple[float, ...], int]:
    """(values, offset after) of a CDR ``float64[]`` whose count is at ``rel`` (4-aligned)."""
    pos = _ENCAPSULATION + rel
    if pos + 4 > len(data):
        raise CdrError(f"truncated: sequence length at byte {pos} of {len(data)}")
    (count,) = _U32.unpack_from(data, pos)
    rel += 4
    if count == 0:
        return (), rel
    rel = (rel + 7) & ~7
    end = _ENCAPSULATION + rel + 8 * count
    if end > len(data):
        raise CdrError(f"truncated: {count} float64 at byte {_ENCAPSULATION + rel} of {len(data)}")
    return struct.unpack_from(f"<{count}d", data, _ENCAPSULATION + rel), rel + 8 * count


def decode_joint_state(data: bytes | memoryview
                       ) -> tuple[int, list[str], tuple[float, ...], tuple[float, ...]] | None:
    """``(stamp_ns, names, positions, velocities)`` of a serialized ``sensor_msgs/JointState``.

    None when the data is not little-endian plain CDR; :class:`CdrError` when it is but is not a whole
    JointState (the effort sequence is checked, not returned).
    """
    if not little_endian(data):
        return None
    stamp, _, rel = _header(data)
    rel = (rel + 3) & ~3
    pos = _ENCAPSULATION + rel
    if pos + 4 > len(data):
        raise CdrError(f"truncated JointState: name count at byte {pos} of {len(data)}")
    (count,) = _U32.unpack_from(data, pos)
    if count > (len(data) - pos) // 5:  # each name takes at least 5 bytes
        raise CdrError(f"bad JointState name count {count} for {len(data)} bytes")
    rel += 4
    names = []
    for _ in range(count):
        name, rel = _string(data, (rel + 3) & ~3)
        names.append(name)
    position, rel = _doubles(data, (rel + 3) & ~3)
    velocity, rel = _doubles(data, (rel + 3) & ~3)
    _doubles(data, (rel + 3) & ~3)  # effort: unused, but it must be there
    return stamp, names, position, velocity


def imu_with_orientation(raw: bytes | memoryview, q_xyzw: Sequence[float] | None,
                         cov9: Sequence[float]) -> bytes:
    """The serialized Imu ``raw`` with ``orientation`` set to ``q_xyzw`` (kept when None) and
    ``orientation_covariance`` to ``cov9``: publishing ``imu/data`` without deserializing.

    Raises :class:`CdrError` for data the decoders do not handle (the caller uses the general path).
    """
    if not little_endian(raw):
        raise CdrError("not little-endian plain CDR")
    _, _, base = _imu_body(raw)
    out = bytearray(raw)
    if q_xyzw is None:
        q_xyzw = struct.unpack_from("<4d", out, base)
    _QUAT_COV.pack_into(out, base, *q_xyzw, *cov9)
    return bytes(out)
