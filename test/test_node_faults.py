"""alignment_node fed from this process with simulator samples and injected faults.

Run A (Table 1, 360 s of data at ~20x): NaN and saturated samples, 5 % random drops on both streams,
a 1 s gap, a duplicate and an out-of-order stamp. The node must not crash, must count every fault on
/diagnostics exactly as the pipeline does, and the DOV must stay within 1.5" of the truth.
Run B: a stamp jumping back 25 s while the table turns (a bag loop), an IMU frame_id change, no
reference, then the turntable stream stopping. Run C: no turntable stream at all (static table).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from harness import (  # noqa: E402
    NodeProcess,
    RosSession,
    module_command,
    pick_domain,
    ros_env,
    wait_until,
)

pytestmark = pytest.mark.ros
DOMAIN = pick_domain(43)
ARCSEC = math.pi / 180.0 / 3600.0
SAMPLES_PER_TICK = 20  # every 10 ms: 2000 samples/s, 20x real time at 100 Hz


@pytest.fixture(scope="module")
def session():
    s = RosSession(DOMAIN, "test_node_faults")
    yield s
    s.close()


def _status(diags):
    from dov_align_ros.ros.diagnostics import STATUS_NAME, level_value, status_values

    for arr in reversed(diags):
        for st in arr.status:
            if st.name == STATUS_NAME:
                return level_value(st.level), st.message, status_values(st), st.hardware_id
    return None


class Feeder:
    """Publishes imu/data_raw + turntable/joint_states (reliable, as a driver) and latched fix/reference."""

    def __init__(self, session: RosSession, suffix: str):
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Imu, JointState

        self.node = rclpy.create_node(f"feeder_{suffix}", context=session.context)
        rel = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                  durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_imu = self.node.create_publisher(Imu, "imu/data_raw", rel)
        self.pub_joint = self.node.create_publisher(JointState, "turntable/joint_states", rel)
        self.imu = Imu()
        self.imu.header.frame_id = "imu_link"
        self.imu.orientation_covariance[0] = -1.0
        self.joint = JointState()
        self.joint.name = ["turntable"]
        self.joint.position = [0.0]
        self.joint.velocity = [0.0]
        self.imu_count = 0

    def latch(self, truth, reference: bool = True) -> None:
        from geometry_msgs.msg import QuaternionStamped
        from sensor_msgs.msg import NavSatFix, NavSatStatus

        self.pub_fix = self.node.create_publisher(NavSatFix, "fix", self.latched)
        fix = NavSatFix()
        fix.latitude, fix.longitude, fix.altitude = truth.lat_deg, truth.lon_deg, truth.h_m
        fix.status.status = NavSatStatus.STATUS_FIX  # Jazzy's default is STATUS_UNKNOWN (-2): refused
        self.pub_fix.publish(fix)
        if reference:
            self.pub_ref = self.node.create_publisher(QuaternionStamped, "reference/attitude", self.latched)
            ref = QuaternionStamped()
            ref.quaternion.x, ref.quaternion.y, ref.quaternion.z, ref.quaternion.w = \
                (float(v) for v in truth.q_bn_xyzw)
            self.pub_ref.publish(ref)

    def wait_matched(self, joints: bool = True) -> None:
        ok = wait_until(lambda: self.pub_imu.get_subscription_count() >= 1 and (
            not joints or self.pub_joint.get_subscription_count() >= 1), 20.0)
        assert ok, "alignment_node did not subscribe"
        time.sleep(0.5)

    def send_imu(self, stamp: int, w, f, frame: str | None = None) -> None:
        m = self.imu
        if frame is not None:
            m.header.frame_id = frame
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp), 10**9)
        m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = (float(v) for v in w)
        m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = (float(v) for v in f)
        self.pub_imu.publish(m)
        self.imu_count += 1

    def send_joint(self, stamp: int, theta: float, theta_dot: float) -> None:
        j = self.joint
        j.header.stamp.sec, j.header.stamp.nanosec = divmod(int(stamp), 10**9)
        j.position[0] = float(theta)
        j.velocity[0] = float(theta_dot)
        self.pub_joint.publish(j)

    def close(self) -> None:
        self.node.destroy_node()


def _pace(k: int, t0: float) -> None:
    """Sleep so that sample k goes out at SAMPLES_PER_TICK per 10 ms."""
    due = t0 + k / (SAMPLES_PER_TICK * 100.0)
    dt = due - time.monotonic()
    if dt > 0:
        time.sleep(dt)


def _start_node(tmp_path, name: str, args: list[str]) -> NodeProcess:
    return NodeProcess(module_command("dov_align_ros.ros.alignment_node:main", args), ros_env(DOMAIN),
                       tmp_path / f"{name}.log", "alignment_node")


def _sim(overrides=None, seed=5):
    from dov_align_ros.ros.sim_node import default_config_file
    from imu_sim_ros.config import load_sim_config
    from imu_sim_ros.simulator import Simulator

    return Simulator(load_sim_config(default_config_file(), overrides or {}), seed=seed)


def test_nan_drops_gap_duplicates(session, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    sim = _sim()
    blk = sim.all_samples()
    n = len(blk.stamp_ns)
    rng = np.random.default_rng(42)
    drop_imu = rng.random(n) < 0.05
    drop_joint = rng.random(n) < 0.05
    dup_at, ooo_at = 15000, 25000  # re-send sample k (duplicate stamp) / k-20 (0.2 s back)
    drop_imu[:20] = drop_joint[:20] = False  # a clean start: the nominal rate is learnt there
    drop_imu[-5:] = False
    drop_imu[[dup_at, ooo_at]] = False
    gap = (blk.stamp_ns >= blk.stamp_ns[0] + 200 * 10**9) & (blk.stamp_ns < blk.stamp_ns[0] + 201 * 10**9)
    drop_imu |= gap
    drop_joint |= gap
    omega, force = blk.omega_p.copy(), blk.f_p.copy()
    cand = np.setdiff1d(np.flatnonzero(~drop_imu[100:-100]) + 100, [dup_at, ooo_at, ooo_at - 20])
    picks = rng.choice(cand, 13, replace=False)
    nan_idx, sat_idx = np.sort(picks[:10]), np.sort(picks[10:])
    omega[nan_idx[:5], 1] = np.nan
    force[nan_idx[5:], 2] = np.inf
    force[sat_idx, 0] = 500.0

    diags = session.collect(DiagnosticArray, "/diagnostics", QoSProfile(depth=100))
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    feeder = Feeder(session, "a")
    node = _start_node(tmp_path, "faults_a", ["-p", "finish_timeout_s:=1.5"])
    try:
        feeder.latch(sim.truth)
        feeder.wait_matched()
        t0 = time.monotonic()
        sent_imu = []
        for k in range(n):
            if not drop_joint[k]:
                feeder.send_joint(blk.stamp_ns[k], blk.theta[k], blk.theta_dot[k])
            if not drop_imu[k]:
                feeder.send_imu(blk.stamp_ns[k], omega[k], force[k])
                sent_imu.append(k)
            if k == dup_at:
                feeder.send_imu(blk.stamp_ns[k], omega[k], force[k])
            if k == ooo_at:
                feeder.send_imu(blk.stamp_ns[k - 20], omega[k - 20], force[k - 20])
            if k % SAMPLES_PER_TICK == 0:
                _pace(k, t0)
        done = wait_until(lambda: (_status(diags) or (0, "", {}, ""))[2].get("phase") == "done", 20.0)
        assert done, f"{_status(diags)}\n{node.output()}"
        assert node.alive(), node.output()
        dov = session.collect(Vector3Stamped, "alignment/dov", latched)
        assert wait_until(lambda: bool(dov), 5.0)
        level, message, values, _ = _status(diags)
        assert node.stop() == 0, node.output()
    finally:
        node.stop()
        feeder.close()

    levels = {(_status([d]) or (None,))[0] for d in diags}
    assert 2 in levels, f"never ERROR while fed bad samples: {levels}"
    # Exactly the pipeline's decisions on what was sent.
    assert int(values["imu messages"]) == feeder.imu_count
    assert int(values["rejected nonfinite"]) == 10
    assert int(values["rejected saturated"]) == 3
    assert int(values["rejected duplicate"]) == 1
    assert int(values["rejected out_of_order"]) == 1
    assert int(values["samples rejected"]) == 15
    assert int(values["samples used"]) == len(sent_imu) - 13
    bad = np.ones(n, dtype=bool)
    bad[sent_imu] = False
    bad[nan_idx] = bad[sat_idx] = True
    runs = int(np.count_nonzero(bad[1:] & ~bad[:-1]))
    assert int(values["gaps"]) == runs, (values["gaps"], runs)
    assert int(values["restarts"]) == 0
    for name in ("kalman", "lsq"):
        eta, xi = float(values[f"DOV {name} eta (arcsec)"]), float(values[f"DOV {name} xi (arcsec)"])
        assert abs(eta - sim.truth.eta_rad / ARCSEC) < 1.5, (name, eta)
        assert abs(xi - sim.truth.xi_rad / ARCSEC) < 1.5, (name, xi)
    assert abs(dov[-1].vector.x - sim.truth.eta_rad) < 1.5 * ARCSEC
    assert abs(dov[-1].vector.y - sim.truth.xi_rad) < 1.5 * ARCSEC


def test_loop_frame_change_missing_streams(session, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    from rclpy.qos import QoSProfile

    from dov_align_ros.core.config import AlignmentConfig
    from dov_align_ros.core.pipeline import AlignmentPipeline
    from dov_align_ros.core.rotations import dcm_to_euler, quat_to_dcm

    # The table turns from 5 s on, so wrong angles after the loop would wreck the attitude.
    sim = _sim({"turntable.sequence": [{"rest_s": 5.0}, {"move_deg": 3600.0, "duration_s": 300.0}]})
    blk = sim.generate(0, 12000)
    diags = session.collect(DiagnosticArray, "/diagnostics", QoSProfile(depth=200))
    att = session.collect(QuaternionStamped, "alignment/attitude", QoSProfile(depth=100))
    mis = session.collect(Vector3Stamped, "alignment/misalignment", QoSProfile(depth=100))
    feeder = Feeder(session, "b")
    node = _start_node(tmp_path, "faults_b", [
        "-p", "coarse_s:=20.0", "-p", "reuse_s:=10.0", "-p", "fine_s:=30.0", "-p", "finish_timeout_s:=0.0"])
    try:
        feeder.latch(sim.truth, reference=False)
        feeder.wait_matched()
        order = list(range(0, 4000)) + list(range(1500, 10000))  # 40 s, then back to 15 s (a loop)
        t0 = time.monotonic()
        for i, k in enumerate(order):
            frame = "imu_link_b" if i == 2000 else None
            feeder.send_imu(blk.stamp_ns[k], blk.omega_p[k], blk.f_p[k], frame)
            feeder.send_joint(blk.stamp_ns[k], blk.theta[k], blk.theta_dot[k])
            if i % SAMPLES_PER_TICK == 0:
                _pace(i, t0)
        wait_until(lambda: (_status(diags) or (0, "", {}, ""))[2].get("phase") == "done", 10.0)
        level, message, values, hw = _status(diags)
        assert values["phase"] == "done", (message, values)
        assert int(values["restarts"]) == 1 and int(values["stream restarts"]) == 1
        assert int(values["frame changes"]) == 1 and hw == "imu_link_b"
        assert values["reference"] == "none" and "no reference" in message
        assert not mis, "misalignment published without a reference"
        # The restarted alignment (from 15 s of data on) got the right turntable angles: the same
        # attitude as the pipeline fed directly with the samples after the loop (wrong angles would
        # turn the base by up to 300 deg, and its 10 deg tilt with it).
        q = att[-1].quaternion
        q_node = np.array([q.x, q.y, q.z, q.w])
        pipe = AlignmentPipeline(AlignmentConfig(coarse_s=20.0, reuse_s=10.0, fine_s=30.0))
        pipe.set_site(sim.truth.lat_deg, sim.truth.lon_deg, sim.truth.h_m)
        sl = slice(1500, 10000)
        pipe.push(blk.stamp_ns[sl], blk.omega_p[sl], blk.f_p[sl], blk.theta[sl])
        res = pipe.result()
        assert res.phase == "done"
        assert min(np.linalg.norm(q_node - res.q_bn_xyzw), np.linalg.norm(q_node + res.q_bn_xyzw)) < 1e-12
        assert int(values["samples used"]) == res.stats.used
        pitch, roll, _ = (math.degrees(a) for a in dcm_to_euler(quat_to_dcm(q_node)))
        assert abs(pitch - sim.truth.pitch_deg) < 0.05 and abs(roll - sim.truth.roll_deg) < 0.05
        # The turntable stream stops while the IMU goes on: held angles, ERROR.
        n_diag = len(diags)
        t0 = time.monotonic()
        for i, k in enumerate(range(10000, 12000)):
            feeder.send_imu(blk.stamp_ns[k], blk.omega_p[k], blk.f_p[k])
            if i % 10 == 0:  # 1000 samples/s: 2 s of wall time
                due = t0 + i / 1000.0
                time.sleep(max(0.0, due - time.monotonic()))
        assert wait_until(lambda: len(diags) > n_diag + 1 and _status(diags)[0] == 2, 5.0), _status(diags)
        level, message, values, _ = _status(diags)
        assert int(values["turntable held samples"]) > 0 and "turntable" in message, message
        assert node.alive(), node.output()
        assert node.stop() == 0, node.output()
    finally:
        node.stop()
        feeder.close()


def test_no_turntable_stream_is_static(session, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile

    sim = _sim()
    blk = sim.generate(0, 3000)  # Table 1 is still for its first 60 s
    diags = session.collect(DiagnosticArray, "/diagnostics", QoSProfile(depth=100))
    feeder = Feeder(session, "c")
    node = _start_node(tmp_path, "faults_c",
                       ["-p", "turntable_timeout_s:=0.5", "-p", "finish_timeout_s:=0.0",
                        "-p", "use_sim_time:=true"])  # no /clock: the node needs none
    try:
        feeder.latch(sim.truth)
        feeder.wait_matched(joints=False)
        t0 = time.monotonic()
        for k in range(len(blk.stamp_ns)):
            feeder.send_imu(blk.stamp_ns[k], blk.omega_p[k], blk.f_p[k])
            if k % SAMPLES_PER_TICK == 0:
                _pace(k, t0)
        used = lambda: (_status(diags) or (0, "", {}, ""))[2].get("samples used")  # noqa: E731
        assert wait_until(lambda: used() == "3000", 5.0), (_status(diags), node.output())
        _, message, values, _ = _status(diags)
        assert values["turntable"].startswith("static"), values["turntable"]
        assert values["phase"] == "coarse" and int(values["turntable held samples"]) == 0
        assert node.stop() == 0, node.output()
    finally:
        node.stop()
        feeder.close()
