"""imu_sim_node in its own process, subscribers in this one: rates, no missing stamp, content, params.

Real processes on a private domain with LOCALHOST discovery (see test/harness.py).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from harness import (  # noqa: E402
    FastStampCollector,
    NodeProcess,
    RosSession,
    module_command,
    pick_domain,
    ros_env,
    wait_until,
)

pytestmark = pytest.mark.ros
DOMAIN = pick_domain("test_node_sim")
SIM = "imu_sim_ros.ros.sim_node:main"


@pytest.fixture(scope="module")
def session():
    s = RosSession(DOMAIN, "test_node_sim")
    yield s
    s.close()


def _sim_cfg():
    from imu_sim_ros.config import load_sim_config
    from imu_sim_ros.ros.sim_node import default_config_file

    return load_sim_config(default_config_file())


def _expected_stamps(rate_hz: float, duration_s: float) -> np.ndarray:
    from imu_sim_ros.simulator import Simulator

    cfg = _sim_cfg().replace(**{"time.rate_hz": rate_hz, "time.duration_s": duration_s})
    return Simulator(cfg).stamps_ns()


def _run_rate(session, tmp_path, rate_hz: float, speed: float, duration_s: float):
    from sensor_msgs.msg import Imu

    col = FastStampCollector(session, Imu, "imu/data_raw")
    proc = NodeProcess(module_command(SIM, [
        "-p", f"rate_hz:={rate_hz}", "-p", f"speed_factor:={speed}", "-p", f"duration_s:={duration_s}",
        "-p", "exit_when_done:=true", "-p", "wait_for_subscribers:=1"]),
        ros_env(DOMAIN), tmp_path / f"sim_{int(rate_hz)}_{int(speed)}.log", "imu_sim_node")
    try:
        wall = duration_s / speed
        rc = proc.wait(timeout=wall + 30.0)
        assert rc == 0, f"imu_sim_node exit {rc}:\n{proc.output()}"
        wait_until(lambda: len(col.stamps) >= int(rate_hz * duration_s), 3.0)
    finally:
        proc.stop()
        col.close()
    return np.array(col.stamps, dtype=np.int64), np.array(col.recv_ns, dtype=np.int64), proc.output()


def _check_stream(stamps, recv, rate_hz, speed, duration_s):
    expect = _expected_stamps(rate_hz, duration_s)
    assert len(stamps) == len(expect), f"received {len(stamps)} of {len(expect)} samples"
    assert np.array_equal(np.sort(stamps), expect), "missing or unexpected stamps"
    assert np.all(np.diff(stamps) > 0), "stamps out of order"
    # The wall-clock rate of the stream: sample k arrives about k / (rate * speed) after sample 0.
    span = (recv[-1] - recv[0]) * 1e-9
    nominal = (len(expect) - 1) / (rate_hz * speed)
    assert abs(span - nominal) < 0.05 * nominal + 0.1, f"stream took {span:.2f} s, expected {nominal:.2f} s"
    lag = (recv - recv[0]) * 1e-9 - (stamps - stamps[0]) * 1e-9 / speed
    assert np.max(np.abs(lag - np.median(lag))) < 0.25, "samples came in bursts far from their schedule"


def test_100hz_real_time(session, tmp_path):
    stamps, recv, _ = _run_rate(session, tmp_path, 100.0, 1.0, 10.0)
    _check_stream(stamps, recv, 100.0, 1.0, 10.0)


def test_1khz_speed_2(session, tmp_path):
    # 20 s of simulated time at 1 kHz in 10 s of wall time: 2,000 messages/s per topic, none missing, on
    # schedule. (At speed 10, 20,000 publish calls/s of one Python process and this process's subscriber
    # share two cores: on a loaded or slower machine the stream itself ran 15 s instead of 10.)
    stamps, recv, _ = _run_rate(session, tmp_path, 1000.0, 2.0, 20.0)
    _check_stream(stamps, recv, 1000.0, 2.0, 20.0)


def test_content_latched_and_clock(session, tmp_path):
    from geometry_msgs.msg import QuaternionStamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState, NavSatFix

    from imu_sim_ros.simulator import Simulator

    imu = session.collect(Imu, "imu/data_raw", QoSProfile(depth=5000))  # default QoS: reliable
    # sensor-data QoS as the alignment node uses it, but deep enough for the executor's latency
    joint = session.collect(JointState, "turntable/joint_states",
                            QoSProfile(depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT))
    clock = session.collect(Clock, "/clock",
                            QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
    proc = NodeProcess(module_command(SIM, [
        "-p", "speed_factor:=20.0", "-p", "duration_s:=40.0", "-p", "seed:=7",
        "-p", "wait_for_subscribers:=1"]),
        ros_env(DOMAIN), tmp_path / "sim_content.log", "imu_sim_node")
    try:
        assert wait_until(lambda: len(imu) >= 4000 and len(joint) >= 3000, 20.0), \
            f"imu {len(imu)}, joint {len(joint)}\n{proc.output()}"
        # A late subscriber (transient local) still gets the reference attitude and the fix.
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        ref = session.collect(QuaternionStamped, "reference/attitude", latched)
        fix = session.collect(NavSatFix, "fix", latched)
        assert wait_until(lambda: ref and fix, 10.0), "late transient-local subscriber got nothing"
        # Runtime parameters: speed_factor out of range is refused, naming it; read-only ones too.
        res = session.set_parameters("imu_sim_node", {"speed_factor": 1000.0})
        assert not res[0].successful and "speed_factor" in res[0].reason and "1000" in res[0].reason
        res = session.set_parameters("imu_sim_node", {"rate_hz": 50.0})
        assert not res[0].successful and "rate_hz" in res[0].reason
        assert proc.alive()
        assert proc.stop() == 0, proc.output()  # SIGINT: clean exit
    finally:
        proc.stop()

    sim = Simulator(_sim_cfg(), seed=7)
    blk = sim.generate(0, 2000)
    with session.lock:
        got_imu = list(imu[:2000])
        got_joint = list(joint[:2000])
    st = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got_imu])
    assert np.array_equal(st, blk.stamp_ns), "reliable default-QoS subscriber missed samples"
    m = got_imu[123]
    assert m.header.frame_id == "imu_link" and m.orientation_covariance[0] == -1.0
    assert (m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z) == tuple(blk.omega_p[123])
    assert (m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z) == tuple(blk.f_p[123])
    j = got_joint[1500]
    assert list(j.name) == ["turntable"]
    k = int(np.searchsorted(blk.stamp_ns, j.header.stamp.sec * 10**9 + j.header.stamp.nanosec))
    assert j.position[0] == blk.theta[k] and j.velocity[0] == blk.theta_dot[k]
    q = ref[0].quaternion
    assert np.allclose([q.x, q.y, q.z, q.w], sim.truth.q_bn_xyzw, atol=1e-15)
    assert math.isclose(fix[0].latitude, sim.truth.lat_deg)
    assert math.isclose(fix[0].longitude, sim.truth.lon_deg)
    with session.lock:
        clocks = [c.clock.sec * 10**9 + c.clock.nanosec for c in clock]
    assert len(clocks) > 10, "no /clock at speed_factor 20"
    assert all(b >= a for a, b in zip(clocks, clocks[1:])), "/clock went backwards"
    assert sim.start_ns <= clocks[0] and clocks[-1] <= sim.start_ns + 40 * 10**9


@pytest.mark.parametrize("args, name", [
    (["-p", "speed_factor:=500.0"], "speed_factor"),
    (["-p", "rate_hz:=0.5"], "rate_hz"),
    (["-p", "seed:=-5"], "seed"),
    (["-p", "config_file:=/nonexistent/sim.yaml"], "/nonexistent/sim.yaml"),
])
def test_bad_startup_value_exits_2(tmp_path, args, name):
    proc = NodeProcess(module_command(SIM, args), ros_env(DOMAIN), tmp_path / "bad.log", "imu_sim_node")
    rc = proc.wait(timeout=30.0)
    proc.stop()
    out = proc.output().strip().splitlines()
    assert rc == 2, proc.output()
    errors = [line for line in out if "error" in line]
    assert len(errors) == 1 and name in errors[0], proc.output()
