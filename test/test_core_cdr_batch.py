"""The batch decoders (core/cdr.py ``*_batch``, ``Ingest.add_cdr_batch``) and the plain-layout readers of
the reference attitude and fix give exactly what the per-message path gives: the same values, bit for
bit, and the same counts and rejection reasons when a batch mixes layouts, byte orders, malformed and
zero-stamped messages."""

from __future__ import annotations

import math

import numpy as np

from dov_align_ros.core import cdr
from dov_align_ros.core.ingest import Ingest
from dov_align_ros.offline import messages as m

RNG = np.random.default_rng(5)
T0 = 1_700_000_000_000_000_000


def _imu(k: int, frame: str = "imu_link") -> bytes:
    w, f = RNG.normal(size=3) * 1e-3, RNG.normal(size=3) + [0, 0, 9.8]
    if k == 7:
        w[0] = math.nan
    return m.serialize(m.imu_msg(T0 + k * 10_000_000, w, f, frame))


def _joint(k: int, names=("turntable",), frame: str = "") -> bytes:
    pos = [0.001 * k + j for j in range(len(names))]
    return m.serialize(m.joint_state_msg(T0 + k * 10_000_000, list(names), pos, [0.1] * len(names), frame))


def _big_endian_imu(k: int) -> bytes:
    """An Imu in big-endian plain CDR (the bytes rewritten field by field)."""
    le = _imu(k, "be")
    stamp, frame, w, f = cdr.decode_imu(le)
    import struct
    n = len(frame) + 1
    out = bytearray(len(le))
    out[1] = 0
    struct.pack_into(">iII", out, 4, stamp // 1_000_000_000, stamp % 1_000_000_000, n)
    out[16:16 + n] = frame.encode() + b"\0"
    base = 4 + ((12 + n + 7) & ~7)
    struct.pack_into(">4d", out, base, 0, 0, 0, 1)
    struct.pack_into(">3d", out, base + 104, *w)
    struct.pack_into(">3d", out, base + 200, *f)
    return bytes(out)


def _batch():
    """(datas, is_imu): mostly one layout, with other frames, names, byte order, garbage and zero stamps."""
    datas, kinds = [], []
    for k in range(400):
        datas.append(_imu(k, "imu_link" if k % 97 else "other"))
        kinds.append(True)
        names = ("turntable",) if k % 53 else ("a", "turntable")
        datas.append(_joint(k, names))
        kinds.append(False)
        if k % 61 == 5:
            datas.append(_imu(k)[:100])  # truncated
            kinds.append(True)
            datas.append(b"\x00\x07" + _joint(k)[2:])  # another encapsulation
            kinds.append(False)
        if k == 30:
            datas.append(_big_endian_imu(k))
            kinds.append(True)
        if k == 40:
            datas.append(m.serialize(m.imu_msg(0, [0, 0, 0], [0, 0, 9.8])))
            kinds.append(True)
    return datas, kinds


def test_imu_batch_is_the_per_message_decode():
    datas = [_imu(k, "f" * (k % 3 + 1) if k % 5 == 0 else "imu") for k in range(50)] + [b"\x00\x01\x00"]
    fit, st, frame, w, f = cdr.decode_imu_batch(datas)
    assert 0 < fit.sum() < len(datas) - 1
    j = 0
    for k, data in enumerate(datas):
        if fit[k]:
            got = (int(st[j]), frame, tuple(w[j].tolist()), tuple(f[j].tolist()))
            want = cdr.decode_imu(data)
            assert got[:2] == want[:2]
            assert np.array_equal(np.array(got[2:]), np.array(want[2:]), equal_nan=True)
            j += 1
    assert j == len(st)


def test_joint_batch_is_the_per_message_decode():
    datas = [_joint(k, ("turntable",) if k % 4 else ("x", "turntable"), "f" * (k % 2)) for k in range(40)]
    fit, st, names, pos, vel = cdr.decode_joint_state_batch(datas)
    assert 0 < fit.sum() < len(datas)
    j = 0
    for k, data in enumerate(datas):
        if fit[k]:
            assert (int(st[j]), names, tuple(pos[j].tolist()), tuple(vel[j].tolist())) == \
                cdr.decode_joint_state(data)
            j += 1


def test_nothing_decodes():
    fit, st, *_ = cdr.decode_joint_state_batch([b"", b"\x00\x01\x00\x00"])
    assert not fit.any() and len(st) == 0


def test_ingest_batch_counts_and_samples_as_one_by_one():
    datas, kinds = _batch()
    recv = [T0 + 5 * k for k in range(len(datas))]
    one, batch = Ingest(), Ingest()
    for data, rv, is_imu in zip(datas, recv, kinds):
        (one.add_imu_cdr if is_imu else one.add_joint_cdr)(data, rv)
    for a in range(0, len(datas), 137):
        batch.add_cdr_batch(datas[a:a + 137], recv[a:a + 137], kinds[a:a + 137])
    assert one.counts.as_dict() == batch.counts.as_dict()
    assert one.counts.joint_rejected > 0 and one.counts.imu_messages > 400
    assert one.last_malformed == batch.last_malformed != ""
    r1, r2 = one.release(flush=True), batch.release(flush=True)
    assert len(r1) == len(r2)
    for x, y in zip(r1, r2):
        for name in ("stamp_ns", "omega_p", "f_p", "theta", "no_encoder", "uncovered", "lost",
                     "frame_change"):
            assert np.array_equal(getattr(x, name), getattr(y, name), equal_nan=True), name
        assert x.rejected == y.rejected and x.restart == y.restart
    assert sum(len(r) for r in r1) > 390


def test_reference_and_fix_readers_agree_with_rosbags():
    for frame in ("", "e", "enu", "gnss_link_0"):
        q = m.serialize(m.quaternion_stamped_msg(T0 + 3, [0.1, -0.2, 0.3, 0.9273618495495703], frame))
        fx = m.serialize(m.navsatfix_msg(T0 + 3, 45.5, -9.2, 120.25, frame))
        mq, mf = m.deserialize(q, m.QUATERNION_STAMPED), m.deserialize(fx, m.NAVSATFIX)
        assert cdr.decode_quaternion_stamped(q) == (T0 + 3, frame, (mq.quaternion.x, mq.quaternion.y,
                                                                    mq.quaternion.z, mq.quaternion.w))
        assert cdr.decode_navsatfix(fx) == (T0 + 3, frame, mf.status.status, mf.status.service,
                                            (mf.latitude, mf.longitude, mf.altitude))
        for bad in (q[:-9], q + b"\0" * 8, fx[:-2]):
            try:
                (cdr.decode_quaternion_stamped if len(bad) < 90 and bad[:20] == q[:20]
                 else cdr.decode_navsatfix)(bad)
            except cdr.CdrError:
                continue
            raise AssertionError(f"accepted {len(bad)} bytes")


def _plain_stream(n: int):
    """(datas, is_imu, recv): both streams at 100 Hz, the table turning through many wraps of the raw
    angle (with a rest and a rate change), and a few irregular messages: a duplicate, a stamp back, a
    forward jump, a zero stamp, a non-finite angle, a joint of another name, an Imu cut short."""
    datas, kinds = [], []
    rate = 0.9
    theta = 0.0
    for k in range(n):
        t = T0 + k * 10_000_000 + 37 * (k % 3)
        w, f = RNG.normal(size=3) * 1e-3, RNG.normal(size=3) + [0, 0, 9.8]
        stamp = t
        if k == 1203:
            stamp = T0 + 1202 * 10_000_000 + 37 * (1202 % 3)  # duplicate
        elif k == 1500:
            stamp = t - 200_000_000  # back: out_of_order
        elif k == 1800:
            stamp = t + 3_000_000_000  # forward jump (an outlier)
        elif k == 2100:
            stamp = 0
        frame = "imu_b" if 1412 <= k < 2428 else "imu_link"  # changes where a batch begins (below)
        imu = m.serialize(m.imu_msg(stamp, w, f, frame))
        datas.append(imu if k != 2400 else imu[:90])
        kinds.append(True)
        if 600 <= k < 900:
            rate = 0.0
        elif k >= 900:
            rate = -2.1
        theta += rate * 0.01
        raw = math.remainder(theta, 2 * math.pi)
        if k == 1300:
            raw = math.nan
        names, pos = (["turntable"], [raw]) if k != 1700 else (["a", "b"], [raw, 0.0])
        datas.append(m.serialize(m.joint_state_msg(t + 1_000_000, names, pos, [rate] * len(pos), "")))
        kinds.append(False)
    recv = [T0 + 5 * k for k in range(len(datas))]
    return datas, kinds, recv


def test_ingest_plain_batches_fast_path_is_one_by_one(monkeypatch):
    """Plain batches take the batch path (``Ingest._imu_plain``, ``_joint_plain``), the irregular ones the
    per-message path; the state, counts and released samples are those of one message at a time."""
    datas, kinds, recv = _plain_stream(3000)
    one, batch = Ingest(), Ingest()
    taken = {"imu": 0, "joint": 0}
    imu_plain, joint_plain = Ingest._imu_plain, Ingest._joint_plain

    def count_imu(self, *a):
        taken["imu"] += 1
        return imu_plain(self, *a)

    def count_joint(self, *a):
        taken["joint"] += 1
        return joint_plain(self, *a)

    monkeypatch.setattr(Ingest, "_imu_plain", count_imu)
    monkeypatch.setattr(Ingest, "_joint_plain", count_joint)
    r1, r2 = [], []
    a, size = 0, 1
    while a < len(datas):
        b = min(len(datas), a + size)
        for k in range(a, b):
            (one.add_imu_cdr if kinds[k] else one.add_joint_cdr)(datas[k], recv[k])
        batch.add_cdr_batch(datas[a:b], recv[a:b], kinds[a:b])
        r1 += one.release()
        r2 += batch.release()
        a, size = b, size % 97 + 13
    r1 += one.release(flush=True)
    r2 += batch.release(flush=True)
    assert taken["imu"] > 20 and taken["joint"] > 20
    assert one.counts.as_dict() == batch.counts.as_dict()
    assert sum(int(r.frame_change.sum()) for r in r1) == 2
    assert set(one.counts.joint_rejected_by_reason) == {"nonfinite", "joint_name"}
    assert {why for r in r1 for rej in r.rejected for why in rej} >= {"duplicate", "malformed", "zero_stamp"}
    assert one.last_malformed == batch.last_malformed
    for name in ("t", "theta", "first"):
        assert [getattr(x, name) for x in one._tracks] == [getattr(x, name) for x in batch._tracks]
    assert (one.frame, one._last_imu, one.nominal_ns, one._imu_seq.last, one._joint_seq.last) == \
        (batch.frame, batch._last_imu, batch.nominal_ns, batch._imu_seq.last, batch._joint_seq.last)
    assert len(r1) == len(r2) and sum(len(r) for r in r1) > 2900
    for x, y in zip(r1, r2):
        for name in ("stamp_ns", "omega_p", "f_p", "theta", "no_encoder", "uncovered", "lost",
                     "frame_change"):
            assert np.array_equal(getattr(x, name), getattr(y, name), equal_nan=True), name
        assert x.rejected == y.rejected and x.restart == y.restart and x.payload == y.payload
