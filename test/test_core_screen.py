"""SampleScreen's shortcut (median and MAD only for the rows that can be flagged) gives the verdicts of the
plain computation, bit for bit: spikes, a turning table, bumps, non-finite samples, any block sizes."""

from __future__ import annotations

import numpy as np
import pytest

from dov_align_ros.core import screen as sc
from dov_align_ros.core.screen import SampleScreen

DT = 0.01
VRW = 30e-6 * 9.80665 * 60.0 / 60.0  # about 30 ug/rtHz in m/s/rts
ARW = 0.01 * np.pi / 180.0 / 60.0  # 0.01 deg/rth in rad/rts


def _run(fast: bool, stamps, w, f, th, cuts, monkeypatch) -> list[np.ndarray]:
    monkeypatch.setattr(SampleScreen, "fast", fast)
    s = SampleScreen(VRW, ARW)
    out = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        out.extend(s.check(stamps[a:b], w[a:b], f[a:b], th[a:b], DT))
    return out


def _data(seed: int):
    n = 6000
    rng = np.random.default_rng(seed)
    stamps = (np.arange(n, dtype=np.int64) * int(DT * 1e9)) + 1_700_000_000_000_000_000
    rate = np.where((np.arange(n) > 1000) & (np.arange(n) < 4000), 0.2, 0.0)  # the table turns
    rate[2000:2100] += np.linspace(0.0, 0.5, 100)  # a ramp
    th = np.cumsum(rate) * DT
    w = rng.normal(0.0, ARW / np.sqrt(DT), (n, 3))
    w[:, 2] += rate
    f = np.array([0.01, -0.02, 9.8]) + rng.normal(0.0, VRW / np.sqrt(DT), (n, 3))
    c, s = np.cos(th), np.sin(th)
    fb = f.copy()  # specific force constant in the base frame: rotated into the platform
    f[:, 0], f[:, 1] = c * fb[:, 0] + s * fb[:, 1], -s * fb[:, 0] + c * fb[:, 1]
    for k in rng.choice(np.arange(40, n), 60, replace=False):  # single-sample spikes
        (w if k % 2 else f)[k, k % 3] += rng.choice([-1.0, 1.0]) * rng.uniform(0.002, 0.5)
    w[3000:3030, 0] += 0.01  # a bump: a run of flagged rows, the first one only a spike
    f[5000:5020] += 0.05
    w[1500] = np.nan  # non-finite samples: let through, left out of the history
    f[1501, 2] = np.inf
    th[2500] = np.nan
    w[4500:4540] = np.nan  # a run of them longer than the window
    return stamps, w, f, th


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("cut", ["one", "small", "odd"])
def test_fast_screen_matches_the_plain_computation(seed, cut, monkeypatch):
    stamps, w, f, th = _data(seed)
    n = len(stamps)
    rng = np.random.default_rng(seed + 10)
    if cut == "one":
        cuts = [0, n]
    elif cut == "small":
        cuts = list(range(0, n, 7)) + [n]
    else:
        cuts = sorted({0, n, *rng.integers(1, n, 40).tolist()})
    plain = _run(False, stamps, w, f, th, cuts, monkeypatch)
    fast = _run(True, stamps, w, f, th, cuts, monkeypatch)
    assert len(plain) == len(fast)
    for a, b in zip(plain, fast):
        assert np.array_equal(a, b)
    flagged = np.concatenate(plain[1::3]).sum() + np.concatenate(plain[2::3]).sum()
    assert flagged > 20  # the data does flag samples (accelerometer and gyro)


def test_sliding_extremes():
    x = np.random.default_rng(0).normal(size=(200, 6))
    lo, hi = sc._sliding_extremes(x)
    win = np.lib.stride_tricks.sliding_window_view(x, sc.WINDOW, axis=0)
    assert np.array_equal(lo, win.min(axis=-1)) and np.array_equal(hi, win.max(axis=-1))


@pytest.mark.filterwarnings("ignore:overflow encountered")
def test_an_inf_feature_takes_the_plain_path(monkeypatch):
    """A feature that overflows to inf (a finite sample: the z-rate residual) keeps np.median's NaN."""
    stamps, w, f, th = _data(4)
    w[200, 2] = 1e308
    th[200] = -1e308  # (th - th_prev) / dt overflows
    cuts = [0, 150, 400, len(stamps)]
    plain = _run(False, stamps, w, f, th, cuts, monkeypatch)
    fast = _run(True, stamps, w, f, th, cuts, monkeypatch)
    for a, b in zip(plain, fast):
        assert np.array_equal(a, b)
