"""Turntable profiles (closed form) and the configuration loader (schema, errors, modified copies)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import yaml

from imu_sim_ros.config import ConfigError, SimConfig, load_sim_config
from imu_sim_ros.simulator import Simulator
from support import ROOT, TABLE1

DUAL = ROOT / "config" / "sim_dual_position.yaml"
DEG = math.pi / 180.0


def sim_with(turntable: dict, duration_s: float, rate_hz: float = 100.0) -> Simulator:
    """Table 1 with this `turntable` section (replacing the file's), duration and rate."""
    raw = yaml.safe_load(TABLE1.read_text())
    raw["turntable"] = turntable
    cfg = load_sim_config(raw, {"time.duration_s": duration_s, "time.rate_hz": rate_hz, "imu.noise": False})
    return Simulator(cfg)


def segment_table(sequence: list[dict]) -> list[tuple[str, float, float, float, float]]:
    """(kind, t_start, t_end, theta_start_deg, theta_end_deg) of each segment, from the YAML sequence."""
    out, t, th = [], 0.0, 0.0
    for seg in sequence:
        if "rest_s" in seg:
            out.append(("rest", t, t + seg["rest_s"], th, th))
            t += seg["rest_s"]
        else:
            out.append(("move", t, t + seg["duration_s"], th, th + seg["move_deg"]))
            t += seg["duration_s"]
            th += seg["move_deg"]
    return out


def check_profile(sim: Simulator, sequence: list[dict], accel_deg_s2: float) -> None:
    """Exact at rests and move ends, continuous rate, |theta_ddot| <= a, theta_dot = d theta / dt."""
    a = accel_deg_s2 * DEG
    table = segment_table(sequence)
    for kind, t0, t1, th0, th1 in table:
        if kind == "rest" and t1 > t0:
            tt = np.linspace(t0, t1, 101)
            assert np.all(sim.truth_theta(tt) == pytest.approx(th0 * DEG, abs=1e-12))
            assert np.all(sim.truth_theta_dot(tt) == 0.0)
        if kind == "move":
            assert sim.truth_theta(t0) == pytest.approx(th0 * DEG, abs=1e-12)
            assert sim.truth_theta(t1) == pytest.approx(th1 * DEG, abs=1e-12)
            assert sim.truth_theta_dot(t0) == pytest.approx(0.0, abs=1e-12)
            assert sim.truth_theta_dot(t1) == pytest.approx(0.0, abs=1e-12)
            # cruise rate of the trapezoid, and the move is busy all the way through (no early stop)
            T, A = t1 - t0, abs(th1 - th0) * DEG
            w = (T - math.sqrt(max(T * T - 4 * A / a, 0.0))) * a / 2
            mid = sim.truth_theta_dot(0.5 * (t0 + t1))
            assert abs(mid) == pytest.approx(w, rel=1e-9)
            assert np.sign(mid) == np.sign(th1 - th0)
            inner = np.linspace(t0, t1, 1001)[1:-1]
            assert np.all(np.abs(sim.truth_theta_dot(inner)) > 0) or A == 0.0
    end = table[-1][2] if table else 0.0
    final = table[-1][4] if table else 0.0
    tail = np.linspace(end, max(end, sim.duration_s) + 50.0, 50)
    assert np.all(sim.truth_theta(tail) == pytest.approx(final * DEG, abs=1e-12))
    assert np.all(sim.truth_theta_dot(tail) == 0.0)
    # fine grid over the whole run
    h = 1e-3
    t = np.arange(-1.0, max(end, 1.0) + 1.0, h)
    th, thd, thdd = sim.truth_theta(t), sim.truth_theta_dot(t), sim.truth_theta_ddot(t)
    assert np.max(np.abs(np.diff(thd))) <= a * h * (1 + 1e-9)  # rate continuous
    assert np.max(np.abs(thdd)) <= a * (1 + 1e-12)
    assert set(np.unique(np.round(np.abs(thdd) / a, 12))) <= {0.0, 1.0}
    # theta is the integral of theta_dot (trapezoid of a piecewise-linear rate is exact up to kinks)
    integ = th[0] + np.concatenate([[0.0], np.cumsum(0.5 * (thd[1:] + thd[:-1]) * h)])
    np.testing.assert_allclose(integ, th, atol=a * h**2 * (len(table) + 1) + 1e-9)
    # theta_dot is the integral of theta_ddot
    integ_d = np.concatenate([[0.0], np.cumsum(0.5 * (thdd[1:] + thdd[:-1]) * h)])
    np.testing.assert_allclose(integ_d, thd, atol=a * h * (2 * len(table) + 1) + 1e-9)


# ---------------------------------------------------------------------------------------------- profiles


def test_static_profile():
    for tt in ({"profile": "static"}, {}, {"sequence": []}):
        sim = sim_with(tt, 30.0)
        blk = sim.all_samples()
        assert np.all(blk.theta == 0.0) and np.all(blk.theta_dot == 0.0)
        check_profile(sim, [], 12.0)


def test_dual_position_profile_from_yaml_and_shortcut():
    cfg = load_sim_config(DUAL)
    raw = yaml.safe_load(DUAL.read_text())
    sim = Simulator(cfg)
    assert sim.n_samples == 33000
    check_profile(sim, raw["turntable"]["sequence"], raw["turntable"]["accel_deg_s2"])
    for t, deg in [(0.0, 0.0), (140.0, 0.0), (150.0, 180.0), (290.0, 180.0), (300.0, 0.0), (330.0, 0.0)]:
        assert sim.truth_theta(t) == pytest.approx(deg * DEG, abs=1e-12)
    shortcut = cfg.replace(turntable={"profile": "dual_position"})
    assert shortcut.turntable == cfg.turntable
    # the encoder reading in the samples is the exact profile at the sample times (no encoder noise)
    blk = sim.all_samples()
    np.testing.assert_array_equal(blk.theta, sim.truth_theta(blk.t_s))
    np.testing.assert_array_equal(blk.theta_dot, sim.truth_theta_dot(blk.t_s))


def test_continuous_3600_deg_in_300_s():
    cfg = load_sim_config(TABLE1)
    raw = yaml.safe_load(TABLE1.read_text())
    sim = Simulator(cfg)
    check_profile(sim, raw["turntable"]["sequence"], 12.0)
    assert sim.truth_theta(360.0) == pytest.approx(20 * math.pi, abs=1e-12)
    # cruise ~12.04 deg/s (a little above 3600/300 because of the ramps)
    w = math.degrees(float(sim.truth_theta_dot(200.0)))
    assert 12.0 < w < 12.1
    short = cfg.replace(
        turntable={"profile": "continuous", "start_s": 60.0, "duration_s": 300.0, "angle_deg": 3600.0}
    )
    assert short.turntable == cfg.turntable
    longer = Simulator(cfg.replace(**{"time.duration_s": 400.0}))
    blk = longer.all_samples()
    after = blk.t_s >= 360.0
    assert np.all(blk.theta[after] == pytest.approx(20 * math.pi, abs=1e-12))
    assert np.all(blk.theta_dot[after] == 0.0)


def test_custom_sequence_with_negative_moves_zero_rest_and_triangle():
    seq = [
        {"move_deg": 90.0, "duration_s": 3.0},
        {"rest_s": 5.0},
        {"move_deg": -270.0, "duration_s": 10.0},
        {"rest_s": 0.0},
        {"move_deg": 45.0, "duration_s": 2.0},  # triangle: 4 * 45 / 2^2 = 45 deg/s^2
        {"rest_s": 1.5},
        {"move_deg": 0.0, "duration_s": 1.0},
        {"move_deg": 720.0, "duration_s": 20.0},
    ]
    sim = sim_with({"accel_deg_s2": 45.0, "sequence": seq}, 60.0)
    check_profile(sim, seq, 45.0)
    t_peak = 3.0 + 5.0 + 10.0 + 1.0
    assert sim.truth_theta_dot(t_peak) == pytest.approx(45.0 * DEG, rel=1e-9)  # triangle peak a * T / 2


def test_ramps_use_the_configured_acceleration():
    sim = sim_with(
        {"accel_deg_s2": 7.5, "sequence": [{"rest_s": 2.0}, {"move_deg": -100.0, "duration_s": 20.0}]}, 30.0
    )
    assert sim.truth_theta_ddot(2.01) == pytest.approx(-7.5 * DEG)
    assert sim.truth_theta_ddot(21.99) == pytest.approx(7.5 * DEG)
    assert sim.truth_theta_ddot(12.0) == 0.0
    assert sim.truth_theta_ddot(1.0) == 0.0


def test_infeasible_move_names_the_segment():
    seq = [{"rest_s": 1.0}, {"move_deg": 180.0, "duration_s": 5.0}]
    with pytest.raises(ConfigError, match=r"turntable\.sequence\[1\].*accel_deg_s2"):
        sim_with({"accel_deg_s2": 10.0, "sequence": seq}, 10.0)
    with pytest.raises(ConfigError, match=r"turntable\.sequence\[1\].*dual_position"):
        sim_with({"accel_deg_s2": 5.0, "profile": "dual_position"}, 10.0)
    sim_with({"accel_deg_s2": 28.8, "sequence": seq}, 10.0)  # the exact limit (triangle) is allowed


# ---------------------------------------------------------------------------------------------- config


def test_yaml_files_load_with_their_values():
    cfg = load_sim_config(TABLE1)
    assert cfg.site.latitude_deg == 34.03 and cfg.attitude.heading_deg == 30.0
    assert cfg.gravity.model == "paper_eq2" and cfg.dov.xi_arcsec == 18.0
    assert cfg.time.rate_hz == 100.0 and cfg.time.duration_s == 360.0 and cfg.seed == 1
    assert cfg.imu.accel_bias_ug == (100.0, 100.0, 0.0) and cfg.imu.noise is True
    dual = load_sim_config(str(DUAL))
    assert dual.dov.xi_arcsec == -10.0 and dual.turntable.accel_deg_s2 == 10.0
    assert len(dual.turntable.sequence) == 5


def test_dict_and_path_give_the_same_config_and_round_trip():
    raw = yaml.safe_load(TABLE1.read_text())
    a, b = load_sim_config(TABLE1), load_sim_config(raw)
    assert a == b
    assert SimConfig.from_dict(a.to_dict()) == a
    assert load_sim_config(yaml.safe_load(yaml.safe_dump(a.to_dict()))) == a


def test_replace_gives_validated_modified_copies():
    cfg = load_sim_config(TABLE1)
    c2 = cfg.replace(**{"time.rate_hz": 200.0, "imu.noise": False}, seed=7, dov={"eta_arcsec": -3.0})
    assert (c2.time.rate_hz, c2.imu.noise, c2.seed, c2.dov.eta_arcsec) == (200.0, False, 7, -3.0)
    assert c2.dov.xi_arcsec == 18.0 and c2.time.duration_s == 360.0  # merged, not replaced
    assert cfg.time.rate_hz == 100.0  # the original is untouched
    with pytest.raises(ConfigError, match=r"^time\.rate_hz must be in \[1, 2000\], got 5000$"):
        cfg.replace(**{"time.rate_hz": 5000})
    c3 = load_sim_config(TABLE1, {"gravity.model": "somigliana"})
    assert c3.gravity.model == "somigliana"
    c4 = dataclasses.replace(cfg, dov=dataclasses.replace(cfg.dov, xi_arcsec=1.0))
    assert c4.dov.xi_arcsec == 1.0
    # profile replaces the previous sequence, the acceleration stays
    c5 = cfg.replace(turntable={"profile": "static"})
    assert c5.turntable.sequence == () and c5.turntable.accel_deg_s2 == 12.0
    # Euler angles on a quaternion attitude replace it (the other angles are kept)
    q = Simulator(cfg).truth.q_bn_xyzw.tolist()
    c6 = cfg.replace(attitude={"q_bn_xyzw": q}).replace(**{"attitude.pitch_deg": 5.0})
    assert c6.attitude.q_bn_xyzw is None
    assert (c6.attitude.pitch_deg, c6.attitude.heading_deg) == pytest.approx((5.0, 30.0))


def test_missing_keys_take_defaults_and_extra_sections_are_kept():
    cfg = load_sim_config({"dov": {"eta_arcsec": 1.0}, "ros": {"frame_id": "imu_link"}})
    full = load_sim_config(TABLE1)
    assert cfg.dov.eta_arcsec == 1.0 and cfg.dov.xi_arcsec == 18.0
    assert cfg.imu == full.imu and cfg.site == full.site and cfg.time == full.time
    assert cfg.turntable.sequence == ()  # no turntable section: static
    assert cfg.extra == {"ros": {"frame_id": "imu_link"}}
    assert cfg.to_dict()["ros"] == {"frame_id": "imu_link"}


def test_scalar_broadcasts_to_three_axes():
    cfg = load_sim_config(TABLE1, {"imu.gyro_drift_dph": 0.02})
    assert cfg.imu.gyro_drift_dph == (0.02, 0.02, 0.02)


@pytest.mark.parametrize(
    "override,key",
    [
        ({"time.rate_hz": 0.5}, "time.rate_hz"),
        ({"time.rate_hz": "100"}, "time.rate_hz"),
        ({"time.duration_s": 0.0}, "time.duration_s"),
        ({"time.duration_s": 0.001}, "time.duration_s"),
        ({"time.start_time_s": -1.0}, "time.start_time_s"),
        ({"time.step": 1}, "time.step"),
        ({"site.latitude_deg": 91.0}, "site.latitude_deg"),
        ({"site.height_m": float("nan")}, "site.height_m"),
        ({"attitude.pitch_deg": 95.0}, "attitude.pitch_deg"),
        ({"attitude": {"q_bn_xyzw": [0, 0, 0]}}, "attitude.q_bn_xyzw"),
        ({"attitude": {"q_bn_xyzw": [0, 0, 0, 0]}}, "attitude.q_bn_xyzw"),
        ({"gravity.model": "egm2008"}, "gravity.model"),
        ({"gravity.anomaly_mgal": True}, "gravity.anomaly_mgal"),
        ({"dov.eta_arcsec": "5"}, "dov.eta_arcsec"),
        ({"dov.zeta_arcsec": 1.0}, "dov.zeta_arcsec"),
        ({"turntable.accel_deg_s2": 0.0}, "turntable.accel_deg_s2"),
        ({"turntable": {"profile": "spin"}}, "turntable.profile"),
        ({"turntable": {"profile": "static", "angle_deg": 3.0}}, "turntable.angle_deg"),
        ({"turntable": {"sequence": [{"rest_s": -1.0}]}}, "turntable.sequence[0].rest_s"),
        ({"turntable": {"sequence": [{"rest_s": 1.0}, {"move_deg": 5.0}]}}, "turntable.sequence[1]"),
        (
            {"turntable": {"sequence": [{"move_deg": 5.0, "duration_s": 0.0}]}},
            "turntable.sequence[0].duration_s",
        ),
        ({"turntable": {"sequence": "fast"}}, "turntable.sequence"),
        ({"turntable": {"profile": "continuous", "duration_s": -5.0}}, "turntable.duration_s"),
        ({"imu.gyro_arw_dpsh": [-1.0, 0.0, 0.0]}, "imu.gyro_arw_dpsh[0]"),
        ({"imu.accel_vrw_ug_rthz": [1.0, 0.0, -2.0]}, "imu.accel_vrw_ug_rthz[2]"),
        ({"imu.accel_bias_ug": [1.0, 2.0]}, "imu.accel_bias_ug"),
        ({"imu.gyro_misalignment_arcsec": [0.0] * 5}, "imu.gyro_misalignment_arcsec"),
        ({"imu.accel_lever_arm_m": [[0.0, 0.0]]}, "imu.accel_lever_arm_m"),
        ({"imu.accel_lever_arm_m": [[0, 0, 0], [0, 0], [0, 0, 0]]}, "imu.accel_lever_arm_m[1]"),
        ({"imu.encoder_noise_arcsec": -1.0}, "imu.encoder_noise_arcsec"),
        ({"imu.noise": "yes"}, "imu.noise"),
        ({"imu.gyro_bias_dph": [0, 0, 0]}, "imu.gyro_bias_dph"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"site": [1, 2]}, "site"),
    ],
)
def test_config_errors_name_the_key(override, key):
    with pytest.raises(ConfigError) as info:
        load_sim_config(TABLE1, override)
    assert str(info.value).startswith(key), str(info.value)


def test_quaternion_and_euler_together_is_an_error():
    raw = yaml.safe_load(TABLE1.read_text())
    raw["attitude"]["q_bn_xyzw"] = [0.0, 0.0, 0.0, 1.0]
    with pytest.raises(ConfigError, match=r"^attitude\.q_bn_xyzw"):
        load_sim_config(raw)


def test_unreadable_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_sim_config(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("site: [unclosed\n")
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_sim_config(bad)
