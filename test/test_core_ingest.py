"""The ingest front end and the integrity checks (core.ingest, core.screen, core.checks, core.health),
driven through core.stream as the node and replay drive them.

Property: the result depends on the messages, not on how the two streams interleave or lag (up to
turntable_timeout_s of stamps here; live, the node adds a wall-clock margin). Fault matrix: each fault is
counted, and the result is right (within 1" or 4 sigma) or marked invalid; the single-sample faults, and
streams that start apart or pause up to 10 s, must give a valid, right result.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dov_align_ros.core.config import AlignmentConfig
from dov_align_ros.core.health import ERROR, OK, WARN, status_level
from dov_align_ros.core.ingest import (
    CONFIRM_SAMPLES,
    EPOCH_RESTART,
    TURNTABLE_STARTED,
    Counts,
    Ingest,
    StampSequence,
    pick_joint,
)
from dov_align_ros.core.stream import AlignmentStream
from dov_align_ros.core.units import ARCSEC
from support import short_sim

CFG = AlignmentConfig().replace(coarse_s=20.0, fine_s=30.0, reuse_s=10.0)


@pytest.fixture(scope="module")
def sim():
    return short_sim(duration_s=60.0, rest_s=10.0, move_deg=720.0, move_s=50.0)


@pytest.fixture(scope="module")
def samples(sim):
    return sim.all_samples()


def interleave(n: int, seed: int | None, max_lag: int):
    """An arrival order of n joint and n IMU messages, each stream in its own order; ``seed`` None:
    joint k then IMU k. The two streams never lag each other by more than ``max_lag`` messages."""
    if seed is None:
        return [(s, k) for k in range(n) for s in ("j", "i")]
    rng = np.random.default_rng(seed)
    idx, order = {"j": 0, "i": 0}, []
    while idx["j"] < n or idx["i"] < n:
        s = "j" if rng.random() < 0.5 else "i"
        o = "i" if s == "j" else "j"
        if idx[s] >= n or (idx[o] < n and idx[s] + 1 - idx[o] > max_lag):
            s = o
        order.append((s, idx[s]))
        idx[s] += 1
    return order


def feed(sim, b, order=None, process_every: int = 37, imu=None, joint=None, cfg=CFG, names=("turntable",)):
    """Run the stream over the samples in ``order``; ``imu(k, t, w, f)`` / ``joint(k, t, th)`` may
    rewrite a message (return None to drop it)."""
    st = AlignmentStream(cfg)
    tr = sim.truth
    st.set_site(tr.lat_deg, tr.lon_deg, tr.h_m)
    st.set_reference(tr.q_bn_xyzw)
    n = len(b)
    for i, (s, k) in enumerate(order or interleave(n, None, 0)):
        t = int(b.stamp_ns[k])
        if s == "j":
            msg = (t, float(b.theta[k])) if joint is None else joint(k, t, float(b.theta[k]))
            if msg is not None:
                st.add_joint(msg[0], list(names), [msg[1]])
        else:
            msg = (t, b.omega_p[k].tolist(), b.f_p[k].tolist()) if imu is None else \
                imu(k, t, b.omega_p[k].tolist(), b.f_p[k].tolist())
            if msg is not None:
                st.add_imu(msg[0], msg[1], msg[2], "imu_link")
        if i % process_every == 0:
            st.process()
    return st.finish()


@pytest.fixture(scope="module")
def clean(sim, samples):
    return feed(sim, samples)


def dov_err_arcsec(res, sim, name=None):
    est = res.dov[name or res.dov_primary]
    return ((est.eta_rad - sim.truth.eta_rad) / ARCSEC, (est.xi_rad - sim.truth.xi_rad) / ARCSEC,
            est.eta_sigma_rad / ARCSEC, est.xi_sigma_rad / ARCSEC)


def right_or_invalid(res, sim):
    """Never wrong and valid: a valid result's published DOV is within 1" or 4 sigma of the truth."""
    if not res.valid:
        assert res.invalid_reasons, "invalid without a reason"
        return False
    de, dx, se, sx = dov_err_arcsec(res, sim)
    assert abs(de) < max(1.0, 4 * se) and abs(dx) < max(1.0, 4 * sx), (de, dx, se, sx)
    return True


def test_clean_run_is_valid_and_right(clean, sim):
    assert clean.valid and clean.dov_primary == "lsq", clean.invalid_reasons
    assert right_or_invalid(clean, sim)
    assert clean.checks["gyro_encoder_bad"] == 0
    c = clean.stats
    assert (c.uncovered, c.no_encoder, c.lost, c.gaps, c.rejected, c.restarts, c.epochs) == (0,) * 7
    assert (c.imu_messages, c.joint_messages, c.used) == (6000, 6000, 4000)  # used: 0 .. 39.99 s
    assert 0.5 < clean.checks["lsq_chi2_dof"] < 1.5
    # a 30 s fine alignment leaves the Kalman DOV short of its own sigma: then WARN naming it, lsq published
    assert status_level(clean)[0] == (WARN if clean.estimator_reasons else OK)
    assert set(clean.estimator_reasons) <= {"kalman"}


@pytest.mark.parametrize("seed, lag", [
    pytest.param(1, 150, marks=pytest.mark.slow), pytest.param(2, 150, marks=pytest.mark.slow),
    (3, 150), (4, 150), (5, 1100)])
def test_any_interleaving_and_lag_gives_bit_identical_numbers(clean, sim, samples, seed, lag):
    # lags up to 1100 messages (11 s of data, below the 12 s turntable timeout), random process() calls
    res = feed(sim, samples, interleave(len(samples), seed, lag),
               process_every=[1, 13, 500, 5000, 77][seed - 1])
    assert res.dov == clean.dov
    assert np.array_equal(res.q_bn_xyzw, clean.q_bn_xyzw)
    assert res.stats == clean.stats and res.checks == clean.checks
    assert (res.valid, res.invalid_reasons, res.estimator_reasons) == \
        (clean.valid, clean.invalid_reasons, clean.estimator_reasons)


def test_stamp_sequence_rejects_single_jumps_and_confirms_sustained_ones():
    seq = StampSequence(max_gap_ns=5 * 10**9)
    assert seq.offer(100, "a")[0] == "accept"
    assert seq.offer(100, "dup")[2] == ["duplicate"]
    assert seq.offer(50, "late")[0] == "pending"
    act, items, why = seq.offer(200, "b")
    assert act == "accept" and why == ["out_of_order"]
    assert seq.offer(200 + 10**11, "future")[0] == "pending"  # 100 s ahead: a candidate
    assert seq.offer(300, "c")[2] == ["stamp_outlier"]
    # a loop: CONFIRM_SAMPLES consistent stamps far back make a new epoch
    for k in range(CONFIRM_SAMPLES - 1):
        assert seq.offer(10 + k, k)[0] == "pending"
    act, items, _ = seq.offer(10 + CONFIRM_SAMPLES - 1, "last")
    assert act == "epoch" and len(items) == CONFIRM_SAMPLES
    # a long gap forward (a stalled or paused stream): confirmed the same way, but the same epoch
    t = 10 + CONFIRM_SAMPLES - 1 + 6 * 10**9
    for k in range(CONFIRM_SAMPLES - 1):
        assert seq.offer(t + k, k)[0] == "pending"
    act, items, _ = seq.offer(t + CONFIRM_SAMPLES - 1, "last")
    assert act == "gap" and len(items) == CONFIRM_SAMPLES


def test_joint_selection():
    assert pick_joint(["turntable"], [1.5], "turntable") == (1.5, "")
    assert pick_joint(["a", "turntable"], [1.0, 2.0], "turntable") == (2.0, "")
    assert pick_joint(["table"], [0.5], "turntable") == (0.5, "")  # one joint: used, whatever its name
    assert pick_joint([], [0.5], "turntable") == (0.5, "")
    assert pick_joint(["a", "b"], [1.0, 2.0], "turntable") == (None, "joint_name")
    assert pick_joint(["turntable"], [], "turntable") == (None, "no_position")
    assert pick_joint(["turntable"], [math.nan], "turntable") == (None, "nonfinite")


def test_unwrap_survives_a_gap_longer_than_half_a_turn():
    ing = Ingest()
    rate = 1.0  # rad/s; 4 s without encoder samples = 229 deg
    for k in range(20):
        ing.add_joint(k * 10**8, ["turntable"], [math.remainder(rate * k * 0.1, 2 * math.pi)])
    t = 60 * 10**8
    ing.add_joint(t, ["turntable"], [math.remainder(rate * 6.0, 2 * math.pi)])
    assert ing._tracks[0].theta[-1] == pytest.approx(6.0)


# ---------------------------------------------------------------------------------------- fault matrix
def test_one_back_jumped_imu_stamp_is_rejected_and_harmless(clean, sim, samples):
    res = feed(sim, samples, imu=lambda k, t, w, f: (t - 100 * 10**9 if k == 3000 else t, w, f))
    assert res.stats.rejected_by_reason.get("stamp_outlier") == 1 and res.stats.restarts == 0
    assert right_or_invalid(res, sim) and res.valid


@pytest.mark.slow
def test_one_accelerometer_spike_is_rejected_and_harmless(clean, sim, samples):
    def spike(k, t, w, f):
        if k == 3000:
            f = [f[0], f[1] + 22.5, f[2]]
        return t, w, f
    res = feed(sim, samples, imu=spike)
    assert res.stats.rejected_by_reason.get("outlier_accel") == 1
    assert right_or_invalid(res, sim) and res.valid
    assert abs(dov_err_arcsec(res, sim)[1] - dov_err_arcsec(clean, sim)[1]) < 0.05


def test_fifty_large_spikes_and_gyro_spikes_are_rejected(sim, samples):
    rng = np.random.default_rng(5)
    hit = set(rng.choice(np.arange(500, 3900), 50, replace=False).tolist())  # before the end (40 s)

    def spikes(k, t, w, f):
        if k in hit:
            return t, [w[0], w[1], w[2] + 0.5], [f[0] + 150.0, f[1], f[2]]
        return t, w, f
    res = feed(sim, samples, imu=spikes)
    assert res.stats.rejected_by_reason.get("outlier_accel", 0) + \
        res.stats.rejected_by_reason.get("outlier_gyro", 0) == 50
    assert right_or_invalid(res, sim) and res.valid


def test_ten_percent_random_loss_is_counted_and_right(sim, samples):
    rng = np.random.default_rng(9)
    lost = set(np.flatnonzero(rng.random(len(samples)) < 0.10).tolist())
    res = feed(sim, samples, imu=lambda k, t, w, f: None if k in lost and k > 50 else (t, w, f))
    # counted up to the end of the alignment (40 s: sample 4000)
    assert res.stats.lost == len([k for k in lost if 50 < k < 4000])
    assert res.stats.gaps > 300  # the holes the strapdown bridges
    assert right_or_invalid(res, sim) and res.valid


def test_duplicates_and_out_of_order_are_counted(clean, sim, samples):
    order = interleave(len(samples), None, 0)
    order = order[:7000] + [("i", 3490), ("i", 3495)] + order[7000:]  # a duplicate and a late one
    res = feed(sim, samples, order)
    reasons = res.stats.rejected_by_reason
    assert reasons.get("duplicate", 0) + reasons.get("out_of_order", 0) == 2
    assert res.dov == clean.dov


def test_turning_table_without_joint_topic_is_invalid(sim, samples):
    res = feed(sim, samples, joint=lambda k, t, th: None)
    assert res.stats.no_encoder == res.stats.used + res.stats.rejected and not res.valid
    assert any("gyro and encoder" in r for r in res.invalid_reasons)
    assert status_level(res)[0] == ERROR


@pytest.mark.slow
def test_joint_stream_that_stops_leaves_the_rest_without_angle(sim, samples):
    # the samples after the last turntable sample have no angle: not used (never a held angle), counted up
    # to the end of data (the alignment never got them); here most of the run: invalid by coverage
    res = feed(sim, samples, joint=lambda k, t, th: (t, th) if k < 2500 else None)
    assert res.stats.uncovered == len(samples) - 2500 and res.stats.used == 2500
    assert res.checks["gyro_encoder_bad"] == 0 and "lsq" not in res.estimator_reasons
    assert not res.valid and "without a turntable angle" in res.invalid_reasons[0]
    # stopping near the end of the alignment (at 38 s of 40 s): valid and right
    late = feed(sim, samples, joint=lambda k, t, th: (t, th) if k < 3800 else None)
    assert late.stats.uncovered == len(samples) - 3800 and right_or_invalid(late, sim) and late.valid


def test_wrong_joint_name_is_invalid(sim, samples):
    res = feed(sim, samples, names=("a", "b"), joint=lambda k, t, th: (t, th))
    assert res.stats.no_encoder > 0 and not res.valid
    assert res.stats.joint_rejected_by_reason == {"joint_name": len(samples)}


def test_stale_encoder_angle_is_invalid(sim, samples):
    # the encoder keeps publishing, but the angle is frozen while the table turns
    res = feed(sim, samples, joint=lambda k, t, th: (t, th if k < 2500 else 0.7))
    assert not res.valid or res.dov_primary != "lsq"
    assert "lsq" in res.estimator_reasons


def test_frame_id_mixing_is_invalid(sim, samples):
    st = AlignmentStream(CFG)
    st.set_site(sim.truth.lat_deg, sim.truth.lon_deg, sim.truth.h_m)
    st.set_reference(sim.truth.q_bn_xyzw)
    for k, t in enumerate(samples.stamp_ns.tolist()):
        st.add_joint(t, ["turntable"], [float(samples.theta[k])])
        st.add_imu(t, samples.omega_p[k].tolist(), samples.f_p[k].tolist(), "imu_a" if k % 2 else "imu_b")
    res = st.finish()
    assert res.stats.frame_changes > 1000 and not res.valid


def test_all_identical_stamps_are_invalid_not_nan(sim, samples):
    res = feed(sim, samples, imu=lambda k, t, w, f: (int(samples.stamp_ns[0]), w, f),
               joint=lambda k, t, th: (int(samples.stamp_ns[0]), th))
    assert not res.valid and "no attitude yet" in res.invalid_reasons


@pytest.mark.slow
def test_a_bag_loop_restarts_and_pairs_the_right_loop(clean, sim, samples):
    n = len(samples)
    order = interleave(n, None, 0)
    looped = order + [(s, k) for s, k in order[: 2 * (n // 2)]]  # the first half again, same stamps
    res = feed(sim, samples, looped)
    assert res.stats.restarts == 1
    assert res.checks["gyro_encoder_bad"] == 0  # joints of the new loop paired with the new loop
    # the same loop with the two streams lagging each other (up to 150 messages) gives the same result
    joints = [e for e in looped if e[0] == "j"]
    imus = [e for e in looped if e[0] == "i"]
    for seed in (1, 2):
        rng = np.random.default_rng(seed)
        a, b, lagged = 0, 0, []
        while a < len(joints) or b < len(imus):
            take_j = b >= len(imus) or (a < len(joints) and (rng.random() < 0.5 or b - a > 150)
                                        and a - b <= 150)
            if take_j:
                lagged.append(joints[a])
                a += 1
            else:
                lagged.append(imus[b])
                b += 1
        got = feed(sim, samples, lagged, process_every=[7, 300][seed - 1])
        assert got.dov == res.dov and got.stats == res.stats and got.checks == res.checks


# ---------------------------------------------------------------------- streams that start apart or pause
def _t(samples, s: float) -> int:
    return int(samples.stamp_ns[0]) + int(round(s * 1e9))


@pytest.mark.slow
@pytest.mark.parametrize("late_s", [2.3, 10.0])
def test_turntable_starting_late_drops_only_its_first_seconds(clean, sim, samples, late_s):
    """Two drivers started apart: the IMU samples before the first turntable sample have no angle (not
    used, counted); the alignment starts at the turntable's first stamp, exactly as when the IMU is the
    one that starts late."""
    t1 = _t(samples, late_s)
    res = feed(sim, samples, joint=lambda k, t, th: (t, th) if t >= t1 else None)
    n_before = int(np.count_nonzero(samples.stamp_ns < t1))
    assert res.stats.uncovered == n_before and res.stats.restarts == 0 and res.stats.no_encoder == 0
    assert right_or_invalid(res, sim) and res.valid
    imu_late = feed(sim, samples, imu=lambda k, t, w, f: (t, w, f) if t >= t1 else None)
    assert imu_late.dov == res.dov and imu_late.stats.used == res.stats.used


@pytest.mark.slow
def test_turntable_starting_later_than_the_timeout_restarts_after_the_static_part(sim, samples):
    t1 = _t(samples, 15.0)  # beyond turntable_timeout_s (12 s): the first samples were taken as static
    res = feed(sim, samples, joint=lambda k, t, th: (t, th) if t >= t1 else None)
    assert res.stats.restarts == 1 and res.stats.no_encoder == 0
    # the new alignment begins after the static samples: the 12 s before the turntable are counted in it
    assert res.stats.uncovered == int(np.count_nonzero((samples.stamp_ns >= t1 - 12 * 10**9)
                                                        & (samples.stamp_ns < t1)))
    assert right_or_invalid(res, sim) and res.valid


@pytest.mark.parametrize("pause_s", [2.0, 10.0])
def test_turntable_pause_up_to_the_timeout_is_interpolated(clean, sim, samples, pause_s):
    """A turntable stream that pauses (its messages lost) at constant rate: the angle is interpolated
    across the pause, the gyro/encoder check confirms it; the same numbers as without the pause."""
    a, b = _t(samples, 25.0), _t(samples, 25.0 + pause_s)
    res = feed(sim, samples, joint=lambda k, t, th: None if a <= t < b else (t, th))
    assert res.stats.uncovered == 0 and res.checks["gyro_encoder_bad"] == 0
    assert res.valid and res.stats.used == clean.stats.used
    for name, est in res.dov.items():
        ref = clean.dov[name]
        assert abs(est.eta_rad - ref.eta_rad) < 1e-6 * ARCSEC and abs(est.xi_rad - ref.xi_rad) < 1e-6 * ARCSEC


def test_turntable_pause_longer_than_the_timeout_leaves_those_samples_out(sim, samples):
    a, b = _t(samples, 20.0), _t(samples, 34.0)  # 14 s: its samples have no angle, a gap > max_gap_s
    res = feed(sim, samples, joint=lambda k, t, th: None if a <= t < b else (t, th))
    assert res.stats.restarts == 1  # the samples used on either side are 14 s apart: a new alignment
    # the seconds without angle are counted in the alignment that follows them (as lost IMU samples are)
    assert res.stats.uncovered == int(np.count_nonzero((samples.stamp_ns >= a) & (samples.stamp_ns < b)))
    assert right_or_invalid(res, sim) and res.valid


@pytest.mark.parametrize("pause_s", [3.0, 10.0])
def test_imu_pause_is_counted_and_right(clean, sim, samples, pause_s):
    """The IMU stream pauses (messages lost): up to max_gap_s bridged, longer a new alignment after it;
    the lost samples are counted in the alignment that follows them."""
    a, b = _t(samples, 25.0), _t(samples, 25.0 + pause_s)
    res = feed(sim, samples, imu=lambda k, t, w, f: None if a <= t < b else (t, w, f))
    n_lost = int(np.count_nonzero((samples.stamp_ns >= a) & (samples.stamp_ns < b)))
    assert res.stats.lost == n_lost
    assert res.stats.restarts == (1 if pause_s > CFG.max_gap_s else 0)
    assert right_or_invalid(res, sim) and res.valid


@pytest.mark.slow
def test_stall_losses_in_both_streams_keep_them_paired(clean, sim, samples):
    """A stalled node loses a different span of each stream (histories overflow differently): no epoch,
    no held angle, the same result for any interleaving (before: the IMU stream got a second epoch and
    the turntable stream none, so the rest of the run went unpaired)."""
    ia, ib, ja, jb = _t(samples, 20.0), _t(samples, 26.5), _t(samples, 21.0), _t(samples, 25.0)
    kw = dict(imu=lambda k, t, w, f: None if ia <= t < ib else (t, w, f),
              joint=lambda k, t, th: None if ja <= t < jb else (t, th))
    res = feed(sim, samples, **kw)
    assert res.stats.epochs == 0 and res.stats.restarts == 1 and res.stats.uncovered == 0
    assert right_or_invalid(res, sim) and res.valid
    for seed in (1, 2):
        got = feed(sim, samples, interleave(len(samples), seed, 400), process_every=[13, 900][seed - 1], **kw)
        assert got.dov == res.dov and got.stats == res.stats and got.checks == res.checks


# ---------------------------------------------------------------------- stamps and values
def test_zero_stamps_in_a_stamped_stream_are_rejected(clean, sim, samples):
    res = feed(sim, samples, imu=lambda k, t, w, f: (0 if 2000 <= k < 2100 else t, w, f))
    assert res.stats.rejected_by_reason == {"zero_stamp": 100} and res.stats.lost == 100
    assert res.stats.zero_stamps == 0 and res.stats.epochs == 0 and res.stats.restarts == 0
    assert right_or_invalid(res, sim) and res.valid


def test_a_stream_without_stamps_takes_the_receive_time(clean, sim, samples):
    st = AlignmentStream(CFG)
    st.set_site(sim.truth.lat_deg, sim.truth.lon_deg, sim.truth.h_m)
    st.set_reference(sim.truth.q_bn_xyzw)
    for k, t in enumerate(samples.stamp_ns.tolist()):
        st.add_joint(0, ["turntable"], [float(samples.theta[k])], recv_ns=t)
        st.add_imu(0, samples.omega_p[k].tolist(), samples.f_p[k].tolist(), "imu_link", recv_ns=t)
        if k % 500 == 0:
            st.process()
    res = st.finish()
    assert res.stats.zero_stamps == 2 * len(samples) and res.dov == clean.dov


@pytest.mark.slow
def test_nonfinite_and_saturated_samples_are_rejected_and_counted(clean, sim, samples):
    bad = {500: "w_nan", 700: "f_inf", 900: "w_sat", 1100: "f_sat", 1300: "w_nan"}

    def spoil(k, t, w, f):
        what = bad.get(k)
        if what == "w_nan":
            w = [w[0], math.nan, w[2]]
        elif what == "f_inf":
            f = [f[0], f[1], math.inf]
        elif what == "w_sat":
            w = [0.0, 0.0, 25.0]
        elif what == "f_sat":
            f = [0.0, 0.0, 200.0]
        return t, w, f
    res = feed(sim, samples, imu=spoil)
    assert res.stats.rejected_by_reason == {"nonfinite": 3, "saturated": 2}
    assert res.stats.lost == 0 and res.stats.gaps == 5  # each leaves a 20 ms step between samples used
    assert res.stats.used == clean.stats.used - 5
    assert right_or_invalid(res, sim) and res.valid
    assert all(math.isfinite(v) for d in res.dov.values() for v in (d.eta_rad, d.xi_rad))


def _msg_bytes(samples, k: int, frame: str = "imu_link", little_endian: bool = True):
    from dov_align_ros.offline import messages as m

    t = int(samples.stamp_ns[k])
    imu = m.TYPESTORE.serialize_cdr(m.imu_msg(t, samples.omega_p[k], samples.f_p[k], frame), m.IMU,
                                    little_endian=little_endian)
    js = m.TYPESTORE.serialize_cdr(m.joint_state_msg(t, ["turntable"], [float(samples.theta[k])]),
                                   m.JOINT_STATE, little_endian=little_endian)
    return bytes(imu), bytes(js)


def test_messages_that_do_not_decode_are_counted_and_dropped(clean, sim, samples):
    """The one decode path (core.cdr through the stream): a truncated Imu or JointState, a frame_id that
    is not UTF-8: counted (``malformed``) and dropped, the run goes on; big-endian CDR decodes."""
    st = AlignmentStream(CFG)
    st.set_site(sim.truth.lat_deg, sim.truth.lon_deg, sim.truth.h_m)
    st.set_reference(sim.truth.q_bn_xyzw)
    for k in range(len(samples)):
        imu, js = _msg_bytes(samples, k, little_endian=k % 7 != 3)
        if k == 1000:
            imu = imu[:-10]
        elif k == 1500:
            js = js[:30]
        elif k == 2000:
            imu = imu.replace(b"imu_link", b"imu_l\xffnk")
        st.add_joint_cdr(js, recv_ns=0)
        st.add_imu_cdr(imu, recv_ns=0)
        if k % 500 == 0:
            st.process()
    res = st.finish()
    c = res.stats
    assert c.rejected_by_reason == {"malformed": 2} and c.joint_rejected_by_reason == {"malformed": 1}
    assert c.imu_messages == c.joint_messages == len(samples) and c.lost == 2
    assert "UTF-8" in st.ingest.last_malformed or "truncated" in st.ingest.last_malformed
    assert right_or_invalid(res, sim) and res.valid
    assert abs(res.primary_dov.xi_rad - clean.primary_dov.xi_rad) < 0.05 * ARCSEC


def test_one_frame_id_change_mid_run_is_invalid(sim, samples):
    res = feed(sim, samples, imu=None, names=("turntable",)) if False else None
    st = AlignmentStream(CFG)
    st.set_site(sim.truth.lat_deg, sim.truth.lon_deg, sim.truth.h_m)
    st.set_reference(sim.truth.q_bn_xyzw)
    for k, t in enumerate(samples.stamp_ns.tolist()):
        st.add_joint(t, ["turntable"], [float(samples.theta[k])])
        st.add_imu(t, samples.omega_p[k].tolist(), samples.f_p[k].tolist(), "imu_a" if k < 3000 else "imu_b")
    res = st.finish()
    assert res.stats.frame_changes == 1 and not res.valid
    assert any("frame_id" in r for r in res.invalid_reasons)


def test_payload_travels_with_its_sample_through_a_loop(samples):
    """The node publishes imu/data from the bytes that came with each sample; a bag loop (the same stamps
    again) must not hand a sample the bytes of the other loop."""
    ing = Ingest(Counts())
    n = 3000
    got = []
    for loop in range(2):
        for k in range(n):
            t = int(samples.stamp_ns[k])
            ing.add_joint(t, ["turntable"], [float(samples.theta[k])])
            ing.add_imu(t, samples.omega_p[k], samples.f_p[k], "imu_link", payload=(loop, k))
            if k % 250 == 0:
                got += ing.release()
    got += ing.release(flush=True)
    pairs = [(p, int(t)) for r in got for p, t in zip(r.payload, r.stamp_ns)]
    assert len(pairs) == 2 * n
    assert all(int(samples.stamp_ns[k]) == t for (_, k), t in pairs)
    assert [p[0] for p, _ in pairs] == [0] * n + [1] * n
    assert [r.restart for r in got if r.restart] == [EPOCH_RESTART] and ing.counts.epochs == 1
    assert TURNTABLE_STARTED not in [r.restart for r in got]


@pytest.mark.parametrize("seed", range(6))
def test_the_turntable_unwrap_of_a_block_is_the_sample_by_sample_one(seed):
    """_JointTrack.extend (arrays where np.unwrap agrees, the loop from where it does not) gives every
    unwrapped angle of add() in turn, bit for bit: fast turns, wraps at +-pi, stamps repeated and going
    back, gaps of more than half a turn."""
    from dov_align_ros.core.ingest import _JointTrack

    rng = np.random.default_rng(seed)
    n = 3000
    dt = rng.choice([10_000_000, 0, -5_000_000, 400_000_000], size=n, p=[0.94, 0.02, 0.02, 0.02])
    t = 1_700_000_000_000_000_000 + np.cumsum(dt)
    rate = rng.choice([0.2, -3.0, 12.0, 30.0])
    true = rate * (t - t[0]) * 1e-9 + 1e-4 * rng.normal(size=n)
    raw = np.angle(np.exp(1j * true))
    one, many = _JointTrack(), _JointTrack()
    for tk, rk in zip(t.tolist(), raw.tolist()):
        one.add(tk, rk)
    for lo in range(0, n, 700):
        many.extend(t[lo:lo + 700].tolist(), raw[lo:lo + 700].tolist())
    assert many.t == one.t
    assert np.array_equal(np.array(many.theta), np.array(one.theta))
