"""core.gap_bridge: the bridging error of the strapdown across gaps, and what it spoils.

A gap in the IMU samples is bridged by the trapezoid of its two bounding rates. On a moving base that
leaves an attitude error the Kalman filter takes for misalignment (measured: a 0.5-s gap in the PSINS
demo's sway put the Kalman DOV 17 sigma off, reported valid before this check).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dov_align_ros.core.gap_bridge import GapBridgeCheck, noise_floor, window_figures
from dov_align_ros.core.stream import AlignmentStream
from dov_align_ros.core.units import DPSH, UG
from dov_align_ros.offline.experiments.runner import alignment_config_for
from imu_sim_ros.config import load_sim_config
from imu_sim_ros.simulator import Simulator
from support import TABLE1, replay_events, sample_events, short_sim_dict

DT = 0.01
ARW = 0.001 * DPSH  # rad/sqrt(s), the Table 1 gyros
VRW = 10.0 * UG  # m/s/sqrt(s)
SWAY = [{"axis": "pitch", "amplitude_deg": 5.0, "period_s": 15.0},
        {"axis": "roll", "amplitude_deg": 3.0, "period_s": 12.0},
        {"axis": "yaw", "amplitude_deg": 2.0, "period_s": 30.0}]


def sway_rates(t: np.ndarray) -> np.ndarray:
    """Rates of a sinusoidal sway (5 deg at 15 s, 3 deg at 12 s) about x and y, a steady table about z."""
    a1, p1, a2, p2 = math.radians(5.0), 15.0, math.radians(3.0), 12.0
    w = np.empty((len(t), 3))
    w[:, 0] = a1 * 2 * math.pi / p1 * np.cos(2 * math.pi * t / p1)
    w[:, 1] = a2 * 2 * math.pi / p2 * np.cos(2 * math.pi * t / p2 + 0.7)
    w[:, 2] = math.radians(12.0)
    return w


def true_bridging(t: np.ndarray, w: np.ndarray, t_a: float, t_b: float) -> float:
    s = (t >= t_a - 1e-9) & (t <= t_b + 1e-9)
    tt, ww = t[s], w[s]
    integral = np.sum(0.5 * (ww[1:] + ww[:-1]) * np.diff(tt)[:, None], axis=0)
    e = integral - 0.5 * (ww[0] + ww[-1]) * (tt[-1] - tt[0])
    return float(np.linalg.norm(e))


def stamps(t: np.ndarray) -> np.ndarray:
    return np.round(t * 1e9).astype(np.int64)


def still_force(n: int, rng: np.random.Generator | None = None) -> np.ndarray:
    f = np.zeros((n, 3))
    f[:, 2] = 9.8
    if rng is not None:
        f += rng.normal(0.0, VRW / math.sqrt(DT), (n, 3))
    return f


def bridging_errors(t, w, n):
    """The rates' bridging errors of :func:`window_figures`."""
    return window_figures(t, w, np.zeros((len(t), 3)), n)[0]


def missing_impulses(t, f_xy, n):
    """The horizontal force's missing impulses of :func:`window_figures`."""
    return window_figures(t, np.zeros((len(t), 3)), np.column_stack([f_xy, np.zeros(len(t))]), n)[2]


def test_bridging_is_exact_for_a_rate_that_changes_linearly():
    t = np.arange(0.0, 10.0, DT)
    w = np.column_stack([0.1 + 0.02 * t, -0.3 * t, np.full(len(t), 0.2)])
    assert np.max(bridging_errors(t, w, 50)) < 1e-12  # (cumulative-sum round-off)
    assert len(bridging_errors(t[:10], w[:10], 10)) == 0  # a run shorter than the window


def test_noise_floor_is_the_rms_bridging_of_white_rate_noise():
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 600.0, DT)
    w = rng.normal(0.0, ARW / math.sqrt(DT), (len(t), 3))
    for n in (1, 5, 20, 100):
        e = bridging_errors(t, w, n)
        assert math.sqrt(np.mean(e * e)) == pytest.approx(noise_floor(n * DT, DT, ARW), rel=0.05), n


@pytest.mark.parametrize("T", [0.2, 0.5, 1.0])
def test_a_gap_in_sway_is_judged_by_the_motion_around_it(T):
    """The estimate is the RMS bridging error of the gap's length nearby: within a factor two of the gap's
    own (the sway's phase at the gap decides where in that spread it falls)."""
    t = np.arange(0.0, 60.0, DT)
    w = sway_rates(t)
    keep = (t < 30.0) | (t > 30.0 + T - 1e-9)
    chk = GapBridgeCheck(ARW, VRW, 1.5)
    for k in range(0, int(keep.sum()), 137):
        sl = slice(k, k + 137)
        tk = t[keep][sl]
        chk.add(stamps(tk), w[keep][sl], still_force(len(t))[keep][sl], 0.2 * tk, int(DT * 1e9))
    chk.close()
    s = chk.summary()
    t_a = float(t[keep][t[keep] < 30.0][-1])
    t_b = float(t[keep][t[keep] > 30.0][0])
    truth = true_bridging(t, w, t_a, t_b)
    assert s.gaps == 1 and s.worst is not None and s.worst[0] == pytest.approx(t_a)
    assert truth / 2 < s.motion_rad < 2 * truth


def test_a_still_base_with_gaps_shows_only_the_gyro_noise():
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 120.0, DT)
    w = rng.normal(0.0, ARW / math.sqrt(DT), (len(t), 3))
    w[:, 2] += math.radians(12.0)
    keep = np.ones(len(t), dtype=bool)
    for t0, T in ((20.0, 1.0), (50.0, 0.3), (90.0, 2.0)):
        keep &= ~((t > t0) & (t < t0 + T))
    chk = GapBridgeCheck(ARW, VRW, 1.5)
    chk.add(stamps(t[keep]), w[keep], still_force(len(t), rng)[keep], 0.2 * t[keep], int(DT * 1e9))
    chk.close()
    s = chk.summary()
    assert s.gaps == 3
    assert s.motion_rad < 2.0 * s.noise_rad  # what health.judge allows
    assert s.velocity_mps < 2.0 * s.velocity_noise_mps
    assert s.lsq_sigma_rad() < 0.01 * math.radians(1 / 3600)  # nothing worth widening a sigma for


@pytest.mark.parametrize("T", [0.2, 1.0])
def test_the_impulse_a_gap_takes_out_of_linear_vibration(T):
    """0.05 g at 10.3 Hz along x. Over the phases ``phi`` of a window of length ``L``, the RMS integral is
    ``A / omega sqrt(1 - cos(omega L))``, and the bridging error that of
    ``A / omega (cos phi - cos(phi + omega L)) - A L (sin phi + sin(phi + omega L)) / 2``."""
    rng = np.random.default_rng(7)
    A, fr = 0.05 * 9.8, 10.3
    om = 2 * math.pi * fr
    t = np.arange(0.0, 60.0, DT)
    f = still_force(len(t), rng)
    f[:, 0] += A * np.sin(om * t)

    def rms_integral(L):
        return A / om * math.sqrt(1 - math.cos(om * L))

    assert math.sqrt(np.mean(missing_impulses(t, f[:, :2], int(round(T / DT))) ** 2)) == pytest.approx(
        rms_integral(T), rel=0.1)
    keep = (t < 30.0) | (t > 30.0 + T - 1e-9)
    m = int(keep.sum())
    chk = GapBridgeCheck(ARW, VRW, 1.5)
    chk.add(stamps(t[keep]), np.zeros((m, 3)), f[keep], np.zeros(m), int(DT * 1e9))
    s = chk.summary()  # (judged: the context after it is in)
    L = float(t[keep][t[keep] > 30.0][0] - t[keep][t[keep] < 30.0][-1])
    phi = np.linspace(0.0, 2 * math.pi, 720, endpoint=False)
    bridge = A / om * (np.cos(phi) - np.cos(phi + om * L)) - A * L * (np.sin(phi) + np.sin(phi + om * L)) / 2
    assert s.gaps == 1 and s.worst is not None and s.worst[1] == pytest.approx(L)
    assert s.impulse_mps == pytest.approx(rms_integral(L), rel=0.2)
    assert s.velocity_mps == pytest.approx(math.sqrt(np.mean(bridge**2)), rel=0.2)
    assert s.velocity_mps > 20 * s.velocity_noise_mps
    assert s.lsq_sigma_rad() == pytest.approx(2 * s.impulse_mps / (9.80665 * s.span_s))


def test_block_split_and_summary_change_nothing():
    """Fed in one block or in small ones, with summaries read in between: the same figures; a gap is
    judged once the context after it is in (the last one at close)."""
    t = np.arange(0.0, 40.0, DT)
    w = sway_rates(t)
    f = still_force(len(t))
    keep = ~(((t > 10.0) & (t < 10.4)) | ((t > 12.0) & (t < 12.05)) | ((t > 37.0) & (t < 37.5)))
    one = GapBridgeCheck(ARW, VRW, 1.5)
    one.add(stamps(t[keep]), w[keep], f[keep], 0.2 * t[keep], int(DT * 1e9))
    many = GapBridgeCheck(ARW, VRW, 1.5)
    idx = np.flatnonzero(keep)
    for k in range(0, len(idx), 53):
        sl = idx[k:k + 53]
        many.add(stamps(t[sl]), w[sl], f[sl], 0.2 * t[sl], int(DT * 1e9))
        if t[sl[-1]] < 10.0:
            assert many.summary().gaps == 0
    assert one.summary().gaps == many.summary().gaps == 2  # the one at 37 s waits for 2 s after it
    one.close()
    many.close()
    a, b = one.summary(), many.summary()
    assert a.gaps == b.gaps == 3 and a.worst is not None and b.worst is not None
    assert a.worst[:2] == b.worst[:2] and a.worst[2] == pytest.approx(b.worst[2], rel=1e-9)
    assert a.motion_rad == pytest.approx(b.motion_rad, rel=1e-9)
    assert a.velocity_mps == pytest.approx(b.velocity_mps, rel=1e-9, abs=1e-15)
    assert a.impulse_mps == pytest.approx(b.impulse_mps, rel=1e-9, abs=1e-15)
    assert a.motion_rad > 10 * a.noise_rad  # the sway is seen


@pytest.mark.slow
def test_the_figures_do_not_depend_on_how_the_samples_came_in():
    """Gaps before the alignment's end, one whose context reaches past it and one after it, on a swaying
    base: the stream fed message by message and in large blocks gives the same checks (the node and
    replay feed it so)."""
    data = short_sim_dict(duration_s=40.0, rest_s=5.0, move_deg=300.0, move_s=35.0)
    data["motion"] = {"sway": [{"axis": "pitch", "amplitude_deg": 0.05, "period_s": 6.0}]}
    sim = Simulator(load_sim_config(data), seed=2)
    cfg = dataclasses.replace(alignment_config_for(sim), coarse_s=20.0, fine_s=15.0, reuse_s=0.0)
    blk = sim.all_samples()
    t = (blk.stamp_ns - blk.stamp_ns[0]) * 1e-9
    lost = set(np.flatnonzero(((t > 25.0) & (t < 25.2)) | ((t > 34.6) & (t < 34.75))
                              | ((t > 37.0) & (t < 37.3))).tolist())
    ev = [e if not (e[0] == "i" and i // 2 in lost) else None for i, e in enumerate(sample_events(blk))]
    results = [replay_events(ev, cfg, sim.truth, process_every=k) for k in (1, 997, 20000)]
    checks = [{k: v for k, v in r.checks.items() if "gap" in k or "bridging" in k} for r in results]
    assert checks[0]["gaps_bridged"] == 2 and checks[0]["bridging_error_arcsec"] > 0.05
    assert checks[1] == checks[0] and checks[2] == checks[0]
    assert [r.estimator_reasons for r in results[1:]] == [results[0].estimator_reasons] * 2


@pytest.mark.slow
def test_a_gap_judged_the_same_whatever_the_processing_cadence():
    """The node-parity scenario with 100 zero-stamped IMU messages (a 1-s gap at 20 s), its bytes given
    to the stream with process() after every message or every 400: the same bridging figures (the
    context's first sample had been dropped with a whole chunk: 0.0960" against 0.0930")."""
    import parity

    sim = parity.scenario_sim()
    msgs = parity.CASES["100 zero stamps"].messages(sim)
    cfg = dataclasses.replace(alignment_config_for(sim), **parity.ALIGN)
    figures = []
    for every in (1, 400):
        st = AlignmentStream(cfg)
        st.set_site(sim.truth.lat_deg, sim.truth.lon_deg, sim.truth.h_m)
        st.set_reference(sim.truth.q_bn_xyzw)
        for i, m in enumerate(msgs):
            st.add_imu_cdr(m.data) if m.kind == parity.IMU else st.add_joint_cdr(m.data)
            if i % every == 0:
                st.process()
        r = st.finish()
        c = r.checks
        figures.append((c["gaps_bridged"], c["bridging_error_arcsec"], c["gap_lsq_sigma_arcsec"]))
    assert figures[0][0] == 1 and figures[1] == figures[0]


def _with_gap(motion, t0: float, T: float):
    """Table 1 run (noise on) with the IMU samples of [t0, t0 + T) lost: result and truth."""
    sim = Simulator(load_sim_config(TABLE1, {"motion": motion} if motion else None), seed=1)
    blk = sim.all_samples()
    t = (blk.stamp_ns - blk.stamp_ns[0]) * 1e-9
    lost = set(np.flatnonzero((t >= t0) & (t < t0 + T)).tolist())
    ev = [e if not (e[0] == "i" and i // 2 in lost) else None for i, e in enumerate(sample_events(blk))]
    return replay_events(ev, alignment_config_for(sim), sim.truth, process_every=1000), sim.truth


@pytest.mark.slow
def test_a_gap_during_sway_spoils_the_kalman_dov_and_a_gap_on_a_still_base_does_not():
    """0.5 s lost at 80 s in the PSINS demo's sway: the Kalman DOV (2.6" off with a 1-sigma of 0.16"
    before this check) is spoiled with the gap named; whatever stays valid is within 3 sigma. 1 s lost
    on a still base: nothing spoiled, the result valid."""
    res, tr = _with_gap({"sway": SWAY}, 80.1, 0.5)
    assert res.checks["gaps_bridged"] == 1 and res.checks["bridging_error_arcsec"] > 5.0
    assert any("bridged while the base moved" in w for w in res.estimator_reasons.get("kalman", []))
    for name, est in res.dov.items():
        if name not in res.estimator_reasons:
            assert abs(est.eta_rad - tr.eta_rad) < 3 * est.eta_sigma_rad
            assert abs(est.xi_rad - tr.xi_rad) < 3 * est.xi_sigma_rad
    assert not res.attitude_valid
    still, _ = _with_gap(None, 150.3, 1.0)
    assert still.valid and still.attitude_valid and not still.estimator_reasons
    assert still.checks["gaps_bridged"] == 1 and still.checks["bridging_error_arcsec"] < 1.0


@pytest.mark.slow
def test_a_gap_in_linear_vibration_widens_the_lsq_sigma_and_spoils_the_kalman_dov():
    """1 s lost at 150 s under 0.05 g at 10-45 Hz: the lsq DOV (0.5" off, 3.4 sigma, before this
    check) stays within 3 of its widened sigma; the Kalman DOV (31" off) is spoiled."""
    vib = [{"axis": "z", "amplitude_g": 0.05, "frequency_hz": 30.0},
           {"axis": "x", "amplitude_g": 0.05, "frequency_hz": 45.0, "phase_deg": 30.0},
           {"axis": "y", "amplitude_g": 0.05, "frequency_hz": 10.3, "phase_deg": 60.0}]
    res, tr = _with_gap({"linear_vibration": vib}, 150.3, 1.0)
    assert res.checks["gap_lsq_sigma_arcsec"] > 0.2
    assert any("bridged while the base accelerated" in w for w in res.estimator_reasons.get("kalman", []))
    lsq = res.dov["lsq"]
    assert res.dov_primary == "lsq" and res.valid
    assert abs(lsq.eta_rad - tr.eta_rad) < 3 * lsq.eta_sigma_rad
    assert abs(lsq.xi_rad - tr.xi_rad) < 3 * lsq.xi_sigma_rad
