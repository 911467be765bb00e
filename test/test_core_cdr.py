"""core/cdr.py against two independent serializers: rosbags' (what bags hold) and rclpy's (what a live
subscription with ``raw=True`` gives): every frame_id length (alignment padding), empty and multi-joint
JointStates, NaN values, both byte orders; truncated data or another encapsulation raises CdrError, never a
value read from the wrong bytes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dov_align_ros.core import cdr
from dov_align_ros.core.units import stamp_ns
from dov_align_ros.offline import messages as m

RNG = np.random.default_rng(11)


def _same(a, b) -> bool:
    """Equal element by element, NaN equal to NaN."""
    a, b = list(a), list(b)
    return len(a) == len(b) and all((x == y) or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b))


def _imu_cases():
    for n in range(0, 13):
        w, f = RNG.normal(size=3), RNG.normal(size=3) * 9.8
        if n == 5:
            w[1], f[2] = math.nan, math.inf
        yield "f" * n, 1_700_000_000_123_456_789 + n * 1001, w, f


def _joint_cases():
    yield "", [], [], []
    yield "", ["turntable"], [0.25], []
    for n in range(0, 9):
        names = ["j" * (k + 1) for k in range(n % 4)] + ["turntable", "é"]
        pos = RNG.normal(size=len(names))
        if n == 3:
            pos[0] = math.nan
        yield "b" * n, names, pos, pos * 0.1 if n % 2 else []


def test_imu_agrees_with_rosbags():
    for frame, stamp, w, f in _imu_cases():
        raw = m.serialize(m.imu_msg(stamp, w, f, frame))
        got = cdr.decode_imu(raw)
        assert got is not None
        assert got[0] == stamp and got[1] == frame
        assert _same(got[2], w) and _same(got[3], f)


def test_joint_state_agrees_with_rosbags():
    for frame, names, pos, vel in _joint_cases():
        raw = m.serialize(m.joint_state_msg(123_456_789_012, names, pos, vel, frame))
        got = cdr.decode_joint_state(raw)
        assert got is not None
        assert got[0] == 123_456_789_012 and got[1] == names
        assert _same(got[2], pos) and _same(got[3], vel)


def test_orientation_rewrite_agrees_with_rosbags():
    for frame, stamp, w, f in _imu_cases():
        raw = m.serialize(m.imu_msg(stamp, w, f, frame))
        q = RNG.normal(size=4)
        cov = RNG.normal(size=9)
        out = m.deserialize(cdr.imu_with_orientation(raw, q, cov), m.IMU)
        o = out.orientation
        assert [o.x, o.y, o.z, o.w] == q.tolist()
        assert out.orientation_covariance.tolist() == cov.tolist()
        assert _same(m.imu_sample(out)[1], w) and _same(m.imu_sample(out)[2], f)
        assert out.header.frame_id == frame and stamp_ns(out.header.stamp) == stamp
        kept = m.deserialize(cdr.imu_with_orientation(raw, None, cov), m.IMU)
        assert [kept.orientation.x, kept.orientation.w] == [0.0, 1.0]  # imu_msg's identity


def test_agrees_with_rclpy_serialization():
    pytest.importorskip("rclpy")
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Imu, JointState

    for frame, stamp, w, f in _imu_cases():
        msg = Imu()
        msg.header.frame_id = frame
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        wm, fm = msg.angular_velocity, msg.linear_acceleration
        wm.x, wm.y, wm.z = (float(v) for v in w)
        fm.x, fm.y, fm.z = (float(v) for v in f)
        raw = serialize_message(msg)
        got = cdr.decode_imu(raw)
        assert got[0] == stamp and got[1] == frame and _same(got[2], w) and _same(got[3], f)
        q, cov = RNG.normal(size=4), RNG.normal(size=9)
        back = deserialize_message(cdr.imu_with_orientation(raw, q, cov), Imu)
        assert [back.orientation.x, back.orientation.y, back.orientation.z, back.orientation.w] == q.tolist()
        assert back.orientation_covariance.tolist() == cov.tolist()
        assert back.header.frame_id == frame
        assert _same([back.linear_acceleration.x, back.linear_acceleration.y, back.linear_acceleration.z], f)
    for frame, names, pos, vel in _joint_cases():
        msg = JointState()
        msg.header.frame_id = frame
        msg.header.stamp.sec, msg.header.stamp.nanosec = 7, 99
        msg.name, msg.position, msg.velocity = list(names), [float(v) for v in pos], [float(v) for v in vel]
        msg.effort = [1.0] * len(names)
        got = cdr.decode_joint_state(serialize_message(msg))
        assert got[0] == 7_000_000_099 and got[1] == names and _same(got[2], pos) and _same(got[3], vel)


def test_big_endian_decodes_and_is_rewritten_in_its_byte_order():
    for frame, stamp, w, f in _imu_cases():
        raw = bytes(m.TYPESTORE.serialize_cdr(m.imu_msg(stamp, w, f, frame), m.IMU, little_endian=False))
        assert raw[1] == 0  # big-endian encapsulation
        got = cdr.decode_imu(raw)
        assert got[0] == stamp and got[1] == frame and _same(got[2], w) and _same(got[3], f)
        q, cov = RNG.normal(size=4), RNG.normal(size=9)
        out = m.deserialize(cdr.imu_with_orientation(raw, q, cov), m.IMU)
        assert [out.orientation.x, out.orientation.y, out.orientation.z, out.orientation.w] == q.tolist()
        assert out.orientation_covariance.tolist() == cov.tolist() and out.header.frame_id == frame
    for frame, names, pos, vel in _joint_cases():
        raw = bytes(m.TYPESTORE.serialize_cdr(m.joint_state_msg(99, names, pos, vel, frame), m.JOINT_STATE,
                                              little_endian=False))
        got = cdr.decode_joint_state(raw)
        assert got[0] == 99 and got[1] == names and _same(got[2], pos) and _same(got[3], vel)


def test_truncated_or_malformed_raises():
    imu = m.serialize(m.imu_msg(5, [1, 2, 3], [4, 5, 6], "imu_link"))
    for cut in range(0, len(imu)):
        short = imu[:cut]
        with pytest.raises(cdr.CdrError):
            cdr.decode_imu(short)
        with pytest.raises(cdr.CdrError):
            cdr.imu_with_orientation(short, [0, 0, 0, 1], [0] * 9)
    js = m.serialize(m.joint_state_msg(5, ["a", "turntable"], [1.0, 2.0], [0.1, 0.2]))
    for cut in range(4, len(js)):
        with pytest.raises(cdr.CdrError):
            cdr.decode_joint_state(js[:cut])
    bad = bytearray(js)
    bad[20:24] = (10**6).to_bytes(4, "little")  # name count far past the end
    with pytest.raises(cdr.CdrError):
        cdr.decode_joint_state(bytes(bad))
    no_nul = bytearray(imu)
    no_nul[16 + 8] = ord("x")  # the NUL of frame_id "imu_link" (its 8 characters start at byte 16)
    with pytest.raises(cdr.CdrError):
        cdr.decode_imu(bytes(no_nul))
    not_utf8 = imu.replace(b"imu_link", b"imu_l\xffnk")
    with pytest.raises(cdr.CdrError, match="UTF-8"):
        cdr.decode_imu(not_utf8)
    other = bytearray(imu)
    other[1] = 2  # a parameter-list encapsulation: not plain CDR
    with pytest.raises(cdr.CdrError, match="not plain CDR"):
        cdr.decode_imu(bytes(other))
