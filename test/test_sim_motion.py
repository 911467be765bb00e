"""Base motion in the simulator: attitude, rates and accelerations against numerical derivatives of the
truth, the ideal sensors against the model built from those derivatives, the reference attitude, the
noise and block-size contracts, a still base unchanged bit for bit, and the config's validation.

References are built here with the test's own rotations (Rodrigues) and finite differences.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from imu_sim_ros.config import ConfigError, SimConfig, load_sim_config
from imu_sim_ros.config_motion import MotionConfig
from imu_sim_ros.sensors import STREAM_ACCEL, STREAM_GYRO, ChunkedNormal, measure_accel, measure_gyro
from imu_sim_ros.simulator import Simulator
from imu_sim_ros.truth import ideal_gyro, ideal_specific_force
from support import ERROR_FREE, ROOT, TABLE1

DEG = math.pi / 180.0
ARCSEC = DEG / 3600.0
OMEGA_IE = 7.292115e-5
G_STD = 9.80665

LARGE_SWAY = [  # tens of degrees at short periods: any small-angle shortcut fails here
    {"axis": "pitch", "amplitude_deg": 40.0, "period_s": 3.0, "phase_deg": 10.0},
    {"axis": "roll", "amplitude_deg": 30.0, "period_s": 4.0},
    {"axis": "yaw", "amplitude_deg": 60.0, "period_s": 7.0, "phase_deg": 70.0},
]
MOTIONS = {
    "psins_sway": {"sway": [{"axis": "pitch", "amplitude_deg": 5.0, "period_s": 15.0},
                            {"axis": "roll", "amplitude_deg": 3.0, "period_s": 12.0},
                            {"axis": "yaw", "amplitude_deg": 2.0, "period_s": 30.0}],
                   "lever_arm_m": [0.0, 0.0, 1.0]},
    "large_sway": {"sway": LARGE_SWAY, "lever_arm_m": [0.2, -0.3, 1.0]},
    "vibration": {"angular_vibration": [{"axis": "roll", "amplitude_arcsec": 10.0, "frequency_hz": 20.0},
                                        {"axis": "yaw", "amplitude_arcsec": 5.0, "frequency_hz": 30.0}],
                  "linear_vibration": [{"axis": "z", "amplitude_g": 0.05, "frequency_hz": 30.0},
                                       {"axis": "x", "amplitude_g": 0.02, "frequency_hz": 11.0,
                                        "phase_deg": 40.0}],
                  "lever_arm_m": [0.0, 0.1, 0.5]},
    "boat": {"random_sway": {"sigma_deg": [1.0, 1.0, 0.3], "period_band_s": [6.0, 10.0], "components": 16},
             "translation": [{"axis": "up", "amplitude_m": 1.0, "period_s": 8.0},
                             {"axis": "north", "amplitude_m": 0.5, "period_s": 7.0, "phase_deg": 30.0}],
             "lever_arm_m": [0.3, 0.0, 1.5]},
    "bumps": {"sway": LARGE_SWAY[:1],
              "bumps": [{"time_s": 5.0, "duration_s": 0.5, "rotation_arcsec": [2e4, -1e4, 3e4]},
                        {"time_s": 5.2, "duration_s": 1.0, "rotation_arcsec": [-3e4, 1e4, 2e4]}],
              "lever_arm_m": [0.0, 0.0, 1.0]},
}


def moving_cfg(motion: dict, imu: dict | None = None, **overrides) -> SimConfig:
    """Table 1 (still 10 s, then turning) over 20 s, sensor errors off unless given, with `motion`."""
    base = {"imu": {**ERROR_FREE, **(imu or {})}, "time.duration_s": 20.0,
            "turntable": {"sequence": [{"rest_s": 10.0}, {"move_deg": 90.0, "duration_s": 10.0}]},
            "motion": motion}
    return load_sim_config(TABLE1, {**base, **overrides})


def axis_rot(axis: int, ang: np.ndarray) -> np.ndarray:
    """Active rotations about axis 0/1/2 by Rodrigues' formula, (N,) -> (N,3,3)."""
    k = np.eye(3)[axis]
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.asarray(ang, dtype=float)[:, None, None]
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * (K @ K)


def rodrigues(v: np.ndarray) -> np.ndarray:
    ang = np.linalg.norm(v)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]]) / ang
    return np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * (K @ K)


def euler_C(pitch_deg: float, roll_deg: float, heading_deg: float) -> np.ndarray:
    """Rz(-heading) Rx(pitch) Ry(roll), the project's convention, from Rodrigues rotations."""
    one = [np.array([a * DEG]) for a in (-heading_deg, pitch_deg, roll_deg)]
    return axis_rot(2, one[0])[0] @ axis_rot(0, one[1])[0] @ axis_rot(1, one[2])[0]


def vee(W: np.ndarray) -> np.ndarray:
    """The vector of the antisymmetric part of W (N,3,3)."""
    return 0.5 * np.stack([W[:, 2, 1] - W[:, 1, 2], W[:, 0, 2] - W[:, 2, 0], W[:, 1, 0] - W[:, 0, 1]], -1)


def d1(f, t: np.ndarray, h: float) -> np.ndarray:
    """Fourth-order central first difference of f at t."""
    return (-f(t + 2 * h) + 8 * f(t + h) - 8 * f(t - h) + f(t - 2 * h)) / (12 * h)


def d2(f, t: np.ndarray, h: float) -> np.ndarray:
    """Fourth-order central second (double) difference of f at t."""
    return (-f(t + 2 * h) + 16 * f(t + h) - 30 * f(t) + 16 * f(t - h) - f(t - 2 * h)) / (12 * h * h)


def rate_from_attitude(sim: Simulator, t: np.ndarray, h: float) -> np.ndarray:
    """omega from C^T dC/dt, dC/dt by central differences of the truth attitude."""
    C = sim.base_C_b_n(t)
    return vee(np.einsum("nji,njk->nik", C, d1(sim.base_C_b_n, t, h)))


def rz_T(theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("nji,nj->ni", axis_rot(2, theta), v)


def away_from_kinks(sim: Simulator, t: np.ndarray) -> np.ndarray:
    """A mask of the instants more than 1 ms from a bump's start or end (its ramp's third derivative
    jumps there, so a difference across it is not the derivative)."""
    kinks = [b.time_s for b in sim.motion.bumps] + [b.time_s + b.duration_s for b in sim.motion.bumps]
    return np.all(np.abs(t[:, None] - np.array(kinks + [-1.0])[None, :]) > 1e-3, axis=1)


TIMES = np.linspace(0.05, 19.95, 2001)
H_STEP = 1e-4  # s: the differences' truncation and rounding errors are both ~1e-10 here (rates), 1e-7 (accel)


# ---------------------------------------------------------------------------------------------- attitude


def test_attitude_is_centre_bumps_and_euler_angles_in_the_project_convention():
    sim = Simulator(moving_cfg(MOTIONS["bumps"]))
    C0 = axis_rot(2, np.array([-30.0 * DEG]))[0] @ axis_rot(0, np.array([10.0 * DEG]))[0]  # Table 1 attitude
    np.testing.assert_allclose(sim.truth.C_b_n_centre, C0, atol=1e-15)
    t = np.array([0.0, 1.3, 4.99, 12.0, 19.0])
    sway = LARGE_SWAY[0]
    pitch = sway["amplitude_deg"] * DEG * np.sin(2 * math.pi * t / sway["period_s"] + sway["phase_deg"] * DEG)
    E = axis_rot(0, pitch)  # pitch only: Rz(0) Rx(pitch) Ry(0)
    B = np.eye(3)
    after = t > 6.2  # both bumps complete
    for b in MOTIONS["bumps"]["bumps"]:
        B = B @ rodrigues(np.array(b["rotation_arcsec"]) * ARCSEC)
    want = np.where(after[:, None, None], C0 @ B @ E, C0 @ E)
    np.testing.assert_allclose(sim.base_C_b_n(t), want, atol=1e-14)
    # a yaw sway increases the heading, pitch lifts the nose, roll lowers the right wing
    one = Simulator(moving_cfg({"sway": [{"axis": "yaw", "amplitude_deg": 20.0, "period_s": 4.0},
                                         {"axis": "pitch", "amplitude_deg": 7.0, "period_s": 4.0},
                                         {"axis": "roll", "amplitude_deg": 5.0, "period_s": 4.0}]},
                               attitude={"pitch_deg": 0.0, "roll_deg": 0.0, "heading_deg": 0.0}))
    C = one.base_C_b_n(1.0)[0]  # a quarter period: 20 deg yaw, 7 deg pitch, 5 deg roll
    want = euler_C(7.0, 5.0, 20.0)
    np.testing.assert_allclose(C, want, atol=1e-14)
    assert math.degrees(math.atan2(C[0, 1], C[1, 1])) == pytest.approx(20.0)


@pytest.mark.parametrize("name", sorted(MOTIONS))
def test_base_rate_and_acceleration_match_differences_of_the_truth_attitude(name):
    sim = Simulator(moving_cfg(MOTIONS[name]))
    w = sim.base_omega_nb_b(TIMES)
    assert np.max(np.abs(w)) > 1e-4  # the base really turns
    np.testing.assert_allclose(rate_from_attitude(sim, TIMES, H_STEP), w, rtol=0, atol=2e-9)
    np.testing.assert_allclose(d1(sim.base_omega_nb_b, TIMES, H_STEP), sim.base_alpha_nb_b(TIMES),
                               rtol=0, atol=5e-9)


def test_large_angle_rates_are_not_the_small_angle_euler_rates():
    """At tens of degrees the exact body rate differs from [pitch', roll', -yaw'] by a lot: the check
    above would catch a small-angle model."""
    sim = Simulator(moving_cfg({"sway": LARGE_SWAY}))
    ang, rate, _ = sim.motion.euler_angles(TIMES)
    small = np.column_stack([rate[:, 0], rate[:, 1], -rate[:, 2]])
    assert np.max(np.abs(small - sim.base_omega_nb_b(TIMES))) > 0.3  # rad/s
    np.testing.assert_allclose(rate_from_attitude(sim, TIMES, H_STEP), sim.base_omega_nb_b(TIMES), atol=2e-9)


@pytest.mark.parametrize("name", sorted(MOTIONS))
def test_imu_velocity_and_acceleration_match_differences_of_its_position(name):
    sim = Simulator(moving_cfg(MOTIONS[name]))
    a = sim.imu_accel_n(TIMES)
    assert np.max(np.abs(a)) > 1e-3
    np.testing.assert_allclose(d1(sim.imu_position_n, TIMES, H_STEP), sim.imu_velocity_n(TIMES), rtol=0,
                               atol=1e-9)
    h2 = 2e-4  # double differences: rounding |p| eps / h^2 and truncation h^4 p^(6) / 90 both ~1e-7 m/s^2
    np.testing.assert_allclose(d2(sim.imu_position_n, TIMES, h2), a, rtol=0, atol=5e-7)


def test_linear_vibration_displacement_is_bounded_and_zero_mean():
    vib = [{"axis": "z", "amplitude_g": 0.05, "frequency_hz": 30.0}]
    sim = Simulator(moving_cfg({"linear_vibration": vib},
                               attitude={"pitch_deg": 0.0, "roll_deg": 0.0, "heading_deg": 0.0}))
    t = np.arange(0.0, 1.0, 1e-4)
    z = sim.imu_position_n(t)[:, 2]
    w = 2 * math.pi * 30.0
    assert np.max(np.abs(z)) == pytest.approx(0.05 * G_STD / w**2, rel=1e-6)  # 13.8 um
    assert abs(np.mean(z)) < 1e-9
    assert np.max(np.abs(sim.imu_accel_n(t)[:, 2])) == pytest.approx(0.05 * G_STD, rel=1e-6)


# ---------------------------------------------------------------------------------------------- sensors


@pytest.mark.parametrize("name", sorted(MOTIONS))
def test_ideal_sensors_equal_the_moving_base_model_built_from_differences(name):
    sim = Simulator(moving_cfg(MOTIONS[name]))
    t = sim.times_s()[5::7]
    t = t[away_from_kinks(sim, t)]
    ideal = sim.ideal(t)
    tr = sim.truth
    lat = tr.lat_deg * DEG
    w_ie = np.array([0.0, OMEGA_IE * math.cos(lat), OMEGA_IE * math.sin(lat)])
    up = np.array([tr.eta_rad, tr.xi_rad, 1.0])
    f_static = tr.g_mps2 * up / np.linalg.norm(up)
    C = sim.base_C_b_n(t)
    th, thd = sim.truth_theta(t), sim.truth_theta_dot(t)
    a_n = d2(sim.imu_position_n, t, 2e-4)
    v_n = d1(sim.imu_position_n, t, H_STEP)
    f_n = f_static + a_n + 2 * np.cross(w_ie, v_n)
    f_want = rz_T(th, np.einsum("nji,nj->ni", C, f_n))
    np.testing.assert_allclose(ideal.f_p, f_want, rtol=0, atol=1e-6)  # 0.1 ug
    w_want = rz_T(th, np.einsum("nji,j->ni", C, w_ie) + rate_from_attitude(sim, t, H_STEP))
    w_want[:, 2] += thd
    np.testing.assert_allclose(ideal.omega_p, w_want, rtol=0, atol=3e-9)
    # the Coriolis term is in: 2 omega_ie x v is up to ~1e-4 m/s^2 with metres at wave periods
    if name == "boat":
        assert np.max(np.abs(2 * np.cross(w_ie, v_n))) > 5e-5


def test_size_effect_on_a_moving_base_is_the_rigid_body_acceleration_of_each_accelerometer():
    """Accelerometer axis i at r_i (in p) reads the specific force of its own point: the IMU point's
    plus the base's and the table's rotation acting on r_i (Earth-rate parts excluded, as documented)."""
    arm = [[0.1, 0.02, 0.0], [-0.03, 0.08, 0.01], [0.02, 0.0, 0.06]]
    motion = {"sway": LARGE_SWAY, "bumps": MOTIONS["bumps"]["bumps"], "lever_arm_m": [0.0, 0.0, 1.0]}
    sim = Simulator(moving_cfg(motion, imu={"accel_lever_arm_m": arm}))
    ref = Simulator(moving_cfg(motion))
    k = np.arange(3, sim.n_samples, 11)
    k = k[away_from_kinks(sim, sim.times_s()[k])]
    t = sim.times_s()[k]
    got = sim.all_samples().f_p[k] - ref.all_samples().f_p[k]  # the size-effect part alone

    def C_p_n(tt):
        return sim.truth_C_p_n(tt)

    for i in range(3):
        r = np.array(arm[i])

        def offset_n(tt, r=r):
            return np.einsum("nij,j->ni", C_p_n(tt), r)

        extra_n = d2(offset_n, t, 2e-4)  # acceleration of the axis point relative to the IMU point
        want = np.einsum("nji,nj->ni", C_p_n(t), extra_n)[:, i]
        assert np.max(np.abs(want)) > 1e-3
        np.testing.assert_allclose(got[:, i], want, rtol=0, atol=2e-7)


# ---------------------------------------------------------------------------------------------- reference


def sample_mean(sim: Simulator, t: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(sim.base_C_b_n(t)).mean().as_matrix()


def test_reference_is_the_chordal_mean_of_the_sampled_attitudes_and_stops_at_the_first_bump():
    motion = {"sway": [{"axis": "pitch", "amplitude_deg": 5.0, "period_s": 15.0},
                       {"axis": "roll", "amplitude_deg": 3.0, "period_s": 12.0},
                       {"axis": "yaw", "amplitude_deg": 2.0, "period_s": 30.0}],
              "bumps": [{"time_s": 13.0, "duration_s": 0.5, "rotation_arcsec": [300.0, -100.0, 200.0]}]}
    sim = Simulator(moving_cfg(motion))
    t = sim.times_s()
    before = t[t < 13.0]
    want = sample_mean(sim, before)
    np.testing.assert_allclose(sim.truth.C_b_n, want, rtol=0, atol=1e-13)
    np.testing.assert_allclose(sim.reference_C_b_n(), want, rtol=0, atol=1e-13)
    q = Rotation.from_matrix(want).as_quat()
    np.testing.assert_allclose(sim.truth.q_bn_xyzw, q * np.sign(q[3]), atol=1e-13)
    # the second-order sway terms move the mean off the centre by arcseconds to arcminutes
    off = np.linalg.norm(Rotation.from_matrix(sim.truth.C_b_n_centre.T @ want).as_rotvec()) / ARCSEC
    assert off > 10.0
    # the mean over all samples (bump included) is another attitude: the cut matters
    whole = sample_mean(sim, t)
    np.testing.assert_allclose(sim.reference_C_b_n(cut_at_bump=False), whole, atol=1e-13)
    assert np.linalg.norm(Rotation.from_matrix(whole.T @ want).as_rotvec()) / ARCSEC > 50.0
    # an explicit window: exactly the samples an experiment that stops early used
    early = t[(t >= 2.0) & (t < 9.5)]
    np.testing.assert_allclose(sim.reference_C_b_n(2.0, 9.5), sample_mean(sim, early), atol=1e-13)
    assert sim.reference_window_s(t_end_s=19.0) == (0.0, 13.0)
    # the Euler angles of the truth are those of the reference
    p, r, h = sim.truth.pitch_deg, sim.truth.roll_deg, sim.truth.heading_deg
    np.testing.assert_allclose(euler_C(p, r, h), want, atol=1e-13)
    with pytest.raises(ValueError, match="no sample instant"):
        sim.reference_C_b_n(14.0, 15.0)


def test_motion_summary_reports_the_rotation_bumps_lever_arm_and_translation():
    motion = {"bumps": [{"time_s": 12.0, "duration_s": 0.5, "rotation_arcsec": [30.0, 0.0, 40.0]}],
              "translation": [{"axis": "up", "amplitude_m": 1.0, "period_s": 8.0},
                              {"axis": "east", "amplitude_m": 0.5, "period_s": 6.0}],
              "lever_arm_m": [0.0, 0.0, 1.0]}
    sim = Simulator(moving_cfg(motion))
    s = sim.motion_summary()
    assert s["active"] is True
    assert s["bumps"] == [{"time_s": 12.0, "duration_s": 0.5, "size_arcsec": 50.0,
                           "rotation_arcsec": [30.0, 0.0, 40.0]}]
    assert s["rotation_peak_arcsec"] == pytest.approx(50.0, rel=1e-9)  # still before, 50" after the bump
    t = sim.times_s()
    share = np.mean(t >= 12.5)
    assert s["rotation_rms_arcsec"] == pytest.approx(50.0 * math.sqrt(share), rel=0.02)  # plus the ramp
    assert s["lever_arm_m"] == [0.0, 0.0, 1.0]
    assert s["translation_amplitude_m"] == {"east": 0.5, "north": 0.0, "up": 1.0}
    assert s["reference_window_s"] == [0.0, 12.0]
    np.testing.assert_array_equal(sim.truth.C_b_n, sim.truth.C_b_n_centre)  # still before the bump
    still = Simulator(moving_cfg({})).motion_summary()
    assert still["active"] is False and still["rotation_rms_arcsec"] == 0.0 and still["bumps"] == []


# ---------------------------------------------------------------------------------------------- contracts


def test_block_size_independence_with_motion_and_sensor_errors():
    motion = {**MOTIONS["boat"], **MOTIONS["vibration"], "bumps": MOTIONS["bumps"]["bumps"]}
    imu = {"noise": True, "gyro_arw_dpsh": [0.001] * 3, "accel_vrw_ug_rthz": [10.0] * 3,
           "gyro_bias_instability_dph": [0.003] * 3,
           "accel_lever_arm_m": [[0.05, 0, 0], [0, 0.05, 0], [0, 0, 0.05]],
           "encoder_noise_arcsec": 1.0}
    sim = Simulator(moving_cfg(motion, imu=imu), seed=11)
    whole = sim.all_samples()
    again = Simulator(moving_cfg(motion, imu=imu), seed=11)
    parts = list(again.blocks(777))
    for field in ("stamp_ns", "omega_p", "f_p", "theta", "theta_dot"):
        joined = np.concatenate([getattr(b, field) for b in parts])
        np.testing.assert_array_equal(joined, getattr(whole, field))


@pytest.mark.slow
def test_random_sway_is_seeded_on_its_own_stream_and_has_the_configured_rms():
    rs = {"sigma_deg": [1.0, 0.5, 0.2], "period_band_s": [6.0, 10.0], "components": 64}
    imu = {"noise": True, "gyro_arw_dpsh": [0.001] * 3, "accel_vrw_ug_rthz": [10.0] * 3}

    def noise_of(motion, seed):
        on = Simulator(moving_cfg(motion, imu=imu), seed=seed).all_samples()
        off = Simulator(moving_cfg(motion, imu={**imu, "noise": False}), seed=seed).all_samples()
        return on.omega_p - off.omega_p, on.f_p - off.f_p

    g_sway, a_sway = noise_of({"random_sway": rs}, 5)
    g_still, a_still = noise_of({}, 5)
    np.testing.assert_allclose(g_sway, g_still, rtol=0, atol=1e-15)  # the sensor noise draws are unchanged
    np.testing.assert_allclose(a_sway, a_still, rtol=0, atol=1e-13)
    a = Simulator(moving_cfg({"random_sway": rs}), seed=5)
    b = Simulator(moving_cfg({"random_sway": rs}), seed=6)
    fixed = Simulator(moving_cfg({"random_sway": {**rs, "seed": 5}}), seed=6)
    t = np.arange(0.0, 20000.0, 0.5)
    ang_a = a.motion.euler_angles(t)[0]
    assert not np.allclose(ang_a, b.motion.euler_angles(t)[0])
    np.testing.assert_array_equal(ang_a, fixed.motion.euler_angles(t)[0])
    np.testing.assert_allclose(np.sqrt(np.mean(ang_a**2, axis=0)) / DEG, rs["sigma_deg"], rtol=0.05)
    freqs = a.motion.euler_terms.w / (2 * math.pi)
    assert np.all((freqs >= 1 / 10.0) & (freqs <= 1 / 6.0)) and len(freqs) == 3 * 64


def static_expectation(sim: Simulator):
    """The unmodified static code path: ideal_gyro / ideal_specific_force, the sensor model and the
    seeded noise streams, called directly."""
    t = sim.times_s()
    st = sim.profile.evaluate(t)
    e = sim.errors
    n = sim.n_samples
    gn = ChunkedNormal(sim.seed, STREAM_GYRO, 3).draw(0, n)
    an = ChunkedNormal(sim.seed, STREAM_ACCEL, 3).draw(0, n)
    w = measure_gyro(ideal_gyro(sim.truth, st.theta, st.theta_dot), e, gn, sim.rate_hz)
    f_p = ideal_specific_force(sim.truth, st.theta)
    f = measure_accel(f_p, st.theta_dot, st.theta_ddot, e, an, sim.rate_hz)
    return w, f


ZERO_MOTION = {"lever_arm_m": [0.0, 0.0, 1.0],
               "sway": [{"axis": "pitch", "amplitude_deg": 0.0, "period_s": 5.0}],
               "bumps": [{"time_s": 3.0, "duration_s": 1.0, "rotation_arcsec": [0.0, 0.0, 0.0]}]}


@pytest.mark.parametrize("motion", [None, {}, ZERO_MOTION])
def test_a_still_base_gives_the_static_samples_bit_for_bit(motion):
    data = yaml.safe_load(TABLE1.read_text())
    data["time"]["duration_s"] = 30.0
    if motion is not None:
        data["motion"] = motion
    sim = Simulator(load_sim_config(data), seed=3)
    assert not sim.motion.active
    blk = sim.all_samples()
    w, f = static_expectation(sim)
    np.testing.assert_array_equal(blk.omega_p, w)
    np.testing.assert_array_equal(blk.f_p, f)
    # the truth is the configured attitude exactly, and the static model is the physics (first principles)
    att = data["attitude"]
    assert (sim.truth.pitch_deg, sim.truth.roll_deg, sim.truth.heading_deg) == (
        att["pitch_deg"], att["roll_deg"], att["heading_deg"])
    np.testing.assert_array_equal(sim.truth.C_b_n, sim.truth.C_b_n_centre)
    np.testing.assert_array_equal(sim.reference_C_b_n(), sim.truth.C_b_n)
    C = axis_rot(2, np.array([-30 * DEG]))[0] @ axis_rot(0, np.array([10 * DEG]))[0]
    lat = sim.truth.lat_deg * DEG
    ideal = sim.ideal(sim.times_s())
    w_want = rz_T(ideal.theta, np.tile(C.T @ [0.0, OMEGA_IE * math.cos(lat), OMEGA_IE * math.sin(lat)],
                                       (len(ideal.theta), 1)))
    w_want[:, 2] += ideal.theta_dot
    np.testing.assert_allclose(ideal.omega_p, w_want, rtol=0, atol=1e-17)
    np.testing.assert_allclose(sim.base_C_b_n([0.0, 7.0]), [C, C], atol=1e-15)
    np.testing.assert_array_equal(sim.base_omega_nb_b([1.0]), [[0.0, 0.0, 0.0]])


# ---------------------------------------------------------------------------------------------- config


def test_motion_config_defaults_round_trip_and_example_files():
    cfg = load_sim_config(TABLE1)
    assert cfg.motion == MotionConfig() and not cfg.motion.active
    m = moving_cfg({**MOTIONS["boat"], **MOTIONS["vibration"], "bumps": MOTIONS["bumps"]["bumps"],
                    "sway": LARGE_SWAY})
    assert SimConfig.from_dict(m.to_dict()) == m
    assert load_sim_config(yaml.safe_load(yaml.safe_dump(m.to_dict()))) == m
    assert m.replace(**{"motion.lever_arm_m": [1.0, 2.0, 3.0]}).motion.sway == m.motion.sway
    examples = {name: Simulator(load_sim_config(ROOT / "config" / f"sim_{name}.yaml"))
                for name in ("sway", "boat", "vibration", "bump")}
    for name, sim in examples.items():
        assert sim.motion.active, name
        table1 = load_sim_config(TABLE1)
        for sec in ("site", "dov", "time", "turntable", "imu"):
            assert getattr(sim.cfg, sec) == getattr(table1, sec), (name, sec)
    sway = examples["sway"].cfg.motion
    assert sorted((t.axis, t.amplitude_deg, t.period_s) for t in sway.sway) == [
        ("pitch", 5.0, 15.0), ("roll", 3.0, 12.0), ("yaw", 2.0, 30.0)]
    assert sway.lever_arm_m == (0.0, 0.0, 1.0)
    bump = examples["bump"].motion_summary()["bumps"]
    assert len(bump) == 1 and bump[0]["size_arcsec"] == pytest.approx(30.0) and bump[0]["time_s"] == 200.0


@pytest.mark.parametrize(
    "motion,key",
    [
        ({"swa": []}, r"motion\.swa is not a known key"),
        ({"sway": {"axis": "pitch"}}, r"motion\.sway must be a list"),
        ({"sway": [{"axis": "heave", "amplitude_deg": 1.0, "period_s": 5.0}]}, r"motion\.sway\[0\]\.axis"),
        ({"sway": [{"axis": "pitch", "period_s": 5.0}]}, r"motion\.sway\[0\]\.amplitude_deg is required"),
        ({"sway": [{"axis": "pitch", "amplitude_deg": 1.0, "period_s": 0.0}]},
         r"motion\.sway\[0\]\.period_s must be in \(0"),
        ({"sway": [{"axis": "pitch", "amplitude_deg": -1.0, "period_s": 5.0}]},
         r"motion\.sway\[0\]\.amplitude_deg must be in \[0"),
        ({"sway": [{"axis": "pitch", "amplitude_deg": 1.0, "period_s": 5.0, "phase": 3}]},
         r"motion\.sway\[0\]\.phase is not a known key"),
        ({"angular_vibration": [{"axis": "roll", "amplitude_arcsec": "x", "frequency_hz": 5.0}]},
         r"motion\.angular_vibration\[0\]\.amplitude_arcsec must be a number"),
        ({"linear_vibration": [{"axis": "up", "amplitude_g": 0.1, "frequency_hz": 5.0}]},
         r"motion\.linear_vibration\[0\]\.axis must be one of x, y, z"),
        ({"translation": [{"axis": "east", "amplitude_m": 1.0, "period_s": -8.0}]},
         r"motion\.translation\[0\]\.period_s"),
        ({"bumps": [{"time_s": 0.0, "duration_s": 0.5, "rotation_arcsec": [1, 2, 3]}]},
         r"motion\.bumps\[0\]\.time_s"),
        ({"bumps": [{"time_s": 5.0, "duration_s": 0.5, "rotation_arcsec": [1, 2]}]},
         r"motion\.bumps\[0\]\.rotation_arcsec must be a list of 3"),
        ({"bumps": [{"time_s": 5.0, "rotation_arcsec": [1, 2, 3]}]},
         r"motion\.bumps\[0\]\.duration_s is required"),
        ({"random_sway": {"sigma_deg": [1.0, -1.0, 0.0]}}, r"motion\.random_sway\.sigma_deg\[1\]"),
        ({"random_sway": {"period_band_s": [10.0, 5.0]}}, r"motion\.random_sway\.period_band_s\[1\]"),
        ({"random_sway": {"components": 0}}, r"motion\.random_sway\.components"),
        ({"random_sway": {"seed": -2}}, r"motion\.random_sway\.seed"),
        ({"lever_arm_m": [0.0, 1.0]}, r"motion\.lever_arm_m must be a list of 3"),
        ({"lever_arm_m": [0.0, 1.0, float("nan")]}, r"motion\.lever_arm_m\[2\] must be finite"),
        ([1, 2], r"motion must be a mapping"),
    ],
)
def test_bad_motion_config_names_its_dotted_key(motion, key):
    with pytest.raises(ConfigError, match="^" + key):
        load_sim_config(TABLE1, {"motion": motion})
