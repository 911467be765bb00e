"""imu_sim_node -> alignment_node across processes on the Table 1 run (360 s at speed 20), observed by
default-QoS and late subscribers in this process; then restart and parameter checks on the same node.

The node must give the same estimate as the pipeline fed directly with the same samples (to 1e-6
arcsec), which also proves that it used every sample.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from dov_align_ros.core.units import ARCSEC  # noqa: E402
from harness import (  # noqa: E402
    REPO_DIR,
    NodeProcess,
    RosSession,
    alignment_status,
    module_command,
    pick_domain,
    ros_env,
    wait_until,
)

pytestmark = pytest.mark.ros
DOMAIN = pick_domain("test_node_alignment")
SPEED = 20.0
SEED = 3
PARAMS_FILE = REPO_DIR / "config" / "alignment.yaml"
SIM_FILE = REPO_DIR / "config" / "sim_table1.yaml"
OUTPUTS = ["alignment/attitude", "alignment/misalignment", "alignment/dov", "alignment/gyro_bias",
           "alignment/accel_bias"]




class Run:
    pass


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import Imu

    tmp = tmp_path_factory.mktemp("node_alignment")
    s = RosSession(DOMAIN, "test_node_alignment")
    r = Run()
    r.session, r.tmp = s, tmp
    default = QoSProfile(depth=100)  # reliable, volatile: the default QoS
    r.out = {t: s.collect(QuaternionStamped if t.endswith("attitude") else Vector3Stamped, t, default)
             for t in OUTPUTS}
    r.diag = s.collect(DiagnosticArray, "/diagnostics", default)
    # imu/data: a reader history that holds the whole run (36,000), so a subscriber slower than the
    # feed gets behind instead of losing messages to the history's overflow
    r.imu = s.collect(Imu, "imu/data", QoSProfile(depth=40000))
    # 50 s of input history at this feed's 2,000 messages/s per topic: a node loaded or slower than the
    # feed falls behind instead of losing samples (it lost some at the default on a loaded machine, and
    # its DOV then differed from the direct pipeline's by 0.02"; under two busy loops it fell 12 s behind)
    r.node = NodeProcess(module_command("dov_align_ros.ros.alignment_node:main",
                                        ["--params-file", str(PARAMS_FILE), "-p", "imu_qos_depth:=100000"]),
                         ros_env(DOMAIN), tmp / "alignment_node.log", "alignment_node")
    r.sim = None
    try:
        assert wait_until(lambda: alignment_status(r.diag) is not None, 20.0), r.node.output()
        r.sim = NodeProcess(module_command("imu_sim_ros.ros.sim_node:main", [
            "-p", f"config_file:={SIM_FILE}", "-p", f"speed_factor:={SPEED}", "-p", f"seed:={SEED}",
            "-p", "exit_when_done:=true", "-p", "wait_for_subscribers:=1"]),
            ros_env(DOMAIN), tmp / "imu_sim_node.log", "imu_sim_node")
        rc = r.sim.wait(timeout=360.0 / SPEED + 40.0)
        assert rc == 0, f"imu_sim_node exit {rc}\n{r.sim.output()}"
        # a node behind its input finishes once it has worked through it (12 s late under two busy loops)
        done = wait_until(lambda: (alignment_status(r.diag) or (0, "", {}))[2].get("phase") == "done", 90.0)
        assert done, f"no done phase: {alignment_status(r.diag)}\n{r.node.output()}"
        time.sleep(0.5)
        yield r
    finally:
        if r.sim is not None:
            r.sim.stop()
        r.node_rc = r.node.stop()
        s.close()


@pytest.fixture(scope="module")
def direct():
    """The stream fed directly with the simulator's samples, as dov-align replay feeds it."""
    from dov_align_ros.core.config import AlignmentConfig
    from dov_align_ros.offline.replay import load_params_file
    from imu_sim_ros.config import load_sim_config
    from imu_sim_ros.simulator import Simulator
    from support import stream_result

    sim = Simulator(load_sim_config(SIM_FILE), seed=SEED)
    cfg = AlignmentConfig.from_params(load_params_file(PARAMS_FILE).alignment)
    return sim, stream_result(sim, cfg), sim.all_samples()


def _last(box, lock):
    with lock:
        return box[-1] if box else None


def test_dov_within_1_arcsec_of_truth(run, direct):
    sim, _, _ = direct
    msg = _last(run.out["alignment/dov"], run.session.lock)
    assert msg is not None, run.node.output()
    eta, xi = msg.vector.x, msg.vector.y
    assert abs(eta - sim.truth.eta_rad) < 1.0 * ARCSEC, f"eta {eta / ARCSEC:.3f}\""
    assert abs(xi - sim.truth.xi_rad) < 1.0 * ARCSEC, f"xi {xi / ARCSEC:.3f}\""
    _, _, values = alignment_status(run.diag)
    for name in ("kalman", "lsq"):  # both estimators, as /diagnostics reports them
        assert abs(float(values[f"DOV {name} eta (arcsec)"]) - sim.truth.eta_rad / ARCSEC) < 1.0
        assert abs(float(values[f"DOV {name} xi (arcsec)"]) - sim.truth.xi_rad / ARCSEC) < 1.0


def test_same_numbers_as_direct_pipeline(run, direct):
    from dov_align_ros.ros.diagnostics import count_values

    _, res, blk = direct
    lock = run.session.lock
    # First every count (a lost message would show here, not as a number 0.02" off): the same as the
    # direct run's, which used every sample.
    _, _, values = alignment_status(run.diag)
    assert {k: values.get(k) for k, _ in count_values(res.stats)} == dict(count_values(res.stats))
    assert res.stats.used == res.stats.imu_messages == len(blk.stamp_ns)
    dov = _last(run.out["alignment/dov"], lock)
    prim = res.primary_dov
    assert abs(dov.vector.x - prim.eta_rad) < 1e-6 * ARCSEC
    assert abs(dov.vector.y - prim.xi_rad) < 1e-6 * ARCSEC
    mis = _last(run.out["alignment/misalignment"], lock)
    assert np.allclose([mis.vector.x, mis.vector.y, mis.vector.z], res.misalignment_rad, rtol=0,
                       atol=1e-6 * ARCSEC)
    att = _last(run.out["alignment/attitude"], lock)
    q = np.array([att.quaternion.x, att.quaternion.y, att.quaternion.z, att.quaternion.w])
    assert np.allclose(q, res.q_bn_xyzw, rtol=0, atol=1e-12)
    gb = _last(run.out["alignment/gyro_bias"], lock)
    assert np.allclose([gb.vector.x, gb.vector.y, gb.vector.z], res.gyro_bias_rps, rtol=0, atol=1e-15)
    for name, est in res.dov.items():
        assert abs(float(values[f"DOV {name} eta (arcsec)"]) - est.eta_rad / ARCSEC) < 1e-3


def test_same_numbers_as_replay_of_a_bag(run, tmp_path):
    """The node and ``dov-align replay`` of a bag of the same samples: one code path, one answer."""
    from dov_align_ros.offline.replay import ReplayOptions, replay_bag
    from dov_align_ros.offline.writer import write_simulation
    from imu_sim_ros.config import load_sim_config
    from imu_sim_ros.simulator import Simulator

    bag = tmp_path / "same_samples"
    write_simulation(Simulator(load_sim_config(SIM_FILE), seed=SEED), bag, "mcap", progress=False)
    res = replay_bag(bag, ReplayOptions(params_file=PARAMS_FILE)).result
    dov = _last(run.out["alignment/dov"], run.session.lock)
    assert res.phase == "done"
    assert abs(dov.vector.x - res.primary_dov.eta_rad) < 1e-6 * ARCSEC
    assert abs(dov.vector.y - res.primary_dov.xi_rad) < 1e-6 * ARCSEC
    mis = _last(run.out["alignment/misalignment"], run.session.lock)
    assert np.allclose([mis.vector.x, mis.vector.y, mis.vector.z], res.misalignment_rad, rtol=0,
                       atol=1e-6 * ARCSEC)


def test_every_output_reaches_default_qos_subscriber(run, direct):
    _, res, blk = direct
    lock = run.session.lock

    def last_imu_ns():
        m = _last(run.imu, lock)
        return 0 if m is None else m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
    # a subscriber behind the node takes the last samples from its reader queue later
    wait_until(lambda: last_imu_ns() >= blk.stamp_ns[0] + 359 * 10**9, 120.0)
    with lock:
        counts = {t: len(v) for t, v in run.out.items()}
        imu = list(run.imu)
    for topic, n in counts.items():
        assert n > 0, f"nothing on {topic} for a default-QoS subscriber"
    assert len(run.diag) >= 10
    level, message, values = alignment_status(run.diag)
    assert level == 0 and values["phase"] == "done", (level, message)
    # imu/data: the input samples, republished with the orientation of p once attitude is known. The
    # node publishes every one (reliable, depth 1000); a Python subscriber in this process may not keep
    # up with 2,000 messages/s on a loaded machine and DDS may drop what it falls behind by (8,653 of
    # 36,000 arrived in one CI run with a 20,000-deep reader): what arrives is a subsequence of the
    # input, in order, each message right, and it must reach the end of the run.
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in imu])
    idx = np.searchsorted(blk.stamp_ns, stamps)
    assert len(imu) >= 100, f"{len(imu)} of {len(blk.stamp_ns)} imu/data received"
    assert np.all(idx < len(blk.stamp_ns))
    assert np.array_equal(blk.stamp_ns[idx], stamps) and np.all(np.diff(stamps) > 0)
    t_s = (stamps - blk.stamp_ns[0]) * 1e-9
    cov0 = np.array([m.orientation_covariance[0] for m in imu])
    # coarse (0..180 s): covariance "unknown" on every sample, even once a provisional orientation
    # exists (from 10 s of data on, on the samples released after the next output tick)
    coarse = np.flatnonzero(t_s < 180.0)
    assert len(coarse), "no imu/data of the coarse phase received"
    assert np.all(cov0[coarse] == -1.0), t_s[coarse][cov0[coarse] != -1.0][:5]
    provisional = [imu[j] for j in coarse if t_s[j] >= 60.0]
    assert provisional, "no imu/data received between 60 s and 180 s"
    assert all(m.orientation.w != 1.0 or m.orientation.z != 0.0 for m in provisional)
    from dov_align_ros.ros.conversions import quat_times_rz
    j = len(imu) - 1
    assert t_s[j] >= 359.0, f"imu/data received up to {t_s[j]:.2f} s of 360 s"
    m, k = imu[j], int(idx[j])
    assert m.orientation_covariance[0] > 0.0 and m.orientation_covariance[4] > 0.0
    q = np.array([m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w])
    expect = quat_times_rz(res.q_bn_xyzw, blk.theta[k])
    assert min(np.linalg.norm(q - expect), np.linalg.norm(q + expect)) < 1e-4  # estimate of that time
    assert (m.angular_velocity.x, m.linear_acceleration.z) == (blk.omega_p[k, 0], blk.f_p[k, 2])
    assert m.header.frame_id == "imu_link"


def test_late_subscribers_get_final_values(run, direct):
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    _, res, _ = direct
    s = run.session
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    late = {t: s.collect(QuaternionStamped if t.endswith("attitude") else Vector3Stamped, t, latched)
            for t in OUTPUTS}
    late_default = s.collect(Vector3Stamped, "alignment/dov", QoSProfile(depth=10))
    assert wait_until(lambda: all(late.values()), 10.0), {t: len(v) for t, v in late.items()}
    dov = late["alignment/dov"][0]
    assert abs(dov.vector.x - res.primary_dov.eta_rad) < 1e-6 * ARCSEC
    assert abs(dov.vector.y - res.primary_dov.xi_rad) < 1e-6 * ARCSEC
    # A late default-QoS (volatile) subscriber gets no history, but the final values are re-published
    # at publish_rate_hz, so it hears them within one period.
    assert wait_until(lambda: bool(late_default), 5.0)
    assert abs(late_default[-1].vector.y - res.primary_dov.xi_rad) < 1e-6 * ARCSEC


def test_invalid_parameters_refused_with_reason(run):
    s = run.session
    cases = {"coarse_s": 5.0, "reuse_s": 500.0, "dov_estimator": "bogus", "stamp_source": "bogus",
             "publish_rate_hz": 0.0, "latitude_deg": 95.0, "reference_q_xyzw": [0.0, 0.0, 0.5, 0.5],
             "imu_qos_depth": 50}
    for name, value in cases.items():
        res = s.set_parameters("alignment_node", {name: value})[0]
        assert not res.successful, f"{name}={value!r} accepted"
        assert name in res.reason, f"{name}: reason {res.reason!r} does not name it"
    values = s.get_parameters("alignment_node", ["coarse_s", "dov_estimator"])
    assert values == {"coarse_s": 180.0, "dov_estimator": "best"}


def test_restart_service_and_parameter_change_restart(run):
    from std_srvs.srv import Trigger

    s = run.session
    _, _, before = alignment_status(run.diag)
    assert int(before["samples used"]) > 0
    restarts0 = int(before["restarts"])
    resp = s.call(Trigger, "alignment/restart", Trigger.Request())
    assert resp.success
    n0 = len(run.diag)

    def fresh(restarts):
        def pred():
            st = alignment_status(run.diag[n0:]) if len(run.diag) > n0 else None
            return st is not None and st[2]["phase"] == "waiting" and int(st[2]["samples used"]) == 0 \
                and int(st[2]["restarts"]) == restarts
        return pred

    assert wait_until(fresh(restarts0 + 1), 5.0), alignment_status(run.diag)
    level, _, _ = alignment_status(run.diag)
    assert level == 1  # WARN while waiting
    # A valid alignment parameter change is accepted and restarts the alignment.
    res = s.set_parameters("alignment_node", {"coarse_s": 200.0})[0]
    assert res.successful, res.reason
    n0 = len(run.diag)
    assert wait_until(fresh(restarts0 + 2), 5.0), alignment_status(run.diag)
    assert run.node.alive()


def test_clean_exit_on_sigint(run):
    rc = run.node.stop()
    assert rc == 0, run.node.output()
    out = run.node.output()
    assert "Traceback" not in out, out
    assert Path(run.node.log_path).exists()
