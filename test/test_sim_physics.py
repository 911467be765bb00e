"""Physics of the simulator: gravity, DOV, Earth rate, attitude conventions, stamps, speed.

Reference values are computed here independently of imu_sim_ros (own rotations, own formulas).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from dov_align_ros.core.units import ARCSEC
from imu_sim_ros.config import load_sim_config
from imu_sim_ros.simulator import Simulator
from support import ERROR_FREE, TABLE1

DEG = math.pi / 180.0
OMEGA_IE = 7.292115e-5


def ideal_cfg(**overrides):
    """Table 1 scenario with every sensor error off, plus dotted-key overrides."""
    return load_sim_config(TABLE1, {"imu": ERROR_FREE, **overrides})


def axis_rot(axis: str, ang: float) -> np.ndarray:
    """Active rotation by Rodrigues' formula (independent of imu_sim_ros.attitude)."""
    k = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}[axis]
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K


def C_b_n_ref(pitch_deg: float, roll_deg: float, heading_deg: float) -> np.ndarray:
    return axis_rot("z", -heading_deg * DEG) @ axis_rot("x", pitch_deg * DEG) @ axis_rot("y", roll_deg * DEG)


def eq2_ref(lat_deg: float, h_m: float) -> float:
    L = lat_deg * DEG
    return (
        9.780327 * (1 + 0.00527094 * math.sin(L) ** 2 + 0.0000232718 * math.sin(2 * L) ** 2) - 0.3086e-5 * h_m
    )


def somigliana_ref(lat_deg: float, h_m: float) -> float:
    s2 = math.sin(lat_deg * DEG) ** 2
    return 9.7803253359 * (1 + 0.00193185265241 * s2) / math.sqrt(1 - 0.00669437999013 * s2) - 3.086e-6 * h_m


# ---------------------------------------------------------------------------------------------- gravity


@pytest.mark.parametrize("model,ref", [("paper_eq2", eq2_ref), ("somigliana", somigliana_ref)])
@pytest.mark.parametrize(
    "lat_deg,h_m,anomaly_mgal", [(34.03, 0.0, 0.0), (-61.5, 812.0, 50.0), (5.0, -20.0, -30.0)]
)
def test_static_specific_force_magnitude_is_gravity(model, ref, lat_deg, h_m, anomaly_mgal):
    cfg = ideal_cfg(
        **{
            "gravity.model": model,
            "gravity.anomaly_mgal": anomaly_mgal,
            "site.latitude_deg": lat_deg,
            "site.height_m": h_m,
            "turntable": {"profile": "static"},
            "time.duration_s": 5.0,
        }
    )
    sim = Simulator(cfg)
    g = ref(lat_deg, h_m) + anomaly_mgal * 1e-5
    assert sim.truth.g_mps2 == pytest.approx(g, rel=1e-12)
    assert sim.truth.dg_mps2 == pytest.approx(anomaly_mgal * 1e-5, abs=1e-15)
    blk = sim.all_samples()
    mag = np.linalg.norm(blk.f_p, axis=1)
    np.testing.assert_allclose(mag, g, rtol=1e-9, atol=0)


def test_paper_eq2_hand_value_at_45_deg():
    # sin^2(45 deg) = 1/2, sin^2(90 deg) = 1: g0 = 9.780327 (1 + 0.00263547 + 0.0000232718) - 0.3086e-5 * 100
    # 9.780327 * 1.0026587418 = 9.780327 + 0.0260033642 = 9.8063303642; minus 0.0003086
    hand = 9.8060217642
    assert 9.780327 * 1.0026587418 - 0.0003086 == pytest.approx(hand, abs=1e-10)
    sim = Simulator(ideal_cfg(**{"site.latitude_deg": 45.0, "site.height_m": 100.0, "time.duration_s": 1.0}))
    assert sim.truth.g0_mps2 == pytest.approx(hand, abs=1e-9)
    np.testing.assert_allclose(np.linalg.norm(sim.all_samples().f_p, axis=1), hand, rtol=1e-9)


def test_somigliana_equator_and_pole():
    # WGS-84 defining normal gravity at the equator and the derived value at the poles.
    for lat, expect in [(0.0, 9.7803253359), (90.0, 9.8321849378), (-90.0, 9.8321849378)]:
        sim = Simulator(
            ideal_cfg(**{"site.latitude_deg": lat, "gravity.model": "somigliana", "time.duration_s": 1.0})
        )
        assert sim.truth.g0_mps2 == pytest.approx(expect, abs=2e-10)


def test_models_differ_by_known_amount():
    # eq. (2) (an older formula) and WGS-84 Somigliana differ by ~15 mGal at 34 N (catches a swapped model).
    a = Simulator(ideal_cfg(**{"time.duration_s": 1.0})).truth.g0_mps2
    b = Simulator(ideal_cfg(**{"gravity.model": "somigliana", "time.duration_s": 1.0})).truth.g0_mps2
    assert 1e-5 < abs(a - b) < 5e-4
    assert a == pytest.approx(eq2_ref(34.03, 0.0), abs=1e-12)
    assert b == pytest.approx(somigliana_ref(34.03, 0.0), abs=1e-12)


# ---------------------------------------------------------------------------------------------- DOV


@pytest.mark.parametrize("eta,xi", [(5.0, 18.0), (5.0, -10.0), (-30.0, 0.0), (0.0, 0.0)])
@pytest.mark.parametrize("pitch,roll,heading", [(10.0, 0.0, 30.0), (-3.0, 7.0, 250.0)])
def test_dov_is_horizontal_part_of_specific_force_with_rotation(eta, xi, pitch, roll, heading):
    cfg = ideal_cfg(
        **{
            "dov": {"eta_arcsec": eta, "xi_arcsec": xi},
            "attitude": {"pitch_deg": pitch, "roll_deg": roll, "heading_deg": heading},
            "time.duration_s": 90.0,
            "turntable": {"profile": "continuous", "start_s": 10.0, "duration_s": 60.0, "angle_deg": 700.0},
        }
    )
    sim = Simulator(cfg)
    blk = sim.all_samples()
    assert np.ptp(blk.theta) > 10.0  # the table really turns, ramps included
    Cbn = C_b_n_ref(pitch, roll, heading)
    Cpn = np.array([Cbn @ axis_rot("z", th) for th in blk.theta[::7]])
    f_n = np.einsum("nij,nj->ni", Cpn, blk.f_p[::7])
    g = sim.truth.g_mps2
    np.testing.assert_allclose(f_n[:, 0] / g / ARCSEC, eta, atol=1e-4)
    np.testing.assert_allclose(f_n[:, 1] / g / ARCSEC, xi, atol=1e-4)
    assert np.all(f_n[:, 2] > 0.999 * g)  # specific force points up


def test_truth_vectors():
    sim = Simulator(ideal_cfg(**{"time.duration_s": 1.0}))
    t = sim.truth
    L = 34.03 * DEG
    np.testing.assert_allclose(
        t.omega_ie_n, [0.0, OMEGA_IE * math.cos(L), OMEGA_IE * math.sin(L)], atol=1e-18
    )
    u = np.array([5.0 * ARCSEC, 18.0 * ARCSEC, 1.0])
    np.testing.assert_allclose(t.f_n, t.g_mps2 * u / np.linalg.norm(u), rtol=1e-14)
    assert t.eta_rad == pytest.approx(5.0 * ARCSEC) and t.xi_rad == pytest.approx(18.0 * ARCSEC)
    assert (t.lat_deg, t.h_m) == (34.03, 0.0)


# ---------------------------------------------------------------------------------------------- gyro


@pytest.mark.parametrize(
    "profile", [{"profile": "static"}, {"profile": "dual_position"}, {"profile": "continuous"}]
)
def test_gyro_is_earth_rate_plus_table_rate(profile):
    cfg = ideal_cfg(**{"turntable": profile, "site.latitude_deg": -23.4})
    sim = Simulator(cfg)
    L = -23.4 * DEG
    w_n = np.array([0.0, OMEGA_IE * math.cos(L), OMEGA_IE * math.sin(L)])
    Cbn = C_b_n_ref(10.0, 0.0, 30.0)
    for blk in sim.blocks(9000):
        sel = slice(None, None, 13)
        expect = np.array([(Cbn @ axis_rot("z", th)).T @ w_n for th in blk.theta[sel]])
        expect[:, 2] += blk.theta_dot[sel]
        np.testing.assert_allclose(blk.omega_p[sel], expect, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------------------- attitude


def test_euler_convention_geometry():
    t = Simulator(ideal_cfg(**{"attitude": {"pitch_deg": 10.0, "roll_deg": 0.0, "heading_deg": 30.0}})).truth
    front = t.C_b_n[:, 1]
    assert math.degrees(math.atan2(front[0], front[1])) == pytest.approx(30.0)  # azimuth clockwise from north
    assert math.degrees(math.asin(front[2])) == pytest.approx(10.0)  # nose up
    t = Simulator(ideal_cfg(**{"attitude": {"pitch_deg": 0.0, "roll_deg": 20.0, "heading_deg": 0.0}})).truth
    right = t.C_b_n[:, 0]
    assert right[2] == pytest.approx(-math.sin(20 * DEG))  # right wing down
    assert right[0] == pytest.approx(math.cos(20 * DEG))
    t = Simulator(
        ideal_cfg(**{"attitude": {"pitch_deg": -4.0, "roll_deg": 13.0, "heading_deg": 301.0}})
    ).truth
    np.testing.assert_allclose(t.C_b_n, C_b_n_ref(-4.0, 13.0, 301.0), atol=1e-15)
    assert (t.pitch_deg, t.roll_deg, t.heading_deg) == pytest.approx((-4.0, 13.0, 301.0))


def quat_rotate(q_xyzw, v):
    q = np.asarray(q_xyzw[:3])
    w = q_xyzw[3]
    return v + 2 * w * np.cross(q, v) + 2 * np.cross(q, np.cross(q, v))


@pytest.mark.parametrize("pitch,roll,heading", [(10.0, 0.0, 30.0), (-60.0, 170.0, 200.0), (0.0, 0.0, 180.0)])
def test_quaternion_rotates_b_into_n(pitch, roll, heading):
    t = Simulator(ideal_cfg(attitude={"pitch_deg": pitch, "roll_deg": roll, "heading_deg": heading})).truth
    q = t.q_bn_xyzw
    assert q.shape == (4,) and q[3] >= 0 and np.linalg.norm(q) == pytest.approx(1.0)
    for v in np.eye(3):
        np.testing.assert_allclose(quat_rotate(q, v), C_b_n_ref(pitch, roll, heading) @ v, atol=1e-14)


def test_quaternion_attitude_input_equals_euler():
    euler = Simulator(
        ideal_cfg(
            **{
                "time.duration_s": 20.0,
                "turntable": {"profile": "continuous", "start_s": 1.0, "duration_s": 15.0, "angle_deg": 90.0},
            }
        )
    )
    q = [float(v) for v in euler.truth.q_bn_xyzw]
    qsim = Simulator(euler.cfg.replace(attitude={"q_bn_xyzw": [-v for v in q]}))  # -q is the same rotation
    np.testing.assert_allclose(qsim.truth.C_b_n, euler.truth.C_b_n, atol=1e-15)
    np.testing.assert_allclose(qsim.truth.q_bn_xyzw, q, atol=1e-15)
    assert qsim.truth.pitch_deg == pytest.approx(10.0)
    assert qsim.truth.roll_deg == pytest.approx(0.0, abs=1e-12)
    assert qsim.truth.heading_deg == pytest.approx(30.0)
    a, b = euler.all_samples(), qsim.all_samples()
    np.testing.assert_allclose(b.f_p, a.f_p, atol=1e-13)
    np.testing.assert_allclose(b.omega_p, a.omega_p, atol=1e-17)


# ---------------------------------------------------------------------------------------------- stamps


@pytest.mark.parametrize("rate", [100.0, 1.0, 2000.0, 1024.0, 333.0, 99.9, 250.0])
def test_stamps_are_start_plus_rounded_k_over_rate(rate):
    cfg = ideal_cfg(**{"time.rate_hz": rate, "time.duration_s": 30.0, "time.start_time_s": 1700000000.0})
    sim = Simulator(cfg)
    assert sim.start_ns == 1_700_000_000 * 10**9
    assert sim.n_samples == round(30.0 * rate)
    stamps = np.concatenate([b.stamp_ns for b in sim.blocks(777)])
    assert stamps.dtype == np.int64 and len(stamps) == sim.n_samples
    expect = [sim.start_ns + round(k * 10**9 / rate) for k in range(sim.n_samples)]
    assert stamps.tolist() == expect
    t_s = np.concatenate([b.t_s for b in sim.blocks(5000)])
    np.testing.assert_allclose(t_s, (stamps - sim.start_ns) / 1e9, rtol=0, atol=1e-12)


def test_fractional_epoch_and_large_index():
    sim = Simulator(ideal_cfg(**{"time.start_time_s": 1700000000.25, "time.rate_hz": 100.0}))
    assert sim.start_ns == 1_700_000_000_250_000_000
    k = np.array([0, 1, 10**9 + 7])
    from imu_sim_ros.simulator import sample_offsets_ns

    assert sample_offsets_ns(k, 100.0).tolist() == [0, 10_000_000, (10**9 + 7) * 10_000_000]
    assert sample_offsets_ns(np.array([1, 3]), 1024.0).tolist() == [round(1e9 / 1024), round(3e9 / 1024)]


# ---------------------------------------------------------------------------------------------- speed


def test_six_minutes_at_100_hz_is_fast():
    cfg = load_sim_config(
        TABLE1,
        {
            "imu.encoder_noise_arcsec": 1.0,
            "imu.accel_lever_arm_m": [[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]],
        },
    )
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        sim = Simulator(cfg)
        n = sum(len(b) for b in sim.blocks(10000))
        best = min(best, time.perf_counter() - t0)
    assert n == 36000
    assert best < 0.5, f"6 min at 100 Hz took {best:.3f} s"
