"""The ingest front end and the integrity checks (core.ingest, core.screen, core.checks, core.health),
driven through core.stream as the node and replay drive them.

Property: the result depends on the messages, not on how the two streams interleave or lag. Fault
matrix: each fault is counted, and the result is right (within 1" or 4 sigma) or marked invalid; the
single-sample faults must give the right result.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dov_align_ros.core.config import AlignmentConfig
from dov_align_ros.core.health import ERROR, OK, WARN, status_level
from dov_align_ros.core.ingest import CONFIRM_SAMPLES, Ingest, StampSequence, pick_joint
from dov_align_ros.core.stream import AlignmentStream
from dov_align_ros.core.units import ARCSEC
from support import feed_stream, sample_events, short_sim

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
    events = []
    for s, k in order or interleave(len(b), None, 0):
        t = int(b.stamp_ns[k])
        if s == "j":
            msg = (t, float(b.theta[k])) if joint is None else joint(k, t, float(b.theta[k]))
            events.append(None if msg is None else ("j", msg[0], list(names), [msg[1]]))
        else:
            msg = (t, b.omega_p[k].tolist(), b.f_p[k].tolist()) if imu is None else \
                imu(k, t, b.omega_p[k].tolist(), b.f_p[k].tolist())
            events.append(None if msg is None else ("i", *msg, "imu_link"))
    return feed_stream(stream_at_truth(sim, cfg), events, process_every).finish()


def stream_at_truth(sim, cfg=CFG):
    st = AlignmentStream(cfg)
    st.set_site(sim.truth.lat_deg, sim.truth.lon_deg, sim.truth.h_m)
    st.set_reference(sim.truth.q_bn_xyzw)
    return st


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
    assert clean.checks["gyro_encoder_bad"] == 0 and clean.checks["held"] == 0
    assert 0.5 < clean.checks["lsq_chi2_dof"] < 1.5
    # a 30 s fine alignment leaves the Kalman DOV short of its own sigma: then WARN naming it, lsq published
    assert status_level(clean)[0] == (WARN if clean.estimator_reasons else OK)
    assert set(clean.estimator_reasons) <= {"kalman"}


@pytest.mark.parametrize("seed", [pytest.param(1, marks=pytest.mark.slow),
                                  pytest.param(2, marks=pytest.mark.slow), 3, 4])
def test_any_interleaving_and_lag_gives_bit_identical_numbers(clean, sim, samples, seed):
    # lags up to 150 messages (1.5 s of data, below the 2 s turntable timeout), random process() calls
    res = feed(sim, samples, interleave(len(samples), seed, 150), process_every=[1, 13, 500, 5000][seed - 1])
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


def test_one_accelerometer_spike_is_rejected_and_harmless(clean, sim, samples):
    def spike(k, t, w, f):
        if k == 3990:  # inside the alignment (it ends with sample 3999, at 39.99 s)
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
    assert res.checks["lost"] == len([k for k in lost if 50 < k < 4000])
    assert right_or_invalid(res, sim) and res.valid


def test_duplicates_and_out_of_order_are_counted(clean, sim, samples):
    order = interleave(len(samples), None, 0)
    order = order[:7900] + [("i", 3940), ("i", 3945)] + order[7900:]  # a duplicate and a late one
    res = feed(sim, samples, order)
    reasons = res.stats.rejected_by_reason
    assert reasons.get("duplicate", 0) + reasons.get("out_of_order", 0) == 2
    assert res.dov == clean.dov


def test_turning_table_without_joint_topic_is_invalid(sim, samples):
    res = feed(sim, samples, joint=lambda k, t, th: None)
    assert res.checks["no_encoder"] > 0 and not res.valid
    assert any("gyro and encoder" in r for r in res.invalid_reasons)
    assert status_level(res)[0] == ERROR


def test_joint_stream_that_stops_spoils_lsq(sim, samples):
    res = feed(sim, samples, joint=lambda k, t, th: (t, th) if k < 2500 else None)
    assert res.checks["held"] > 0 and "lsq" in res.estimator_reasons
    right_or_invalid(res, sim)
    assert not res.valid or res.dov_primary != "lsq"


def test_wrong_joint_name_is_invalid(sim, samples):
    res = feed(sim, samples, names=("a", "b"), joint=lambda k, t, th: (t, th))
    assert res.checks["no_encoder"] > 0 and not res.valid


def test_stale_encoder_angle_is_invalid(sim, samples):
    # the encoder keeps publishing, but the angle is frozen while the table turns
    res = feed(sim, samples, joint=lambda k, t, th: (t, th if k < 2500 else 0.7))
    assert not res.valid or res.dov_primary != "lsq"
    assert "lsq" in res.estimator_reasons


def test_frame_id_mixing_is_invalid(sim, samples):
    events = [e[:4] + ("imu_a" if i % 4 == 3 else "imu_b",) if e[0] == "i" else e
              for i, e in enumerate(sample_events(samples))]  # IMU k is event 2k + 1: "imu_a" for odd k
    res = feed_stream(stream_at_truth(sim), events).finish()
    assert res.checks["frame_changes"] > 1000 and not res.valid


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
