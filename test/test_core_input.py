"""Input checks of the pipeline (core.input_guard); the pairing before it: test_core_ingest."""

from __future__ import annotations

import numpy as np
import pytest

from dov_align_ros.core.input_guard import InputGuard, InputStats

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
