"""Input checks (core.input_guard) and IMU / turntable pairing (core.turntable_sync)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dov_align_ros.core.input_guard import InputGuard, InputStats
from dov_align_ros.core.turntable_sync import TurntableSync

NS = 1_000_000_000
T0 = 1_700_000_000 * NS
DT = 10_000_000  # 100 Hz


def guard() -> InputGuard:
    return InputGuard(gyro_sat=20.0, accel_sat=160.0, gap_factor=1.5, max_gap_s=5.0)


def clean(n: int, start: int = T0):
    stamps = start + DT * np.arange(n, dtype=np.int64)
    w = np.tile([1e-5, 2e-5, 0.2], (n, 1))
    f = np.tile([0.1, 1.7, 9.6], (n, 1))
    th = 0.2 * np.arange(n) * 0.01
    return stamps, w, f, th


def run_guard(stamps, w, f, th, splits):
    """Feed blocks like the pipeline does (restart = reset and re-check the rest); return the
    concatenated decisions, restart positions and counters."""
    g, stats = guard(), InputStats()
    accept, restarts = np.zeros(len(stamps), dtype=bool), []
    for a, b in zip(splits[:-1], splits[1:]):
        k = a
        while k < b:
            v = g.check(stamps[k:b], w[k:b], f[k:b], None if th is None else th[k:b], stats)
            end = (b - k) if v.restart_at is None else v.restart_at
            accept[k:k + end] = v.accept[:end]
            if v.restart_at is None:
                break
            restarts.append(k + v.restart_at)
            stats.restarts += 1
            k += v.restart_at
    return accept, restarts, stats


def messy_stream():
    stamps, w, f, th = clean(3000)
    stamps = stamps.copy()
    w[100] = np.nan  # nonfinite gyro
    f[150, 2] = np.inf  # nonfinite accel
    th[160] = np.nan  # nonfinite angle
    w[200] = [0.0, 0.0, 25.0]  # gyro saturated (|w| > 20 rad/s)
    f[210] = [0.0, 0.0, 200.0]  # accel saturated
    stamps[300] = stamps[299]  # duplicate
    stamps[400] = stamps[399] - 3 * DT  # out of order by 40 ms
    stamps[500:] += 3 * DT  # gap: a 40 ms step (> 1.5 x 10 ms)
    stamps[700:] += 2 * DT  # another gap
    stamps[1000:] -= 2 * NS  # stamp jumps back 2 s: restart
    stamps[2000:] += 7 * NS  # gap of 7 s (> max_gap_s): restart
    return stamps, w, f, th


def test_each_rule_per_sample():
    stamps, w, f, th = messy_stream()
    accept, restarts, stats = run_guard(stamps, w, f, th, list(range(len(stamps) + 1)))
    rejected = set(np.flatnonzero(~accept).tolist())
    assert rejected == {100, 150, 160, 200, 210, 300, 400}
    assert stats.rejected_by_reason == {"nonfinite": 3, "saturated": 2, "duplicate": 1, "out_of_order": 1}
    assert stats.rejected == 7
    assert restarts == [1000, 2000]
    # Gaps: the two 40 ms steps (500, 700), plus the 20 ms holes each rejected sample leaves
    # (100, 150, 160, 200, 210, 300, 400: the next accepted step is 2 periods > 1.5): 9.
    assert stats.gaps == 9


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_vectorised_and_per_sample_paths_decide_the_same(seed):
    stamps, w, f, th = messy_stream()
    ref = run_guard(stamps, w, f, th, list(range(len(stamps) + 1)))  # per sample
    rng = np.random.default_rng(seed)
    cuts = np.unique(np.concatenate([[0, len(stamps)], rng.integers(1, len(stamps), 40)])).tolist()
    for splits in ([0, len(stamps)], cuts):
        accept, restarts, stats = run_guard(stamps, w, f, th, splits)
        np.testing.assert_array_equal(accept, ref[0])
        assert restarts == ref[1]
        assert stats == ref[2]


def test_clean_blocks_take_the_vectorised_path_and_count_gaps():
    stamps, w, f, th = clean(2000)
    stamps = stamps.copy()
    stamps[1500:] += 5 * DT  # one 60 ms step inside a clean block
    g, stats = guard(), InputStats()
    v = g.check(stamps[:1000], w[:1000], f[:1000], th[:1000], stats)  # learns the nominal period
    assert v.accept.all() and g.nominal_dt == pytest.approx(0.01)
    calls = []
    orig = g._check_each
    g._check_each = lambda *a: calls.append(1) or orig(*a)
    v = g.check(stamps[1000:], w[1000:], f[1000:], th[1000:], stats)
    assert v.accept.all() and v.restart_at is None
    assert calls == []  # vectorised
    assert stats.gaps == 1 and stats.rejected == 0


def test_theta_none_is_allowed():
    stamps, w, f, _ = clean(50)
    accept, restarts, stats = run_guard(stamps, w, f, None, [0, 50])
    assert accept.all() and not restarts and stats.rejected == 0


# ------------------------------------------------------------------------------------------ TurntableSync
def imu_block(t_s: np.ndarray):
    stamps = T0 + np.round(t_s * NS).astype(np.int64)  # int64 throughout: exact at the epoch
    w = np.column_stack([t_s, -t_s, np.ones_like(t_s)])
    f = np.column_stack([np.zeros_like(t_s), t_s, np.full_like(t_s, 9.8)])
    return stamps, w, f


def feed_interleaved(sync, t_imu, t_joint, theta_of):
    """Arrival order by stamp (IMU 100 Hz, joints 20 Hz); collects everything ready()."""
    out = []
    si, wi, fi = imu_block(t_imu)
    events = [(t, 0, k) for k, t in enumerate(t_imu)] + [(t, 1, k) for k, t in enumerate(t_joint)]
    for _, kind, k in sorted(events):
        if kind == 0:
            sync.add_imu(int(si[k]), wi[k], fi[k])
        else:
            sync.add_joint(int(T0 + round(t_joint[k] * NS)), theta_of(t_joint[k]))
        b = sync.ready()
        if b is not None:
            out.append(b)
    return out


# Stamps near a 1.7e9 s epoch are 1.7e18 ns, which float64 resolves to 256 ns only: interpolating on
# float(absolute stamp) would give angle errors up to rate * 128 ns (2.7e-8 rad at 12 deg/s; an early
# version of the sync did). Interpolating in stamps relative to a reference is exact to rounding.
EXACT = 1e-12  # rad


def test_interpolates_20hz_joint_stream_exactly_for_a_linear_angle():
    rate = 12 * math.pi / 180
    t_imu = np.arange(0, 500) * 0.01
    t_joint = np.arange(0, 101) * 0.05  # covers the IMU span
    sync = TurntableSync(expect_turntable=True)
    batches = feed_interleaved(sync, t_imu, t_joint, lambda t: 0.3 + rate * t)
    stamps = np.concatenate([b.stamp_ns for b in batches])
    theta = np.concatenate([b.theta for b in batches])
    np.testing.assert_array_equal(stamps, imu_block(t_imu)[0])  # all released, in order, once
    np.testing.assert_allclose(theta, 0.3 + rate * (stamps - T0) / NS, rtol=0, atol=EXACT)
    w = np.concatenate([b.omega_p for b in batches])
    np.testing.assert_array_equal(w, imu_block(t_imu)[1])  # rates carried unchanged
    assert sync.held == 0


def test_releases_only_covered_samples():
    sync = TurntableSync(expect_turntable=True, timeout_s=1.0)
    t_imu = np.arange(0, 100) * 0.01
    s, w, f = imu_block(t_imu)
    sync.add_imu(s, w, f)
    assert sync.ready() is None  # no joint sample yet, within the timeout
    sync.add_joint(T0, 0.0)
    sync.add_joint(T0 + NS // 2, 1.0)  # 0.5 s
    b = sync.ready()
    assert len(b) == 51 and b.stamp_ns[-1] == T0 + NS // 2  # stamps <= 0.5 s
    np.testing.assert_allclose(b.theta, t_imu[:51] * 2.0, rtol=0, atol=EXACT)
    assert sync.ready() is None
    sync.add_joint(T0 + NS, 2.0)
    b = sync.ready()
    assert len(b) == 49 and b.stamp_ns[0] == s[51]
    np.testing.assert_allclose(b.theta, t_imu[51:] * 2.0, rtol=0, atol=EXACT)


def test_unwraps_pi_wrapping():
    rate = 90 * math.pi / 180  # 4.5 deg per 20 Hz joint sample, several wraps in 10 s
    t_imu = np.arange(0, 1000) * 0.01
    t_joint = np.arange(0, 201) * 0.05

    def wrapped(t):
        a = 2.5 + rate * t
        return math.atan2(math.sin(a), math.cos(a))

    sync = TurntableSync(expect_turntable=True)
    batches = feed_interleaved(sync, t_imu, t_joint, wrapped)
    theta = np.concatenate([b.theta for b in batches])
    stamps = np.concatenate([b.stamp_ns for b in batches])
    truth = math.atan2(math.sin(2.5), math.cos(2.5)) + rate * (stamps - T0) / NS
    np.testing.assert_allclose(theta, truth, rtol=0, atol=EXACT)
    assert theta[-1] > 4 * math.pi  # really unwrapped


@pytest.mark.parametrize("readings, expected", [
    ([3.0, -3.0, -2.9], 2 * math.pi - 2.9),  # turning forwards through +pi
    ([-3.0, 3.0, 2.9], 2.9 - 2 * math.pi),  # turning backwards through -pi
])
def test_unwraps_both_directions(readings, expected):
    sync = TurntableSync(expect_turntable=True)
    for k, a in enumerate(readings):
        sync.add_joint(T0 + k * NS // 10, a)
    sync.add_imu(T0 + 2 * NS // 10, [0, 0, 0], [0, 0, 9.8])
    b = sync.ready()
    assert b.theta[0] == pytest.approx(expected, abs=1e-12)


def test_times_out_to_static_without_any_joint():
    sync = TurntableSync(expect_turntable=None, timeout_s=1.0)
    s, w, f = imu_block(np.arange(0, 50) * 0.01)
    sync.add_imu(s, w, f)
    assert sync.ready() is None  # 0.49 s of IMU data: still waiting
    s2, w2, f2 = imu_block(np.arange(50, 150) * 0.01)
    sync.add_imu(s2, w2, f2)
    b = sync.ready()
    assert b is not None and b.theta is None and len(b) == 150
    assert sync.expect is False
    sync.add_imu(T0 + 2 * NS, [0, 0, 0], [0, 0, 9.8])
    b = sync.ready()
    assert len(b) == 1 and b.theta is None  # static from now on: released at once


def test_static_mode_releases_at_once():
    sync = TurntableSync(expect_turntable=False)
    sync.add_imu(T0, [0, 0, 0], [0, 0, 9.8])
    b = sync.ready()
    assert len(b) == 1 and b.theta is None


def test_holds_last_angle_when_stream_goes_stale():
    sync = TurntableSync(expect_turntable=True, timeout_s=1.0)
    for k in range(21):  # joints 0 .. 1.0 s, angle = t
        sync.add_joint(T0 + k * NS // 20, k / 20)
    s, w, f = imu_block(np.arange(0, 150) * 0.01)  # IMU to 1.49 s
    sync.add_imu(s, w, f)
    b = sync.ready()
    assert len(b) == 101  # covered up to 1.0 s; the rest waits (stale for only 0.49 s)
    s, w, f = imu_block(np.arange(150, 250) * 0.01)  # IMU to 2.49 s: stale > 1 s
    sync.add_imu(s, w, f)
    b = sync.ready()
    assert len(b) == 149
    np.testing.assert_allclose(b.theta, 1.0, rtol=0, atol=1e-15)  # held
    assert sync.held == 149


def test_flush_releases_everything_and_ignores_old_or_nan_joints():
    sync = TurntableSync(expect_turntable=True, timeout_s=10.0)
    sync.add_joint(T0, 0.0)
    sync.add_joint(T0 + NS // 10, 0.1)
    sync.add_joint(T0 + NS // 20, 5.0)  # older than the last: ignored
    sync.add_joint(T0 + NS // 5, math.nan)  # ignored
    s, w, f = imu_block(np.arange(0, 40) * 0.01)
    sync.add_imu(s, w, f)
    b = sync.ready()
    assert len(b) == 11
    np.testing.assert_allclose(b.theta, np.arange(11) * 0.01, rtol=0, atol=EXACT)
    b = sync.flush()
    assert len(b) == 29
    np.testing.assert_allclose(b.theta, 0.1, rtol=0, atol=1e-15)
    assert sync.flush() is None and sync.ready() is None


def test_reset_forgets_buffers_but_keeps_mode():
    sync = TurntableSync(expect_turntable=True, timeout_s=2.0)
    sync.add_joint(T0, 0.0)
    sync.add_imu(T0 + NS, [0, 0, 0], [0, 0, 9.8])
    sync.reset()
    assert sync.expect is True and sync.timeout_ns == 2 * NS
    assert sync.flush() is None
