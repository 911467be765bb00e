"""The streaming alignment pipeline (dov_align_ros.core.pipeline) against the simulator (imu_sim_ros).

Expected values come from the simulator's truth and from the paper's theory written out here or in
dov_align_ros.core.theory (itself checked by hand in test_core_theory.py), never from earlier runs.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from dov_align_ros.core import theory
from dov_align_ros.core.config import AlignmentConfig
from dov_align_ros.core.pipeline import AlignmentPipeline
from dov_align_ros.core.rotations import dcm_to_euler, misalignment, quat_to_dcm, rotvec_to_dcm
from dov_align_ros.core.units import ARCSEC, DPH, UG
from imu_sim_ros.config import load_sim_config
from imu_sim_ros.simulator import Simulator

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT / "config" / "sim_table1.yaml"
NS = 1_000_000_000
DEFAULT = AlignmentConfig()
QUIET = dict(gyro_arw_dpsh=DEFAULT.gyro_arw_dpsh / 10, accel_vrw_ug_rthz=DEFAULT.accel_vrw_ug_rthz / 10)
SHORT_ROTATION = {"time.duration_s": 30.0,
                  "turntable.sequence": [{"rest_s": 2.0}, {"move_deg": 3600.0, "duration_s": 300.0}]}


def simulate(overrides=None):
    sim = Simulator(load_sim_config(TABLE1, overrides or {}))
    return sim, sim.all_samples()


def align_cfg(sim, **kw) -> AlignmentConfig:
    """The paper's pipeline (no gyro/encoder calibration: eq. 60's heading keeps its eps terms)."""
    tr = sim.truth
    kw.setdefault("encoder_calibration", False)
    return AlignmentConfig(latitude_deg=tr.lat_deg, longitude_deg=tr.lon_deg, height_m=tr.h_m, **kw)


def run(sim, blk, cfg, splits=None, static=False, finish=True):
    p = AlignmentPipeline(cfg)
    p.set_reference(sim.truth.q_bn_xyzw)
    n = len(blk)
    splits = [0, n] if splits is None else splits
    for a, b in zip(splits[:-1], splits[1:]):
        if b - a == 1:
            p.push(int(blk.stamp_ns[a]), blk.omega_p[a], blk.f_p[a], None if static else float(blk.theta[a]))
        else:
            p.push(blk.stamp_ns[a:b], blk.omega_p[a:b], blk.f_p[a:b], None if static else blk.theta[a:b])
    return (p.finish() if finish else p.result()), p


def dov_arcsec(res, name):
    d = res.dov[name]
    return np.array([d.eta_rad, d.xi_rad]) / ARCSEC


def random_splits(n, k, seed):
    rng = np.random.default_rng(seed)
    return np.unique(np.concatenate([[0, n], rng.integers(1, n, k)])).tolist()


# ------------------------------------------------------------------------------------------ push patterns
@pytest.fixture(scope="module")
def patterns_before_done():
    """30 s of noisy rotation; fine_s long enough that finish() freezes at the end of data."""
    sim, blk = simulate(SHORT_ROTATION)
    cfg = align_cfg(sim, coarse_s=12.0, reuse_s=6.0, fine_s=100.0)
    n = len(blk)
    return [run(sim, blk, cfg, s)[0] for s in ([0, n], list(range(n + 1)), random_splits(n, 60, 3))]


@pytest.fixture(scope="module")
def patterns_across_done():
    """Same data; the alignment is done at 6 + 15 = 21 s, before the data ends (30 s)."""
    sim, blk = simulate(SHORT_ROTATION)
    cfg = align_cfg(sim, coarse_s=12.0, reuse_s=6.0, fine_s=15.0)
    n = len(blk)
    return [run(sim, blk, cfg, s)[0] for s in ([0, n], list(range(n + 1)), random_splits(n, 60, 3))]


def assert_same_result(res, ref):
    assert res.stats == ref.stats
    assert res.stamp_ns == ref.stamp_ns
    for name in ("kalman", "lsq"):
        np.testing.assert_allclose(dov_arcsec(res, name), dov_arcsec(ref, name), rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.misalignment_rad / ARCSEC, ref.misalignment_rad / ARCSEC,
                               rtol=0, atol=1e-9)
    d = misalignment(quat_to_dcm(res.q_bn_xyzw), quat_to_dcm(ref.q_bn_xyzw)) / ARCSEC
    np.testing.assert_allclose(d, 0.0, rtol=0, atol=1e-9)


def test_push_patterns_give_the_same_result(patterns_before_done):
    """One block, 1-sample pushes and random blocks: same DOV and attitude to 1e-9 arcsec (an early
    core renormalised the quaternion chain once per block: 1e-8..4e-8 arcsec of heading apart)."""
    ref, *others = patterns_before_done
    assert ref.phase == "done" and set(ref.dov) == {"kalman", "lsq"}
    for res in others:
        assert_same_result(res, ref)


def test_push_patterns_across_done_give_the_same_result(patterns_across_done):
    """A block spanning the end of fine alignment must not let its later samples in (an early core
    froze the result with the block's last sample and fed them to the encoder estimator: 27" apart)."""
    ref, *others = patterns_across_done
    for res in others:
        assert_same_result(res, ref)


def test_push_patterns_across_done_counters(patterns_across_done):
    # Done at 20.99 s after the first sample, the timeline (6 + 15 = 21 s) covered to within a sample
    # period: samples 0..2099 used, the 900 after it skipped.
    for res in patterns_across_done:
        assert res.phase == "done"
        assert (res.stats.used, res.stats.skipped, res.stats.rejected) == (2100, 900, 0)


def test_done_result_is_stamped_at_the_end_of_fine_alignment(patterns_across_done):
    sim, blk = simulate(SHORT_ROTATION)
    for res in patterns_across_done:
        assert res.stamp_ns == sim.start_ns + 21 * NS - NS // 100
        assert res.fine_time_s == pytest.approx(14.99, abs=1e-9)
        assert res.theta_rad == pytest.approx(float(blk.theta[2099]), abs=1e-15)


def test_a_timeline_covered_to_within_a_sample_period_ends_without_more_data():
    """Data that end one sample period short of the timeline (a 360 s run at 100 Hz ends at 359.99 s)
    finish the alignment with their last sample, exactly as finish() at the end of a bag does: a node
    on such a feed must not wait for a sample that never comes."""
    sim, blk = simulate(SHORT_ROTATION)
    cfg = align_cfg(sim, coarse_s=12.0, reuse_s=6.0, fine_s=15.0)
    n = int(np.count_nonzero(blk.stamp_ns < sim.start_ns + 21 * NS))  # the last one at 20.99 s
    for splits in ([0, n], list(range(n + 1))):  # no finish(): the data alone end the alignment
        res, _ = run(sim, blk, cfg, splits, finish=False)
        assert res.phase == "done" and res.stats.used == n == 2100 and res.stats.skipped == 0
        assert res.stamp_ns == int(blk.stamp_ns[n - 1])
    ended, _ = run(sim, blk, cfg, [0, n - 1], finish=False)  # two sample periods short: still running
    assert ended.phase == "fine"


def test_samples_after_done_do_not_change_the_result(patterns_across_done):
    sim, blk = simulate(SHORT_ROTATION)
    cfg = align_cfg(sim, coarse_s=12.0, reuse_s=6.0, fine_s=15.0)
    upto, _ = run(sim, sim.generate(0, 2101), cfg)  # the data ends exactly at 'done'
    ref = patterns_across_done[0]
    for name in ("kalman", "lsq"):
        np.testing.assert_allclose(dov_arcsec(upto, name), dov_arcsec(ref, name), rtol=0, atol=1e-9)
    d = misalignment(quat_to_dcm(upto.q_bn_xyzw), quat_to_dcm(ref.q_bn_xyzw)) / ARCSEC
    np.testing.assert_allclose(d, 0.0, rtol=0, atol=1e-9)


# ------------------------------------------------------------------------------------------ accuracy
@pytest.fixture(scope="module")
def noise_free_rotation():
    """Full Table 1 timeline, sensor noise off (biases and drifts stay, z bias 0 as in the file)."""
    sim, blk = simulate({"imu.noise": False})
    res, _ = run(sim, blk, align_cfg(sim, **QUIET))
    return sim, res


def test_noise_free_continuous_rotation_both_estimators(noise_free_rotation):
    sim, res = noise_free_rotation
    truth = np.array([sim.truth.eta_rad, sim.truth.xi_rad]) / ARCSEC
    np.testing.assert_allclose(truth, [5.0, 18.0], rtol=0, atol=1e-12)
    assert res.phase == "done" and res.dov_primary == "lsq"
    for name in ("kalman", "lsq"):
        np.testing.assert_allclose(dov_arcsec(res, name), truth, rtol=0, atol=0.05)
    # The level misalignment is the DOV alone (eq. 60 with the biases modulated out).
    np.testing.assert_allclose(res.misalignment_rad[:2] / ARCSEC, [-truth[1], truth[0]], rtol=0, atol=0.05)
    # Reported Euler angles: those of C' = (I - [phi x]) C_b^n with eq. 60's phi = [-xi, eta, eta tan L].
    eta, xi = sim.truth.eta_rad, sim.truth.xi_rad
    phi = np.array([-xi, eta, eta * math.tan(math.radians(sim.truth.lat_deg))])
    C_exp = rotvec_to_dcm(-phi) @ sim.truth.C_b_n
    pitch, roll, heading = (math.degrees(a) for a in dcm_to_euler(C_exp))
    assert abs(pitch - 10.0) * 3600 > 5  # the DOV really shows in the level
    assert res.pitch_deg == pytest.approx(pitch, abs=0.1 / 3600)
    assert res.roll_deg == pytest.approx(roll, abs=0.1 / 3600)
    # Heading: gyrocompass-limited; within two of the filter's own sigmas.
    assert res.heading_deg == pytest.approx(heading, abs=2 * math.degrees(res.attitude_sigma_rad[2]))
    assert res.attitude_sigma_rad[2] / ARCSEC < 15.0


@pytest.mark.parametrize("drift_dph", [0.01, 0.0])
def test_static_without_rotation_matches_eq60(drift_dph):
    over = {"imu.noise": False, "turntable.profile": "static", "imu.gyro_drift_dph": [drift_dph] * 3}
    sim, blk = simulate(over)
    res, _ = run(sim, blk, align_cfg(sim), static=True)
    tr = sim.truth
    C_p_n = sim.truth_C_p_n(0.0)[0]  # theta = 0 throughout
    np.testing.assert_allclose(C_p_n, tr.C_b_n, rtol=0, atol=1e-15)
    nabla_n = C_p_n @ (np.array(sim.cfg.imu.accel_bias_ug) * UG)
    eps_n = C_p_n @ (np.array([drift_dph] * 3) * DPH)
    expected = theory.misalignment_eq60(nabla_n, eps_n, tr.eta_rad, tr.xi_rad, math.radians(tr.lat_deg),
                                        tr.g_mps2)
    got = res.misalignment_rad
    np.testing.assert_allclose(got[:2] / ARCSEC, expected[:2] / ARCSEC, rtol=0, atol=0.5)
    if drift_dph == 0.0:
        assert got[2] / ARCSEC == pytest.approx(expected[2] / ARCSEC, abs=0.5)
    # Without rotation the encoder estimator cannot separate the biases and says so.
    assert "lsq" not in res.dov and res.dov_primary == "kalman"


# ------------------------------------------------------------------------------------------ phases
@pytest.fixture
def phased_run():
    """40 s static, noisy; no site at first, set after 5 s; coarse 20 s, reuse 10 s, fine 15 s.
    Expected: waiting until 5 s, coarse from 5 s, fine at 5 + 20 = 25 s, done at 5 + 10 + 15 = 30 s less
    one sample period (the timeline covered to within a sample period: 29.99 s)."""
    sim, blk = simulate({"time.duration_s": 40.0})
    cfg = AlignmentConfig(coarse_s=20.0, reuse_s=10.0, fine_s=15.0)
    p = AlignmentPipeline(cfg)
    p.set_reference(sim.truth.q_bn_xyzw)
    first = {}
    for k in range(len(blk)):
        t = (int(blk.stamp_ns[k]) - sim.start_ns) / NS
        if k == 500:
            assert p.phase == "waiting" and p.result().q_bn_xyzw is None
            p.set_site(sim.truth.lat_deg, sim.truth.lon_deg, sim.truth.h_m)
        p.push(int(blk.stamp_ns[k]), blk.omega_p[k], blk.f_p[k])
        first.setdefault(p.phase, t)
    return sim, blk, p, first


def test_phases_at_configured_times(phased_run):
    _, _, p, first = phased_run
    assert first == pytest.approx({"waiting": 0.0, "coarse": 5.0, "fine": 25.0, "done": 29.99}, abs=1e-9)
    res = p.result()
    assert res.phase == "done"
    assert res.coarse_time_s == pytest.approx(20.0, abs=1e-9)
    assert res.fine_time_s == pytest.approx(14.99, abs=1e-9)
    # Used: 5.00 .. 29.99 s (2500 samples); skipped: 500 waiting + 1000 after done.
    assert (res.stats.used, res.stats.skipped, res.stats.rejected) == (2500, 1500, 0)
    assert all(np.isfinite(res.misalignment_rad)) and np.isfinite(res.heading_deg)


def test_result_frozen_after_done_and_restart_resets(phased_run):
    sim, blk, p, _ = phased_run
    before = p.result()
    q = before.q_bn_xyzw.copy()
    # More data after done: only counted as skipped.
    more = sim.generate(0, 100)
    p.push(more.stamp_ns + 40 * NS, more.omega_p, more.f_p)
    after = p.result()
    np.testing.assert_array_equal(after.q_bn_xyzw, q)
    assert after.stats.skipped == before.stats.skipped
    assert p.stats.skipped == 1500 + 100
    p.restart()
    assert p.phase == "waiting" and p.stats.restarts == 1
    assert (p.stats.used, p.stats.skipped, p.stats.rejected) == (0, 0, 0)
    assert p.result().q_bn_xyzw is None
    p.push(more.stamp_ns + 50 * NS, more.omega_p, more.f_p)  # the site is kept: coarse at once
    assert p.phase == "coarse" and p.stats.used == 100


def test_unclean_pushes_are_refused():
    """The pipeline takes clean samples only; the stamp policy lives in the front end (core.ingest and
    core.stream, test_core_ingest.py): a push out of order, or with a non-finite value, is a bug."""
    sim, blk = simulate({"time.duration_s": 12.0})
    p = AlignmentPipeline(align_cfg(sim, coarse_s=10.0, reuse_s=5.0, fine_s=5.0))
    p.push(blk.stamp_ns[:800], blk.omega_p[:800], blk.f_p[:800])
    assert p.phase == "coarse" and p.stats.used == 800
    for a, b in ((0, 300), (799, 801), (900, 899)):  # back, a repeated stamp, decreasing
        sl = slice(a, b) if b > a else [a, b]
        with pytest.raises(ValueError, match="clean samples"):
            p.push(blk.stamp_ns[sl], blk.omega_p[sl], blk.f_p[sl])
    w = blk.omega_p[800:900].copy()
    w[5, 1] = np.nan
    with pytest.raises(ValueError, match="clean samples"):
        p.push(blk.stamp_ns[800:900], w, blk.f_p[800:900])
    assert p.stats.used == 800 and p.stats.restarts == 0
    p.push(blk.stamp_ns[800:], blk.omega_p[800:], blk.f_p[800:])  # the clean continuation is taken
    assert p.stats.used + p.stats.skipped == len(blk) and p.stats.rejected == 0


# ------------------------------------------------------------------------------------------ DOV compensation
@pytest.fixture(scope="module")
def compensation_runs():
    sim, blk = simulate()  # noisy Table 1, seed of the file
    plain, _ = run(sim, blk, align_cfg(sim))
    comp, _ = run(sim, blk, align_cfg(sim, compensate_dov=True, eta_arcsec=sim.truth.eta_rad / ARCSEC,
                                      xi_arcsec=sim.truth.xi_rad / ARCSEC))
    return sim, plain, comp


@pytest.mark.slow
def test_dov_compensation(compensation_runs):
    sim, plain, comp = compensation_runs
    eta, xi, lat = sim.truth.eta_rad, sim.truth.xi_rad, math.radians(sim.truth.lat_deg)
    np.testing.assert_allclose(dov_arcsec(comp, "kalman"), dov_arcsec(plain, "kalman"), rtol=0, atol=0.1)
    assert np.abs(comp.misalignment_rad[:2]).max() / ARCSEC < 0.5
    # Heading (the x/y-gyro lsq, by default): its DOV term on the 10 deg tilted base (1.67", not eq. 60's
    # eta tan L = 3.38": xi enters through the tilted gyros) disappears with compensation.
    assert plain.heading_estimator == comp.heading_estimator == "lsq"
    d_up = (comp.misalignment_rad[2] - plain.misalignment_rad[2]) / ARCSEC
    predicted = theory.lsq_heading_misalignment_from_dov(sim.truth.C_b_n, eta, xi, lat) / ARCSEC
    assert abs(predicted - eta * math.tan(lat) / ARCSEC) > 1.0  # the two terms are told apart
    assert d_up == pytest.approx(-predicted, abs=0.3)


@pytest.mark.slow
def test_dov_compensation_kalman_heading_follows_eq60():
    sim, blk = simulate()
    cfg = dict(heading_estimator="kalman")
    plain, _ = run(sim, blk, align_cfg(sim, **cfg))
    comp, _ = run(sim, blk, align_cfg(sim, compensate_dov=True, eta_arcsec=sim.truth.eta_rad / ARCSEC,
                                      xi_arcsec=sim.truth.xi_rad / ARCSEC, **cfg))
    assert plain.heading_estimator == "kalman"
    d_up = (comp.misalignment_rad[2] - plain.misalignment_rad[2]) / ARCSEC
    lat = math.radians(sim.truth.lat_deg)
    assert d_up == pytest.approx(-theory.heading_change_from_dov(sim.truth.eta_rad, lat) / ARCSEC, abs=1.0)
    # The encoder estimator does not use the gravity model: unchanged.
    np.testing.assert_allclose(dov_arcsec(comp, "lsq"), dov_arcsec(plain, "lsq"), rtol=0, atol=1e-12)


# ------------------------------------------------------------------------------------------ nabla_z leak
def test_z_accelerometer_bias_leaks_into_lsq_dov(noise_free_rotation):
    sim0, res0 = noise_free_rotation
    bias = list(sim0.cfg.imu.accel_bias_ug)
    bias[2] = 100.0
    sim, blk = simulate({"imu.noise": False, "imu.accel_bias_ug": bias})
    res, _ = run(sim, blk, align_cfg(sim, **QUIET))
    C = sim.truth.C_b_n
    tilt = theory.tilt_of(C)
    assert tilt == pytest.approx(math.radians(10.0), abs=1e-12)
    leak = theory.z_bias_leak(100 * UG, tilt, sim.truth.g_mps2)
    # Direction: the base z axis leans away from the raised nose, towards azimuth 30 + 180 deg.
    direction = C[:2, 2] / np.linalg.norm(C[:2, 2])
    np.testing.assert_allclose(direction, [math.sin(math.radians(210)), math.cos(math.radians(210))],
                               rtol=0, atol=1e-12)
    moved = dov_arcsec(res, "lsq") - dov_arcsec(res0, "lsq")
    np.testing.assert_allclose(moved, leak * direction / ARCSEC, rtol=0, atol=0.1)
    assert np.linalg.norm(moved) == pytest.approx(3.58, abs=0.1)


# ------------------------------------------------------------------------------------------ result JSON
def test_result_json_has_the_spec_keys(noise_free_rotation):
    _, res = noise_free_rotation
    j = res.to_json_dict()
    assert set(j["dov"]) >= {"eta_arcsec", "xi_arcsec", "eta_sigma_arcsec", "xi_sigma_arcsec"}
    assert set(j["misalignment_arcsec"]) == {"east", "north", "up"}
    assert set(j["attitude"]) >= {"quaternion_xyzw", "pitch_deg", "roll_deg", "heading_deg"}
    assert set(j["samples"]) >= {"used", "rejected", "gaps"}
    assert set(j["estimators"]) == {"kalman", "lsq"}
    assert j["dov"]["eta_arcsec"] == pytest.approx(res.dov["lsq"].eta_rad / ARCSEC, rel=1e-15)
    assert j["misalignment_arcsec"]["north"] == pytest.approx(res.misalignment_rad[1] / ARCSEC, rel=1e-15)
    q = np.array(j["attitude"]["quaternion_xyzw"])
    assert q[3] >= 0 and np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
