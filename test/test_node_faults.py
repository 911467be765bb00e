"""Fault matrix of alignment_node: the node fed from this process, each run compared with the replay of
the very messages it was sent (core.stream fed in send order, as ``dov-align replay`` feeds a bag).

Every run: the node's final ``alignment/dov`` equals the replay's to 1e-6" when the replay's result is
valid, or is NaN with /diagnostics ERROR and ``valid false`` when it is not; the counted reaction is
checked; a valid result is right (within 1" or 4 sigma of the truth). The single-sample faults (a
back-jumped stamp, a spike, duplicates, 10 % random loss) must give a valid, right result.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from dov_align_ros.core.config import AlignmentConfig  # noqa: E402
from dov_align_ros.core.units import ARCSEC  # noqa: E402
from harness import (  # noqa: E402
    Feeder,
    NodeProcess,
    RosSession,
    alignment_status,
    module_command,
    pick_domain,
    ros_env,
    wait_until,
)
from support import replay_events, sample_events  # noqa: E402

pytestmark = pytest.mark.ros
DOMAIN = pick_domain("test_node_faults")
RATE = 2000.0  # messages per stream per second of wall time: 20x real time at 100 Hz
ALIGN = {"coarse_s": 20.0, "fine_s": 30.0, "reuse_s": 10.0}


@pytest.fixture(scope="module")
def session():
    s = RosSession(DOMAIN, "test_node_faults")
    yield s
    s.close()


@pytest.fixture(scope="module")
def sim():
    from imu_sim_ros.config import load_sim_config
    from imu_sim_ros.ros.sim_node import default_config_file
    from imu_sim_ros.simulator import Simulator

    over = {"time.duration_s": 55.0,
            "turntable.sequence": [{"rest_s": 5.0}, {"move_deg": 720.0, "duration_s": 50.0}]}
    return Simulator(load_sim_config(default_config_file(), over), seed=5)


@pytest.fixture(scope="module")
def blk(sim):
    return sim.all_samples()


def replay_of(events, sim):
    """The replay of the very messages the node was sent (core.stream fed in send order)."""
    return replay_events(events, AlignmentConfig().replace(**ALIGN), sim.truth)


def run_node_on(session, tmp_path, name, events, sim, pause_at=None, pause_s=0.0):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    diags = session.collect(DiagnosticArray, "/diagnostics", QoSProfile(depth=50))
    args = [a for k, v in ALIGN.items() for a in ("-p", f"{k}:={v}")]
    node = NodeProcess(module_command("dov_align_ros.ros.alignment_node:main", args), ros_env(DOMAIN),
                       tmp_path / f"{name}.log", "alignment_node")
    truth = sim.truth
    feeder = Feeder(session, name, (truth.lat_deg, truth.lon_deg, truth.h_m), truth.q_bn_xyzw)
    try:
        feeder.wait_matched(detail=node.output)
        feeder.send(events, 2 * RATE, pause_at, pause_s)
        feeder.close()
        done = wait_until(lambda: (alignment_status(diags) or (0, "", {}))[2].get("phase") == "done", 60.0)
        assert done, f"{alignment_status(diags)}\n{node.output()}"
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        dov = session.collect(Vector3Stamped, "alignment/dov", latched)
        assert wait_until(lambda: bool(dov), 10.0), node.output()
        n = len(diags)
        assert wait_until(lambda: len(diags) > n, 5.0)
        level, message, values = alignment_status(diags)
        assert node.alive(), node.output()
        assert node.stop() == 0, node.output()
        return dov[-1].vector, level, message, values, node.output()
    finally:
        node.stop()


def check_same_as_replay(vec, level, values, want, sim, message=""):
    """The node published what the replay of its messages gives, or NaN and ERROR when invalid."""
    assert values["valid"] == ("true" if want.valid else "false"), (message, want.invalid_reasons, values)
    if want.valid:
        prim = want.primary_dov
        assert values["DOV estimator"] == want.dov_primary
        assert abs(vec.x - prim.eta_rad) < 1e-6 * ARCSEC and abs(vec.y - prim.xi_rad) < 1e-6 * ARCSEC
        err = (prim.eta_rad - sim.truth.eta_rad, prim.xi_rad - sim.truth.xi_rad)
        assert abs(err[0]) < max(1.0 * ARCSEC, 4 * prim.eta_sigma_rad), err[0] / ARCSEC
        assert abs(err[1]) < max(1.0 * ARCSEC, 4 * prim.xi_sigma_rad), err[1] / ARCSEC
        assert level in (0, 1)
    else:
        assert math.isnan(vec.x) and math.isnan(vec.y)
        assert level == 2 and values["DOV eta (arcsec)"] == "n/a"


def test_single_sample_faults_right_and_equal_to_replay(session, tmp_path, sim, blk):
    rng = np.random.default_rng(42)
    ev = sample_events(blk)
    imu_at = [i for i, e in enumerate(ev) if e[0] == "i"]
    lost = set(rng.choice(imu_at[100:], len(imu_at) // 10, replace=False).tolist())
    spike, jump = imu_at[2500], imu_at[3000]
    out = []
    for i, e in enumerate(ev):
        if i in lost and i not in (spike, jump):
            continue
        if i == spike:
            e = e[:3] + ([e[3][0], e[3][1] + 22.5, e[3][2]],) + e[4:]  # 1.5 -> 24 m/s^2 in one sample
        if i == jump:
            e = (e[0], e[1] - 100 * 10**9) + e[2:]  # one stamp 100 s early
        out.append(e)
        if i == imu_at[1500]:
            out.append(e)  # a duplicate
    want = replay_of(out, sim)
    assert want.valid, want.invalid_reasons
    vec, level, message, values, log = run_node_on(session, tmp_path, "single", out, sim)
    check_same_as_replay(vec, level, values, want, sim, message)
    assert int(values["rejected duplicate"]) == 1 and int(values["rejected stamp_outlier"]) == 1
    assert int(values["rejected outlier_accel"]) == 1 and int(values["samples lost"]) > 300
    assert int(values["restarts"]) == 0


def test_turntable_stream_stopping_leaves_the_rest_without_angle(session, tmp_path, sim, blk):
    # the samples after the last turntable sample have no angle: never used with a held one, counted
    ev = [e for e in sample_events(blk) if not (e[0] == "j" and e[1] > blk.stamp_ns[2500])]
    want = replay_of(ev, sim)
    assert "lsq" not in want.estimator_reasons and want.stats.uncovered == len(blk) - 2501
    vec, level, message, values, log = run_node_on(session, tmp_path, "stop", ev, sim)
    check_same_as_replay(vec, level, values, want, sim, message)
    assert int(values["samples without turntable angle"]) == want.stats.uncovered


def test_turning_table_without_encoder_is_invalid(session, tmp_path, sim, blk):
    ev = [e for e in sample_events(blk) if e[0] == "i"]
    want = replay_of(ev, sim)
    assert not want.valid
    vec, level, message, values, log = run_node_on(session, tmp_path, "noenc", ev, sim)
    check_same_as_replay(vec, level, values, want, sim, message)
    assert "gyro and encoder" in message and "INVALID" in message


def test_wrong_joint_name_is_invalid(session, tmp_path, sim, blk):
    ev = sample_events(blk, names=("pan", "tilt"))
    ev = [(e[0], e[1], e[2], e[3] * 2) if e[0] == "j" else e for e in ev]
    want = replay_of(ev, sim)
    vec, level, message, values, log = run_node_on(session, tmp_path, "joint", ev, sim)
    check_same_as_replay(vec, level, values, want, sim, message)
    assert not want.valid and int(values["turntable rejected"]) > 0


def test_alternating_frame_id_is_invalid_and_logged_once(session, tmp_path, sim, blk):
    ev = [e[:4] + (("imu_a" if (e[1] // 10**7) % 2 else "imu_b"),) if e[0] == "i" else e
          for e in sample_events(blk)]
    want = replay_of(ev, sim)
    vec, level, message, values, log = run_node_on(session, tmp_path, "frames", ev, sim)
    check_same_as_replay(vec, level, values, want, sim, message)
    assert not want.valid and int(values["frame changes"]) > 1000
    assert log.count("frame_id") <= 2, log


def test_bag_loop_restarts_and_cpu_stall_does_not_end_the_run(session, tmp_path, sim, blk):
    ev = sample_events(blk)
    k15 = 2 * int(np.searchsorted(blk.stamp_ns, blk.stamp_ns[0] + 15 * 10**9))
    looped = ev[:2 * 3000] + ev[k15:]  # 30 s, then back to 15 s (a loop), to the end
    want = replay_of(looped, sim)
    assert want.stats.restarts == 1
    # a 3 s pause of the feed mid-run (a stalled CPU or network) must not finish the alignment early
    vec, level, message, values, log = run_node_on(session, tmp_path, "loop", looped, sim,
                                                   pause_at=len(looped) // 2, pause_s=3.0)
    check_same_as_replay(vec, level, values, want, sim, message)
    assert int(values["restarts"]) == 1 and int(values["stream epochs"]) == 1
