"""Gyro/encoder pair (dov_align_ros.core.encoder_calib): encoder time offset, z-gyro scale and drift,
their use in both estimators, and the stopping rules of the pipeline (fine_s auto, target sigma).

Expected values come from the synthetic model written here or from the simulator's truth."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from dov_align_ros.core.config import AlignmentConfig
from dov_align_ros.core.dov_lsq import EncoderLsq
from dov_align_ros.core.encoder_calib import GyroEncoderPair, OffsetLsqSums, eps_z_observation
from dov_align_ros.core.pipeline import AlignmentPipeline
from dov_align_ros.core.units import ARCSEC
from imu_sim_ros.config import load_sim_config
from imu_sim_ros.simulator import Simulator

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT / "config" / "sim_table1.yaml"
DPH = ARCSEC
ARW = 0.001 * math.pi / 180 / 60  # 0.001 deg/sqrt(h) in rad/sqrt(s)


def synthetic(d_s, s, c, rest_s=5.0, rate=0.2, ramp_s=1.0, total_s=40.0, fs=100.0, seed=3, arw=ARW):
    """Rest, ramp, constant rate: gyro z = (1 + s) theta_dot + c + ARW noise; encoder = theta(t - d)."""
    t = np.arange(int(total_s * fs)) / fs

    def theta_of(tt):
        tau = np.clip(tt - rest_s, 0.0, None)
        a = rate / ramp_s
        return np.where(tau < ramp_s, 0.5 * a * tau**2, 0.5 * a * ramp_s**2 + rate * (tau - ramp_s))

    def rate_of(tt):
        tau = np.clip(tt - rest_s, 0.0, None)
        return np.minimum(tau / ramp_s, 1.0) * rate

    rng = np.random.default_rng(seed)
    wz = (1 + s) * rate_of(t) + c + rng.standard_normal(len(t)) * arw * math.sqrt(fs)
    return t, wz, theta_of(t - d_s)


def feed(pair, t, wz, th, step=10, block=None):
    ends_all = np.arange(step - 1, len(t), step)
    block = block or len(t)
    for a in range(0, len(t), block):
        b = min(a + block, len(t))
        ends = ends_all[(ends_all >= a) & (ends_all < b)] - a
        pair.add(t[a:b], wz[a:b], th[a:b], ends)
    return pair.solve()


def test_pair_recovers_offset_scale_and_drift():
    d, s, c = 4e-3, 50e-6, 3e-5
    cal = feed(GyroEncoderPair(ARW), *synthetic(d, s, c))
    assert cal.offset_observable and cal.scale_observable
    assert abs(cal.offset_s - d) < 5 * cal.offset_sigma_s + 2e-6 and cal.offset_sigma_s < 1e-5
    assert abs(cal.scale_z - s) < 5 * cal.scale_z_sigma + 1e-7
    assert abs(cal.drift_z_rps - c) < 5 * cal.drift_z_sigma_rps
    assert cal.applied_offset_s == cal.offset_s


def test_pair_does_not_depend_on_blocks():
    data = synthetic(2e-3, 0.0, 1e-5)
    a = feed(GyroEncoderPair(ARW), *data)
    b = feed(GyroEncoderPair(ARW), *data, block=37)
    np.testing.assert_allclose([a.offset_s, a.scale_z, a.drift_z_rps], [b.offset_s, b.scale_z, b.drift_z_rps],
                               rtol=1e-6, atol=1e-12)


def test_add_step_is_add_with_one_end_bit_for_bit():
    """``add_step`` (one step's samples, the pipeline's call) leaves every sum and the state exactly as
    ``add(..., [len - 1])``, over steps of varying length, a twin started mid-way (``copy_state``), a
    strided rate column and a step that does not move forward in time."""
    t, wz, th = synthetic(3e-3, 40e-6, 2e-5, total_s=20.0)
    w3 = np.column_stack([wz, -wz, wz])  # the pipeline passes a column of (N, 3)
    rng = np.random.default_rng(11)
    ref, new = GyroEncoderPair(ARW), GyroEncoderPair(ARW)
    for pair in (ref, new):
        pair.add(t[:1], wz[:1], th[:1], np.zeros(0, dtype=int))
    twins = None
    a, k = 1, 0
    while a < len(t):
        b = min(len(t), a + int(rng.integers(1, 25)))
        tt = t[a:b].copy()
        if k == 40:
            tt[:] = t[a - 1]  # no time passes in this step
        ref.add(tt, w3[a:b, 0], th[a:b], np.array([b - a - 1]))
        new.add_step(tt, w3[a:b, 0], th[a:b])
        if k == 30:
            twins = (GyroEncoderPair(ARW), GyroEncoderPair(ARW))
            twins[0].copy_state(ref)
            twins[1].copy_state(new)
        elif twins is not None:
            twins[0].add(tt, w3[a:b, 0], th[a:b], np.array([b - a - 1]))
            twins[1].add_step(tt, w3[a:b, 0], th[a:b])
        a, k = b, k + 1
    assert twins is not None and ref.n > 100 and twins[0].n > 50 and ref.n < k
    for x, y in (ref, new), twins:
        assert x.XtX.tobytes() == y.XtX.tobytes() and x.Xty.tobytes() == y.Xty.tobytes()
        assert (x.yty, x.sum_dt, x.n, x._A, x._last) == (y.yty, y.sum_dt, y.n, y._A, y._last)
        assert x._carry.tobytes() == y._carry.tobytes() and x._node.tobytes() == y._node.tobytes()
        cx, cy = x.solve(), y.solve()
        assert cx.as_dict() == cy.as_dict() and cx.cov.tobytes() == cy.cov.tobytes()


def test_add_steps_is_add_step_of_each_bit_for_bit():
    """``add_steps`` (a block of steps at once) leaves the pair exactly as ``add_step`` of each in turn:
    blocks from the first step on (no node yet), of one step, of steps up to 300 samples, with a step
    in which no time passes (the one-by-one path) and a twin opened between blocks."""
    t, wz, th = synthetic(3e-3, 40e-6, 2e-5, total_s=60.0)
    t = t.copy()
    t[2001:2011] = t[2000]  # a step in which no time passes
    rng = np.random.default_rng(12)
    one, block = GyroEncoderPair(ARW), GyroEncoderPair(ARW)
    for pair in (one, block):
        pair.add(t[:1], wz[:1], th[:1], np.zeros(0, dtype=int))
    twins: list[GyroEncoderPair] = []
    a, blocks = 1, 0
    while a < len(t):
        lens = rng.integers(1, 300 if blocks % 7 == 3 else 25, size=int(rng.integers(1, 30)))
        ends = np.cumsum(lens) - 1
        ends = ends[ends < len(t) - a]
        if not len(ends):
            ends = np.array([len(t) - a - 1])
        if a < 2001 <= a + ends[-1]:  # the timeless step is one step of its own
            ends = np.unique(np.concatenate([ends[ends < 2000 - a], [1999 - a, 2010 - a],
                                             ends[ends > 2010 - a]]))
            ends = ends[ends >= 0]
        b = a + int(ends[-1]) + 1
        pairs = [(one, block)] + ([tuple(twins)] if twins else [])
        for x, y in pairs:
            y.add_steps(t[a:b], wz[a:b], th[a:b], ends)
            k = a
            for e in ends:
                x.add_step(t[k:a + e + 1], wz[k:a + e + 1], th[k:a + e + 1])
                k = a + e + 1
        if blocks == 5:
            twins = [GyroEncoderPair(ARW), GyroEncoderPair(ARW)]
            twins[0].copy_state(one)
            twins[1].copy_state(block)
        a, blocks = b, blocks + 1
    assert one.n > 200 and twins[0].n > 100 and blocks > 15
    for x, y in (one, block), twins:
        assert x.XtX.tobytes() == y.XtX.tobytes() and x.Xty.tobytes() == y.Xty.tobytes()
        assert (x.yty, x.sum_dt, x.n, x._A, x._last) == (y.yty, y.sum_dt, y.n, y._A, y._last)
        assert x._carry.tobytes() == y._carry.tobytes() and x._node.tobytes() == y._node.tobytes()


def test_offset_is_not_observable_at_constant_rate():
    cal = feed(GyroEncoderPair(ARW), *synthetic(3e-3, 0.0, 1e-5, rest_s=-10.0))  # rotating throughout
    assert not cal.offset_observable and not cal.scale_observable
    assert cal.applied_offset_s == 0.0
    excess, sigma = cal.drift_during(0.2)
    assert abs(excess - (1e-5 + 0.2 * 0.0 + 3e-3 * 0)) < 5 * sigma + 1e-9  # c + s rate still measured


def test_shifted_lsq_sums_equal_the_sums_of_shifted_angles():
    rng = np.random.default_rng(1)
    th = np.cumsum(np.full(500, 0.002))
    f = rng.standard_normal((500, 3))
    rate = np.full(500, 0.2) + 0.01 * rng.standard_normal(500)
    d = 5e-3
    exact = EncoderLsq()
    exact.add(th + d * rate, f)
    base = EncoderLsq()
    base.add(th, f)
    sums = OffsetLsqSums()
    s1, s2 = OffsetLsqSums.terms(th, f, rate)
    sums.add_sums(s1.sum(axis=0), s2.sum(axis=0))
    moved = sums.shifted(base, d)
    np.testing.assert_allclose(moved.N, exact.N, atol=1e-6)  # third order: (d rate)^3 ~ 1e-9 per sample
    np.testing.assert_allclose(moved.b, exact.b, atol=1e-6)
    assert np.max(np.abs(base.b - exact.b)) > 1e-2


def test_eps_z_observation_moves_the_correlated_heading():
    n = 15
    x = np.zeros(n)
    P = np.eye(n) * 1e-12
    P[8, 8] = (0.01 * DPH) ** 2
    P[2, 2] = (60 * ARCSEC) ** 2
    P[2, 8] = P[8, 2] = 0.9 * math.sqrt(P[2, 2] * P[8, 8])
    u = np.array([0.0, 0.0, 1.0])
    w = np.array([0.0, 6e-5, 4e-5])
    x2, P2 = eps_z_observation(x, P, u, w, 4e-5 + 0.01 * DPH, 1e-4 * DPH, slice(0, 3), 8)
    assert x2[8] == pytest.approx(0.01 * DPH, rel=1e-3)
    assert x2[2] == pytest.approx(0.9 * 60 * ARCSEC, rel=1e-2)  # regression of phi_U on eps_z
    assert P2[8, 8] < 1e-3 * P[8, 8]


# ------------------------------------------------------------------------------------------ pipeline
SHORT = {"time.duration_s": 100.0,
         "turntable.sequence": [{"rest_s": 10.0}, {"move_deg": 1000.0, "duration_s": 200.0}]}


def run_pipeline(imu=None, **cfg_changes):
    sim = Simulator(load_sim_config(TABLE1, {**SHORT, "imu": imu or {}}))
    blk = sim.all_samples()
    tr = sim.truth
    cfg = AlignmentConfig(latitude_deg=tr.lat_deg, longitude_deg=tr.lon_deg, height_m=tr.h_m,
                          coarse_s=30.0, reuse_s=20.0, fine_s=math.inf, **cfg_changes)
    p = AlignmentPipeline(cfg)
    p.set_reference(tr.q_bn_xyzw)
    for a in range(0, len(blk), 3000):
        p.push(blk.stamp_ns[a:a + 3000], blk.omega_p[a:a + 3000], blk.f_p[a:a + 3000], blk.theta[a:a + 3000])
    res = p.finish()
    err = {n: (res.dov[n].eta_rad - tr.eta_rad, res.dov[n].xi_rad - tr.xi_rad) for n in res.dov}
    return res, {n: np.array(e) / ARCSEC for n, e in err.items()}


@pytest.mark.slow
def test_offset_is_estimated_and_compensated_in_both_estimators():
    imu = {"encoder_time_offset_ms": 3.0, "noise": False}
    plain, err_plain = run_pipeline(imu, encoder_calibration=False)
    res, err = run_pipeline(imu, encoder_calibration=True)
    _, err_none = run_pipeline({"noise": False}, encoder_calibration=True)  # no offset
    # Uncompensated, 3 ms at 5 deg/s turns the tracked base by ~54" where the table starts (10 s):
    # seen as a bump there (on a 10 deg tilt ~9" of DOV, had nothing carried it).
    bumps = plain.base_motion["bumps"]
    assert plain.base_model == "moving" and len(bumps) == 1
    assert abs(bumps[0]["time_s"] - 10.0) < 1.0 and abs(bumps[0]["size_arcsec"] - 54.0) < 3.0
    # Compensated: no bump, the still base's estimators, the DOV of the run without offset.
    assert res.base_model == "still" and not res.base_motion["bumps"]
    for name in ("kalman", "lsq"):
        assert np.max(np.abs(err[name] - err_none[name])) < 0.1
    cal = res.to_json_dict()
    assert abs(cal["encoder_offset_ms"] - 3.0) < 0.05 and cal["encoder_offset_observable"]
    assert plain.to_json_dict()["encoder_offset_ms"] is None


def test_calibration_is_neutral_without_offset():
    _, base = run_pipeline({"noise": False, "gyro_drift_dph": [0.0, 0.0, 0.0]}, encoder_calibration=False)
    res, cal = run_pipeline({"noise": False, "gyro_drift_dph": [0.0, 0.0, 0.0]}, encoder_calibration=True)
    # The trapezoid integral of the gyro errs at the kinks of the rate ramps (<= a dt^2 / 8 per kink):
    # at 100 Hz some 10 us of apparent offset, a few hundredths of an arcsecond of DOV.
    np.testing.assert_allclose(cal["lsq"], base["lsq"], atol=0.05)
    # The filter starts its z drift from the pair's measurement instead of its prior: a different but
    # equally valid start: within twice the Kalman estimate's own 1-sigma after this short run.
    k = res.dov["kalman"]
    sigma = np.array([k.eta_sigma_rad, k.xi_sigma_rad]) / ARCSEC
    assert np.all(np.abs(cal["kalman"] - base["kalman"]) < 2.0 * sigma)
    assert abs(res.to_json_dict()["encoder_offset_ms"]) < 0.03


def test_fine_auto_runs_to_the_end_and_target_stops_early():
    res, _ = run_pipeline()
    assert res.fine_time_s == pytest.approx(100.0 - 30.0 + 20.0, abs=0.2) and res.time_to_target_s is None
    target = 1.0
    res_t, err = run_pipeline(target_dov_sigma_arcsec=target)
    ttt = res_t.time_to_target_s
    assert ttt is not None and ttt < 95.0
    lsq = res_t.dov["lsq"]
    assert max(lsq.eta_sigma_rad, lsq.xi_sigma_rad) / ARCSEC <= target
    assert res_t.stats.skipped > 0  # the samples after the stop are not used
    assert res_t.to_json_dict()["time_to_target_s"] == ttt


def test_fine_s_auto_in_a_parameters_file():
    assert AlignmentConfig.from_params({"fine_s": "auto"}).fine_s == math.inf
    with pytest.raises(ValueError, match="fine_s"):
        AlignmentConfig.from_params({"fine_s": "abc"})


def test_convergence_history_follows_the_averaging_limit():
    from dov_align_ros.offline.experiments.convergence import history
    from dov_align_ros.offline.experiments.runner import alignment_config_for

    sim = Simulator(load_sim_config(TABLE1, {
        "time.duration_s": 60.0,
        "turntable.sequence": [{"rest_s": 2.0}, {"move_deg": 720.0, "duration_s": 60.0}]}))
    h = history(sim, alignment_config_for(sim, coarse_s=30.0, reuse_s=20.0, fine_s=math.inf))
    vrw_over_g = 10.0 * 9.80665e-6 / 9.79
    limit = vrw_over_g / np.sqrt(h["t"][-1]) / ARCSEC
    assert h["lsq_sigma"][-1] == pytest.approx(limit, rel=0.1)
    assert np.isfinite(h["kalman_sigma"][-1]) and np.isnan(h["kalman_sigma"][0])


def test_lsq_turning_only_drops_the_unbalanced_rest():
    # z accelerometer axis picking up the horizontal force: averages out over whole turns, not over
    # the 10 s at theta = 0 before the rotation.
    imu = {"noise": False, "accel_misalignment_arcsec": [0.0, 0.0, 0.0, 0.0, -60.0, 60.0]}
    _, err_all = run_pipeline(imu)
    res, err_turning = run_pipeline(imu, lsq_turning_only=True)
    assert np.max(np.abs(err_all["lsq"])) > 0.05
    assert np.max(np.abs(err_turning["lsq"])) < 0.3 * np.max(np.abs(err_all["lsq"]))
