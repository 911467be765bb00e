"""The moving base: tracked base attitude, reference, bumps, tapered sums and the estimators on it
(dov_align_ros.core.base_motion, base_reference, tapered_sums, mean_attitude).

The truth is the simulator's (imu_sim_ros.motion, written independently): its reference is the chordal
mean of the exact base attitude over the sample instants, before the first bump.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from dov_align_ros.core.base_motion import MovingBaseLsq, base_model
from dov_align_ros.core.base_reference import GAP_S, WINDOW_S, MotionFigures, _step_fits
from dov_align_ros.core.config import AlignmentConfig
from dov_align_ros.core.dov_lsq import dov_from_base_force
from dov_align_ros.core.earth import OMEGA_IE, omega_ie_n
from dov_align_ros.core.pipeline import AlignmentPipeline
from dov_align_ros.core.rotations import misalignment, quat_to_dcm, rot_z, rotvec_to_dcm
from dov_align_ros.core.strapdown import InertialAttitude
from dov_align_ros.core.tapered_sums import TAPER_S, TaperedSums, lf_variance_ratio, taper_weight
from dov_align_ros.core.units import ARCSEC
from imu_sim_ros.config import load_sim_config
from imu_sim_ros.simulator import Simulator
from support import ERROR_FREE, TABLE1

SWAY = [{"axis": "pitch", "amplitude_deg": 5.0, "period_s": 15.0},
        {"axis": "roll", "amplitude_deg": 3.0, "period_s": 12.0},
        {"axis": "yaw", "amplitude_deg": 2.0, "period_s": 30.0}]
SHORT = {"time.duration_s": 150.0,
         "turntable.sequence": [{"rest_s": 20.0}, {"move_deg": 1500.0, "duration_s": 130.0}]}


def sim_of(motion: dict | None = None, quiet: bool = False, seed: int = 1, short: bool = True) -> Simulator:
    over: dict = dict(SHORT) if short else {}
    if motion:
        over["motion"] = motion
    if quiet:
        over["imu"] = dict(ERROR_FREE)
    return Simulator(load_sim_config(TABLE1, over), seed=seed)


def moving_lsq(sim: Simulator, keep: np.ndarray | None = None, block: int = 3000
               ) -> tuple[MovingBaseLsq, np.ndarray]:
    """The moving least squares fed the simulator's samples (strapdown from the gyros), and the Earth axis
    in i_p0 from the truth (the pipeline takes it from the alignment)."""
    b = sim.all_samples()
    keep = np.ones(len(b), dtype=bool) if keep is None else keep
    t, w, f, th = b.t_s[keep], b.omega_p[keep], b.f_p[keep], b.theta[keep]
    att = InertialAttitude(w[0])
    M = np.concatenate([np.eye(3)[None], att.propagate(w[1:], np.diff(t))])
    groups = np.floor(t * 10.0).astype(np.int64)
    lsq = MovingBaseLsq()
    for k in range(0, len(t), block):
        sl = slice(k, k + block)
        lsq.add(t[sl], w[sl], f[sl], th[sl], M[sl], groups[sl])
    lsq.reference_sums.close()
    A = sim.base_C_b_n(np.array([float(t[0])]))[0] @ rot_z(float(th[0]))  # C_{i_p0}^{i_n0} = C_p^n(t0)
    return lsq, A.T @ omega_ie_n(math.radians(sim.truth.lat_deg))


def dov_error_arcsec(sim: Simulator, lsq: MovingBaseLsq, w_ip0: np.ndarray) -> np.ndarray:
    sol = lsq.solve(w_ip0, 1e-3)
    eta, xi, _, _ = dov_from_base_force(sol.f_bref, sol.cov_f, sim.truth.C_b_n)
    return np.array([eta - sim.truth.eta_rad, xi - sim.truth.xi_rad]) / ARCSEC


def test_moving_lsq_is_exact_on_a_noise_free_swaying_base_with_lever_arm():
    sim = sim_of({"sway": SWAY, "lever_arm_m": [0.2, -0.3, 1.0]}, quiet=True)
    lsq, w_ip0 = moving_lsq(sim)
    err = dov_error_arcsec(sim, lsq, w_ip0)
    # The sway's second-order terms (~1000") are tracked; what is left (0.03") is the lever arm's kinematics
    # from 100 Hz rates (differenced angular acceleration), a third of the noise's 1-sigma.
    assert np.all(np.abs(err) < 0.05), err
    sol = lsq.solve(w_ip0, 1e-3)
    np.testing.assert_allclose(sol.lever_arm_m, [0.2, -0.3, 1.0], atol=4e-3)  # measured 2 mm off
    # The reference is the truth's (the chordal mean over the samples), to within the strapdown's own
    # error from 100 Hz rates of a turning, swaying IMU (0.15" in heading over the run, measured), which
    # the model's frame shares and the DOV does not see.
    P = lsq.reference_sums.reference(w_ip0)
    A = sim.base_C_b_n(np.array([0.0]))[0] @ rot_z(float(sim.all_samples().theta[0]))
    mis = misalignment(A @ P, sim.truth.C_b_n) / ARCSEC
    assert np.all(np.abs(mis) < 0.3), mis


def test_moving_lsq_does_not_depend_on_the_block_split():
    sim = sim_of({"sway": SWAY})
    a, w = moving_lsq(sim, block=3000)
    b, _ = moving_lsq(sim, block=777)
    np.testing.assert_array_equal(a.sums.total(), b.sums.total())
    assert a.solve(w, 1e-3).f_bref.tolist() == b.solve(w, 1e-3).f_bref.tolist()


def test_terms_formed_late_or_block_by_block_give_the_same_bits(monkeypatch):
    """The least-squares terms wait until asked for (a still base never needs them): formed after every
    block, or once at the end, or when too many wait, the sums and the solution are the same to the bit,
    and nothing waits once they are read."""
    import dov_align_ros.core.base_motion as bm
    sim = sim_of({"sway": SWAY})
    lazy, w = moving_lsq(sim, block=777)
    assert lazy._deferred_n > 0
    monkeypatch.setattr(bm, "DEFER_SAMPLES", 0)  # formed as each block comes
    eager, _ = moving_lsq(sim, block=777)
    assert eager._deferred_n == 0
    monkeypatch.setattr(bm, "DEFER_SAMPLES", 5000)
    capped, _ = moving_lsq(sim, block=777)
    assert 0 < capped._deferred_n <= 5000 + 777
    for lsq in (lazy, capped):
        np.testing.assert_array_equal(lsq.sums.total(), eager.sums.total())
        assert lsq._deferred_n == 0
        assert lsq.solve(w, 1e-3).f_bref.tolist() == eager.solve(w, 1e-3).f_bref.tolist()


def test_the_tenth_sums_are_each_tenths_own_sums_for_any_block_split():
    """The 0.1-s means locating a bump's ramp: summed a block at a time (tenths of equal length at once),
    bit for bit each tenth's samples summed alone, whatever the blocks (one spanning several blocks too)."""
    from dov_align_ros.core.base_reference import BaseReference
    rng = np.random.default_rng(3)
    n = 2000
    t = np.cumsum(np.where(rng.uniform(size=n) < 0.02, 0.03, 0.01)) - 0.01
    t[500:700] = t[500] + np.arange(200) * 1e-4  # 200 samples in two tenths, spanning blocks
    t[700:] += t[699] - t[700] + 0.01
    Q = np.eye(3) + 1e-3 * rng.normal(size=(n, 3, 3))
    w3 = np.column_stack([np.ones(n), rng.normal(size=n), rng.normal(size=n)])
    td, th = rng.normal(size=n), rng.uniform(0.0, 6.0, n)
    cs = np.column_stack([np.cos(th), np.sin(th)])
    refs = []
    for block in (n, 777, 37, 1):
        br = BaseReference()
        for k in range(0, n, block):
            sl = slice(k, k + block)
            br.add(t[sl], Q[sl], w3[sl], td[sl], cs[sl])
        br.close()
        refs.append(br)
    ten = np.floor(t * 10.0).astype(np.int64)
    starts = np.flatnonzero(np.concatenate([[True], ten[1:] != ten[:-1]]))
    ends = np.append(starts[1:], n)
    assert refs[0]._ten_nn == (ends - starts).tolist()
    for i, (lo, hi) in enumerate(zip(starts, ends)):
        own = np.stack([Q[lo:hi].sum(axis=0), np.einsum("k,kij->ij", td[lo:hi], Q[lo:hi])])
        assert refs[0]._ten_t[i] == float(t[lo:hi].mean())
        np.testing.assert_array_equal(refs[0]._ten_S[i], own)
    for br in refs[1:]:
        assert br._ten_t == refs[0]._ten_t and br._ten_nn == refs[0]._ten_nn
        np.testing.assert_array_equal(np.array(br._ten_S), np.array(refs[0]._ten_S))
        np.testing.assert_array_equal(np.array(br._sec), np.array(refs[0]._sec))


def _rows_by_einsum(d: dict, alpha: np.ndarray) -> np.ndarray:
    """The per-sample terms as first written (einsums over (N, 3, 3)): the reference for _rows' bits."""
    M, Q, f, w3, c, s, w = d["M"], d["Q"], d["f"], d["w3"], d["c"], d["s"], d["w"]
    n = len(f)
    W = np.zeros((n, 3, 3))
    W[:, 0, 1], W[:, 0, 2], W[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    W[:, 1, 0], W[:, 2, 0], W[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    K = np.einsum("kij,kjl->kil", W, W)
    K[:, 0, 1] -= alpha[:, 2]
    K[:, 0, 2] += alpha[:, 1]
    K[:, 1, 2] -= alpha[:, 0]
    K[:, 1, 0] += alpha[:, 2]
    K[:, 2, 0] -= alpha[:, 1]
    K[:, 2, 1] += alpha[:, 0]
    RtK = K.copy()
    RtK[:, 0, :] = c[:, None] * K[:, 0, :] + s[:, None] * K[:, 1, :]
    RtK[:, 1, :] = -s[:, None] * K[:, 0, :] + c[:, None] * K[:, 1, :]
    Rf = np.column_stack([c * f[:, 0] - s * f[:, 1], s * f[:, 0] + c * f[:, 1], f[:, 2]])
    return np.column_stack([
        (w3[:, :, None] * M.reshape(n, 1, 9)).reshape(n, 27),
        (w3[:, :, None] * np.einsum("kij,kj->ki", M, f)[:, None, :]).reshape(n, 9),
        f, np.einsum("ki,ki->k", f, f),
        (w3[:, :, None] * np.einsum("kij,kjl->kil", Q, K).reshape(n, 1, 9)).reshape(n, 27),
        RtK.reshape(n, 9), np.einsum("kji,kjl->kil", K, K).reshape(n, 9), np.einsum("kji,kj->ki", K, Rf),
        np.ones(n)])


def test_the_per_sample_terms_are_the_einsums_bit_for_bit():
    from dov_align_ros.core.base_motion import _rows
    rng = np.random.default_rng(7)
    for n in (1, 2, 5, 1000):
        th = rng.uniform(0.0, 6.0, n)
        d = dict(M=rng.normal(size=(n, 3, 3)), Q=rng.normal(size=(n, 3, 3)), f=rng.normal(size=(n, 3)),
                 w3=rng.normal(size=(n, 3)), c=np.cos(th), s=np.sin(th), w=rng.normal(size=(n, 3)) * 0.01)
        alpha = rng.normal(size=(n, 3))
        for arr in (d["w"], alpha, d["f"]):  # exact zeros of both signs: the sums' zero must match too
            arr[rng.uniform(size=arr.shape) < 0.2] = 0.0
            arr[rng.uniform(size=arr.shape) < 0.05] = -0.0
        got, ref = _rows(d, alpha), _rows_by_einsum(d, alpha)
        assert got.shape == ref.shape
        np.testing.assert_array_equal(np.ascontiguousarray(got).view(np.uint64), ref.view(np.uint64))


def test_a_missing_sample_under_large_sway_does_not_move_the_reference():
    """The mean is over time: a lost sample's neighbours stand in for it (over samples, 5 deg of sway and
    15,000 samples would move the mean by ~1")."""
    sim = sim_of({"sway": SWAY}, quiet=True)
    full, w = moving_lsq(sim)
    keep = np.ones(len(sim.all_samples()), dtype=bool)
    keep[[5000, 9000, 9001]] = False
    gaps, _ = moving_lsq(sim, keep=keep)
    d = misalignment(full.reference_sums.reference(w), gaps.reference_sums.reference(w)) / ARCSEC
    assert np.all(np.abs(d) < 0.01), d


@pytest.mark.parametrize("t_bump, size", [(70.0, [20.0, -10.0, 20.0]), (3.0, [5.0, 0.0, 0.0])])
def test_a_bump_is_found_and_the_data_after_it_carried_back(t_bump, size):
    sim = sim_of({"bumps": [{"time_s": t_bump, "duration_s": 0.5, "rotation_arcsec": size}]})
    lsq, w = moving_lsq(sim)
    fig = lsq.reference_sums.figures(w)
    assert len(fig.bumps) == 1, fig.bumps
    assert abs(fig.bumps[0]["time_s"] - t_bump) < 1.0
    assert abs(fig.bumps[0]["size_arcsec"] - float(np.linalg.norm(size))) < 0.3
    assert base_model(fig) == "moving"
    # the reference is the mean before the bump (the truth's), the DOV as on the still base
    err = dov_error_arcsec(sim, lsq, w)
    still, w0 = moving_lsq(sim_of(None))
    assert np.all(np.abs(err - dov_error_arcsec(sim_of(None), still, w0)) < 0.15)


def test_a_still_noisy_base_has_no_bump_and_stays_still():
    sim = sim_of(None)
    lsq, w = moving_lsq(sim)
    fig = lsq.reference_sums.figures(w)
    assert fig.bumps == [] and base_model(fig) == "still"
    assert fig.rms_rad < 2.0 * ARCSEC  # the gyros' random walk over the run, a fraction of an arcsecond
    assert base_model(MotionFigures(sway_rms_rad=6 * ARCSEC)) == "moving"


def test_taper_weights_and_tapered_sums():
    assert taper_weight(np.array([0.0]))[0] == 0.0 and taper_weight(np.array([TAPER_S]))[0] == 1.0
    t = np.arange(0, 50.0, 0.01)
    rows = np.column_stack([np.ones_like(t), t])
    ts = TaperedSums(2, [0])
    for k in range(0, len(t), 700):
        ts.add(t[k:k + 700], rows[k:k + 700], np.floor(t[k:k + 700] * 10).astype(np.int64))
    w = taper_weight(t) * taper_weight(t[-1] - t)
    np.testing.assert_allclose(ts.total(), w @ rows, rtol=1e-12)
    B, sw, sw2 = ts.batches()
    assert len(sw) == 4  # complete 10-s batches (the fifth is still open)


def _tapered_by_rows(t: np.ndarray, rows: np.ndarray, g: np.ndarray, cols: list[int]
                     ) -> tuple[np.ndarray, np.ndarray]:
    """TaperedSums' sums as defined, in one pass: per group (reduceat), groups added one after the other;
    per (group, batch) piece, pieces added in order per batch (reference for the bits)."""
    w = taper_weight(t) * taper_weight(t[-1] - t)
    starts = np.flatnonzero(np.concatenate([[True], g[1:] != g[:-1]]))
    total = np.zeros(rows.shape[1])
    for gs in np.add.reduceat(rows * w[:, None], starts, axis=0):
        total += gs
    b = np.floor(t / 10.0).astype(np.int64)
    wb = np.sin(math.pi * (t / 10.0 - b)) ** 2
    starts = np.flatnonzero(np.concatenate([[True], (b[1:] != b[:-1]) | (g[1:] != g[:-1])]))
    pieces = np.add.reduceat(np.column_stack([rows[:, cols] * wb[:, None], wb, wb * wb]), starts, axis=0)
    acc: dict[int, np.ndarray] = {}
    for bi, p in zip(b[starts].tolist(), pieces):
        acc[bi] = p.copy() if bi not in acc else acc[bi] + p
    return total, np.array([acc[k] for k in sorted(acc)][:-1])


def test_tapered_sums_are_the_same_bits_for_any_split_and_layout():
    rng = np.random.default_rng(11)
    n = 3000
    t = np.cumsum(np.where(rng.uniform(size=n) < 0.01, 0.5, 0.01))
    g = np.cumsum(rng.uniform(size=n) < 0.08)
    g[1000:1400] = g[1000]  # a group over several blocks
    g[1400:] += 1
    rows = rng.normal(size=(n, 12))
    cols = [0, 1, 2, 5, 9, 10]
    total, batches = _tapered_by_rows(t, rows, g, cols)
    for block, order in ((n, "C"), (700, "F"), (97, "C"), (1, "F")):
        R = np.asarray(rows, order=order)
        ts = TaperedSums(12, cols)
        for k in range(0, n, block):
            ts.add(t[k:k + block], R[k:k + block], g[k:k + block])
        np.testing.assert_array_equal(ts.total().view(np.uint64), total.view(np.uint64))
        B, sw, sw2 = ts.batches()
        np.testing.assert_array_equal(np.column_stack([B, sw, sw2]), batches)


def test_vibration_averages_out_in_the_tapered_mean_and_leaves_the_low_frequency_ratio_at_one():
    """A 10.3 Hz, 0.05 g acceleration over 200.07 s: the plain mean leaks (v(T) - v(0)) / T, the tapered
    one does not; its batch means are white noise's."""
    rng = np.random.default_rng(3)
    dt, sigma = 0.01, 1e-3
    t = np.arange(0.0, 200.07, dt)
    a = 0.05 * 9.80665 * np.cos(2 * math.pi * 10.3 * t + 0.4)
    x = a + sigma * rng.standard_normal(len(t))
    ts = TaperedSums(2, [0, 1])
    ts.add(t, np.column_stack([np.ones_like(t), x]), np.floor(t * 10).astype(np.int64))
    tot = ts.total()
    assert abs(a.mean()) > 4e-5  # the plain mean: the edge leakage, 0.9"-worth of tilt
    assert abs(tot[1] / tot[0]) < 3 * sigma / math.sqrt(len(t))  # tapered: the white noise only
    B, sw, sw2 = ts.batches()
    rho = lf_variance_ratio((B[:, 1:2] - (tot[1] / tot[0]) * B[:, 0:1]) / sw[:, None], sw, sw2, sigma)
    assert 0.4 < rho < 2.0
    # a wave-period acceleration does not average out: the ratio says so
    y = 0.3 * np.cos(2 * math.pi * t / 7.0) + sigma * rng.standard_normal(len(t))
    ts2 = TaperedSums(2, [0, 1])
    ts2.add(t, np.column_stack([np.ones_like(t), y]), np.floor(t * 10).astype(np.int64))
    B, sw, sw2 = ts2.batches()
    tot2 = ts2.total()
    resid = (B[:, 1:2] - (tot2[1] / tot2[0]) * B[:, 0:1]) / sw[:, None]
    assert lf_variance_ratio(resid, sw, sw2, sigma) > 100


def pipeline_result(sim: Simulator, **cfg_changes):
    tr = sim.truth
    cfg = AlignmentConfig(latitude_deg=tr.lat_deg, longitude_deg=tr.lon_deg, height_m=tr.h_m, **cfg_changes)
    p = AlignmentPipeline(cfg)
    p.set_reference(tr.q_bn_xyzw)
    b = sim.all_samples()
    for k in range(0, len(b), 5000):
        p.push(b.stamp_ns[k:k + 5000], b.omega_p[k:k + 5000], b.f_p[k:k + 5000], b.theta[k:k + 5000])
    return p.finish()


@pytest.mark.slow
def test_both_estimators_on_a_swaying_base_report_the_mean_attitude():
    """Table 1 timeline, PSINS-demo sway with a 1 m lever arm: both DOVs within 3 of their 1-sigmas of the
    truth, the Kalman filter's mean attitude (psi) within its heading 1-sigma; a still base on the same
    noise draw gives the still estimators."""
    res = pipeline_result(sim_of({"sway": SWAY, "lever_arm_m": [0.0, 0.0, 1.0]}, short=False))
    tr = sim_of({"sway": SWAY}, short=False).truth
    assert res.base_model == "moving" and res.base_motion["sway_rms_arcsec"] > 3600.0
    for name in ("kalman", "lsq"):
        e = res.dov[name]
        assert abs(e.eta_rad - tr.eta_rad) < 3 * e.eta_sigma_rad, name
        assert abs(e.xi_rad - tr.xi_rad) < 3 * e.xi_sigma_rad, name
    mis = misalignment(quat_to_dcm(res.q_bn_xyzw), tr.C_b_n)
    assert abs(mis[2]) < 3 * res.attitude_sigma_rad[2] and res.heading_estimator == "kalman"
    still = pipeline_result(sim_of(None, short=False))
    assert still.base_model == "still" and still.heading_estimator == "lsq"


def test_kalman_mean_attitude_is_exact_without_noise():
    res = pipeline_result(sim_of({"sway": SWAY}, quiet=True, short=False), gyro_arw_dpsh=1e-4,
                          accel_vrw_ug_rthz=1.0)
    tr = sim_of({"sway": SWAY}, quiet=True, short=False).truth
    e = res.dov["kalman"]
    assert abs(e.eta_rad - tr.eta_rad) / ARCSEC < 0.05 and abs(e.xi_rad - tr.xi_rad) / ARCSEC < 0.05


@pytest.mark.slow
def test_the_base_motion_reaches_the_status_report():
    """/diagnostics (core.status, the same for the node and --out-bag) tells a bumped base from a still one:
    the model, the motion figures and the bump found, where and how large."""
    from dov_align_ros.core.status import BASE_MOTION_KEYS, StatusFacts, status_report
    from support import stream_result

    cfg = AlignmentConfig.from_params({"coarse_s": 20.0, "fine_s": 130.0, "reuse_s": 0.0})
    bumped = stream_result(sim_of({"bumps": [{"time_s": 70.0, "duration_s": 0.5,
                                               "rotation_arcsec": [20.0, -10.0, 20.0]}]}), cfg)
    still = stream_result(sim_of(None), cfg)
    values = {}
    for name, res in (("bumped", bumped), ("still", still)):
        _, _, kv = status_report(res, StatusFacts())
        values[name] = dict(kv)
        assert [k for k, _ in kv if k in BASE_MOTION_KEYS] == list(BASE_MOTION_KEYS)
    b, s = values["bumped"], values["still"]
    assert (b["base model"], b["bumps"], s["base model"], s["bumps"], s["last bump"]) == (
        "moving", "1", "still", "0", "n/a")
    found = re.fullmatch(r"at ([\d.]+) s: ([\d.]+) arcsec over ([\d.]+) s", b["last bump"])
    assert found, b["last bump"]
    t_s, size = float(found.group(1)), float(found.group(2))
    assert abs(t_s - 70.0) < 1.0 and abs(size - 30.0) < 0.5, b["last bump"]
    assert float(s["base rotation RMS (arcsec)"]) < 2.0
    assert float(b["base rotation peak (arcsec)"]) > 10.0 > float(s["base rotation peak (arcsec)"])
    # a still base: the search would find a few arcseconds; the bump found was above its limit
    assert 0.0 < float(s["bump detection limit (arcsec)"]) < 10.0 < size


def _vibrating_base(seconds: int = 20, rate_hz: float = 100.0, vib_arcsec: float = 0.05, seed: int = 3):
    """Samples of a still base on the turning Earth with a small vibration: times, ``Q = C_b^{i_p0}``,
    the Earth axis in ``i_p0`` and the turntable angle's rate."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    w_ip0 = omega_ie_n(math.radians(45.0))
    axis = rng.normal(size=3)
    vib = vib_arcsec * ARCSEC * np.sin(2 * math.pi * 17.3 * t)[:, None] * (axis / np.linalg.norm(axis))
    Q = np.array([rotvec_to_dcm(w_ip0 * tk) @ rotvec_to_dcm(v) for tk, v in zip(t, vib)])
    return t, Q, w_ip0, 0.2 * np.ones(len(t))


def _direct_vibration_rms(t, Q, w_ip0, theta_dot, offset_s, seconds):
    """The within-second RMS from its definition, the mean square Frobenius distance of the samples from
    their mean's polar factor over two (``|X - P|^2 = 2 (3 - tr P^T X)`` for rotations), each sample
    weighted by its interval (a uniform run: equally)."""
    sp = []
    for s in range(seconds):
        sel = np.floor(t).astype(int) == s
        G = np.array([rotvec_to_dcm(-w_ip0 * tk) @ q @ rot_z(offset_s * d).T
                      for tk, q, d in zip(t[sel], Q[sel], theta_dot[sel])])
        u, _, vt = np.linalg.svd(G.mean(axis=0))
        P = u @ vt
        sp.append(0.5 * np.mean(np.sum((G - P) ** 2, axis=(1, 2))))
    return math.sqrt(float(np.mean(sp)))


@pytest.mark.parametrize("offset_s", [0.0, 2e-5])
def test_the_vibration_figure_keeps_its_digits(offset_s):
    """A 0.05" vibration (0.035" RMS) is 3e-14 rad^2 within a second, where sums of attitudes near 1
    resolve 1e-16: the figure is its definition's to 1e-6 of itself, and a round-off change of the Earth
    axis (1e-13 of it) moves it by under 1e-9" (computed as 3 - tr(P^T mean) it moved by 1e-5" on the
    Table 1 bag). With an encoder 20 us late on a table at 0.2 rad/s each sample turns by 4e-6 rad, whose
    square is 1e-11: the offset's second-order term is needed (the external bag's encoder is 8 us late:
    0.013" reported where the definition gives 0.042")."""
    seconds = 20
    t, Q, w_ip0, thd = _vibrating_base(seconds)
    ref = MovingBaseLsq().reference_sums
    for lo in range(0, len(t), 700):
        sl = slice(lo, lo + 700)
        wt = t[sl] * OMEGA_IE
        w3 = np.column_stack([np.ones(len(wt)), np.sin(wt) / OMEGA_IE, (1 - np.cos(wt)) / OMEGA_IE**2])
        ref.add(t[sl], Q[sl], w3, thd[sl], np.column_stack([np.cos(t[sl]), np.sin(t[sl])]))
    ref.close()
    vib = ref.figures(w_ip0, offset_s).vibration_rms_rad
    direct = _direct_vibration_rms(t, Q, w_ip0, thd, offset_s, seconds)
    assert 0.02 * ARCSEC < vib < 0.05 * ARCSEC
    assert vib == pytest.approx(direct, rel=1e-6)
    nudged = ref.figures(w_ip0 * (1.0 + 1e-13), offset_s).vibration_rms_rad
    assert abs(nudged - vib) < 1e-9 * ARCSEC


@pytest.mark.parametrize("m", [9, 14, 40])
def test_the_step_fits_are_the_least_squares_of_a_line_and_a_step(m):
    """core.base_reference._step_fits, all candidate seconds at once in closed form, is the least squares
    of ``[1, t - t_mean, 0 before | 1 after]`` on each candidate's windows (truncated at the data's ends)
    fitted one by one: the step, its 1-sigma from the residuals and the line before it; where a window
    is empty or there are fewer than five seconds, zeros and an infinite 1-sigma."""
    rng = np.random.default_rng(m)
    t = np.arange(m) + 0.5 + rng.normal(0.0, 1e-3, m)
    rv = 0.03 * rng.normal(size=3) + np.outer(t, 7e-5 * rng.normal(size=3)) + rng.normal(0.0, 1e-7, (m, 3))
    rv[m // 2:] += 2e-5
    cs = np.arange(-1, m + 1)
    step, white, t_mean, c0, c1 = _step_fits(t, rv, cs)
    for k, c in enumerate(cs):
        left = list(range(max(0, c - GAP_S - WINDOW_S), max(0, c - GAP_S)))
        right = list(range(min(m, c + GAP_S), min(m, c + GAP_S + WINDOW_S)))
        if not left or not right or len(left) + len(right) < 5:
            assert white[k] == math.inf and t_mean[k] == 0.0
            assert not (step[k].any() or c0[k].any() or c1[k].any())
            continue
        idx = left + right
        tm = float(t[idx].mean())
        H = np.column_stack([np.ones(len(idx)), t[idx] - tm, [0.0] * len(left) + [1.0] * len(right)])
        coef, *_ = np.linalg.lstsq(H, rv[idx], rcond=None)
        sigma = math.sqrt(float(((rv[idx] - H @ coef) ** 2).sum()) / (3 * max(1, len(idx) - 3)))
        assert t_mean[k] == pytest.approx(tm, abs=1e-12)
        assert np.allclose(step[k], coef[2], rtol=0, atol=1e-15)
        assert np.allclose([c0[k], c1[k]], [coef[0], coef[1]], rtol=0, atol=1e-15)
        assert white[k] == pytest.approx(sigma * math.sqrt(float(np.linalg.inv(H.T @ H)[2, 2])), rel=1e-9)


def test_the_seconds_sums_are_the_same_to_the_bit_for_any_block_split():
    """A second closed alone (it spanned blocks) and seconds closed together (inside one block) are summed
    the same way: the per-second sums, weights, times and spread sums do not depend on the split."""
    t, Q, w_ip0, thd = _vibrating_base(12)
    thd = thd + 0.01 * np.sin(t)
    rng = np.random.default_rng(5)
    keep = rng.random(len(t)) > 0.02  # lost samples, bridged by their neighbours' weights
    t, Q, thd = t[keep], Q[keep], thd[keep]
    wt = t * OMEGA_IE
    w3 = np.column_stack([np.ones(len(t)), np.sin(wt) / OMEGA_IE, (1 - np.cos(wt)) / OMEGA_IE**2])
    cs = np.column_stack([np.cos(t), np.sin(t)])
    figures = []
    for cuts in ([len(t)], [1, 2, 3, 57, 250, 251, 333, 900, len(t)], list(range(7, len(t), 7)) + [len(t)]):
        ref = MovingBaseLsq().reference_sums
        lo = 0
        for hi in cuts:
            ref.add(t[lo:hi], Q[lo:hi], w3[lo:hi], thd[lo:hi], cs[lo:hi])
            lo = hi
        ref.close()
        figures.append((np.array(ref._sec), np.array(ref._sec_dev), ref._sec_n, ref._sec_t,
                        np.array(ref._sec_cs)))
    for other in figures[1:]:
        for a, b in zip(figures[0], other):
            assert np.array_equal(np.asarray(a), np.asarray(b))
