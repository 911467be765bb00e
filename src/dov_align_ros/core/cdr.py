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
from collections.abc import Callable, Sequence

import numpy as np

from .errors import DovAlignError

__all__ = ["CdrError", "byte_order", "decode_imu", "decode_imu_batch", "decode_joint_state",
           "decode_joint_state_batch", "decode_navsatfix", "decode_quaternion_stamped",
           "imu_with_orientation"]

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


# ------------------------------------------------------------------------------------------------ batches
# A stream's messages usually all have one layout: the same length, frame_id (and joint names and counts).
# Such a batch is decoded at once with numpy, each value read from the very bytes the per-message decoder
# reads; a message of another layout goes through the per-message decoder (and its errors).


def _template(datas: Sequence[bytes | memoryview],
              decode: Callable[[bytes | memoryview], object]) -> int | None:
    """Index of the first message ``decode`` accepts (the layout of the batch), None if none does."""
    for i, data in enumerate(datas):
        try:
            decode(data)
        except CdrError:
            continue
        return i
    return None


def _rows(datas: Sequence[bytes | memoryview], template: bytes, fixed: Sequence[tuple[int, int]]
          ) -> tuple[np.ndarray, np.ndarray]:
    """(mask of the messages of ``template``'s length whose bytes in the ``fixed`` (start, end) ranges are
    ``template``'s, their bytes (m, length) uint8)."""
    size = len(template)
    sizes = np.fromiter(map(len, datas), dtype=np.int64, count=len(datas))
    same = sizes == size
    if same.all():  # (the usual batch: every message of the template's length)
        picked = np.arange(len(datas))
        joined = b"".join(datas)
    else:
        picked = np.flatnonzero(same)
        joined = b"".join([bytes(datas[i]) for i in picked.tolist()])
    rows = np.frombuffer(joined, dtype=np.uint8).reshape(len(picked), size)
    ref = np.frombuffer(template, dtype=np.uint8)
    at = np.concatenate([np.arange(a, b) for a, b in fixed]) if fixed else np.zeros(0, dtype=np.intp)
    ok = (rows[:, at] == ref[at]).all(axis=1)
    if ok.all():
        return same, rows
    same[picked[~ok]] = False
    return same, rows[ok]


def _column(rows: np.ndarray, at: int, dtype: str, count: int = 1) -> np.ndarray:
    """``count`` values of ``dtype`` at byte ``at`` of each row: (m, count)."""
    width = np.dtype(dtype).itemsize * count
    return np.ascontiguousarray(rows[:, at:at + width]).view(dtype).reshape(len(rows), count)


def _stamps(rows: np.ndarray, order: str) -> np.ndarray:
    sec = _column(rows, _ENCAPSULATION, order + "i4")[:, 0].astype(np.int64)
    nanosec = _column(rows, _ENCAPSULATION + 4, order + "u4")[:, 0].astype(np.int64)
    return sec * 1_000_000_000 + nanosec


def decode_imu_batch(datas: Sequence[bytes | memoryview]
                     ) -> tuple[np.ndarray, np.ndarray, str, np.ndarray, np.ndarray]:
    """Serialized ``sensor_msgs/Imu`` messages of one layout at once: ``(fit, stamp_ns, frame_id, omega,
    f)``, ``fit`` (N,) the mask of the messages decoded (the layout of the first one that decodes: same
    length, encapsulation and frame_id), the others (M,) int64 / (M, 3) float64 in order. Each value is
    :func:`decode_imu`'s; a message not in ``fit`` is left to it (another layout, or malformed)."""
    n = len(datas)
    i = _template(datas, decode_imu)
    if i is None:
        return np.zeros(n, dtype=bool), np.zeros(0, dtype=np.int64), "", np.zeros((0, 3)), np.zeros((0, 3))
    template = bytes(datas[i])
    s = _structs(template)
    _, frame_id, base = _imu_body(s, template)
    head_end = _ENCAPSULATION + 8 + 4 + len(frame_id.encode("utf-8")) + 1
    fit, rows = _rows(datas, template, [(0, 2), (_ENCAPSULATION + 8, head_end)])
    d = s.order + "f8"
    return (fit, _stamps(rows, s.order), frame_id, _column(rows, base + _W_OFFSET, d, 3),
            _column(rows, base + _F_OFFSET, d, 3))


def _joint_layout(s: _Structs, data: bytes) -> tuple[list[tuple[int, int]], int, int, int, int]:
    """(fixed byte ranges, position offset, position count, velocity offset, velocity count) of a
    JointState that :func:`decode_joint_state` accepts: the ranges hold everything but the stamp, the
    doubles and the padding."""
    _, _, rel = _header(s, data)
    fixed = [(0, 2), (_ENCAPSULATION + 8, _ENCAPSULATION + rel)]
    rel = (rel + 3) & ~3
    start = _ENCAPSULATION + rel
    (count,) = s.u32.unpack_from(data, start)
    rel += 4
    for _ in range(count):
        _, rel = _string(s, data, (rel + 3) & ~3)
    fixed.append((start, _ENCAPSULATION + rel))
    seqs = []
    for _ in range(3):
        rel = (rel + 3) & ~3
        (k,) = s.u32.unpack_from(data, _ENCAPSULATION + rel)
        fixed.append((_ENCAPSULATION + rel, _ENCAPSULATION + rel + 4))
        rel += 4
        if k:
            rel = (rel + 7) & ~7
        seqs.append((_ENCAPSULATION + rel, k))
        rel += 8 * k
    return fixed, seqs[0][0], seqs[0][1], seqs[1][0], seqs[1][1]


def decode_joint_state_batch(datas: Sequence[bytes | memoryview]
                             ) -> tuple[np.ndarray, np.ndarray, list[str], np.ndarray, np.ndarray]:
    """Serialized ``sensor_msgs/JointState`` messages of one layout at once: ``(fit, stamp_ns, names,
    positions, velocities)``, ``fit`` the mask of the messages decoded (the layout of the first that
    decodes: same length, encapsulation, frame_id, names and sequence counts), then (M,) int64, the names
    and (M, P), (M, V) float64, each value :func:`decode_joint_state`'s; the others are left to it."""
    n = len(datas)
    i = _template(datas, decode_joint_state)
    if i is None:
        return np.zeros(n, dtype=bool), np.zeros(0, dtype=np.int64), [], np.zeros((0, 0)), np.zeros((0, 0))
    template = bytes(datas[i])
    s = _structs(template)
    _, names, _, _ = decode_joint_state(template)
    fixed, p_at, p_n, v_at, v_n = _joint_layout(s, template)
    fit, rows = _rows(datas, template, fixed)
    d = s.order + "f8"
    return fit, _stamps(rows, s.order), names, _column(rows, p_at, d, p_n), _column(rows, v_at, d, v_n)


def _whole(data: bytes | memoryview, end: int, what: str) -> None:
    """A message ends at ``end`` (absolute), up to 3 bytes of final padding; :class:`CdrError` else."""
    if end > len(data):
        raise CdrError(f"truncated {what}: {len(data)} bytes, needs {end}")
    if len(data) > end + 3:
        raise CdrError(f"{what} of {len(data)} bytes has {len(data) - end} bytes after its end")


def decode_quaternion_stamped(data: bytes | memoryview) -> tuple[int, str, tuple[float, float, float, float]]:
    """``(stamp_ns, frame_id, (x, y, z, w))`` of a serialized ``geometry_msgs/QuaternionStamped``;
    :class:`CdrError` when the data is not exactly one (nothing after it but alignment padding)."""
    s = _structs(data)
    stamp, frame_id, rel = _header(s, data)
    base = _ENCAPSULATION + ((rel + 7) & ~7)
    _whole(data, base + 32, "QuaternionStamped")
    return stamp, frame_id, s.quat.unpack_from(data, base)


def decode_navsatfix(data: bytes | memoryview) -> tuple[int, str, int, int, tuple[float, float, float]]:
    """``(stamp_ns, frame_id, status, service, (latitude, longitude, altitude))`` of a serialized
    ``sensor_msgs/NavSatFix`` (``int8 status``, ``uint16 service``, three float64, ``float64[9]``
    covariance, ``uint8`` covariance type); :class:`CdrError` when the data is not exactly one."""
    s = _structs(data)
    stamp, frame_id, rel = _header(s, data)
    status_at = _ENCAPSULATION + rel
    service_at = _ENCAPSULATION + ((rel + 1 + 1) & ~1)
    base = _ENCAPSULATION + ((service_at + 2 - _ENCAPSULATION + 7) & ~7)
    end = base + 24 + 72 + 1
    _whole(data, end, "NavSatFix")
    (status,) = struct.unpack_from("b", data, status_at)
    (service,) = struct.unpack_from(s.order + "H", data, service_at)
    return stamp, frame_id, status, service, s.vec3.unpack_from(data, base)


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
