"""The node's input transport (ros/input_pump.py, ros/qos_match.py): every way of waiting delivers every
serialized message, the fast path hides behind its version check, the subscription's reliability
follows the publishers, and the node in each input mode uses every sample, publishes imu/data from the
input bytes and stops on SIGINT under a fast feed without a traceback."""

from __future__ import annotations

import math
import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from dov_align_ros.ros import input_pump  # noqa: E402
from dov_align_ros.ros.qos_match import BEST_EFFORT, RELIABLE, matched_reliability  # noqa: E402
from harness import (  # noqa: E402
    Feeder,
    NodeProcess,
    RosSession,
    module_command,
    pick_domain,
    ros_env,
    wait_until,
)

pytestmark = pytest.mark.ros
DOMAIN = pick_domain("test_node_input")


def test_matched_reliability_as_the_recorder():
    assert matched_reliability([], RELIABLE) == RELIABLE
    assert matched_reliability([], BEST_EFFORT) == BEST_EFFORT
    assert matched_reliability([RELIABLE, RELIABLE], BEST_EFFORT) == RELIABLE
    assert matched_reliability([RELIABLE, BEST_EFFORT], RELIABLE) == BEST_EFFORT
    assert matched_reliability([BEST_EFFORT], RELIABLE) == BEST_EFFORT


def test_version_check_and_mode_choice(monkeypatch):
    monkeypatch.setattr(input_pump, "rclpy_version", lambda: "7.1.9")
    assert input_pump.waitset_supported()[0]
    monkeypatch.setattr(input_pump, "rclpy_version", lambda: "8.0.0")
    ok, why = input_pump.waitset_supported()
    assert not ok and "8.0.0" in why
    monkeypatch.setenv(input_pump.MODE_ENV, "Executor")
    assert input_pump.requested_mode() == "executor"
    monkeypatch.setenv(input_pump.MODE_ENV, "EVENTS")
    assert input_pump.requested_mode() == "events"
    monkeypatch.setenv(input_pump.MODE_ENV, "bogus")
    with pytest.raises(ValueError, match="bogus"):
        input_pump.requested_mode()
    assert input_pump.make_pump(None, None, None, 10, None, None, mode="callbacks") is None


@pytest.fixture(scope="module")
def session():
    s = RosSession(DOMAIN, "test_node_input")
    yield s
    s.close()


def _imu(stamp_ns: int, x: float) -> tuple:
    """An IMU event (``support.sample_events``): angular_velocity.x = ``x``, linear_acceleration.z = 9.8."""
    return ("i", stamp_ns, [x, 0.0, 0.0], [0.0, 0.0, 9.8], "imu_link")


def _subscription_reliability(session, topic: str, node_name: str):
    infos = [i for i in session.node.get_subscriptions_info_by_topic(topic) if i.node_name == node_name]
    return infos[0].qos_profile.reliability if infos else None


@pytest.mark.parametrize("mode", ["waitset", "events", "executor", "auto"])
def test_pump_delivers_every_message_and_follows_publisher_qos(session, mode, monkeypatch):
    """In-process: a pump on a node of the session's context; 3000 IMU + 300 joint messages in bursts;
    then a best-effort publisher appears and the subscription is re-created best effort."""
    from rclpy.qos import ReliabilityPolicy
    from sensor_msgs.msg import Imu, JointState

    from dov_align_ros.core import cdr

    if mode == "auto":  # an unknown rclpy version: the public executor, even when waitset is asked for
        monkeypatch.setattr(input_pump, "rclpy_version", lambda: "99.0.0")
        other = rclpy.create_node("pump_forced", context=session.context)
        forced = input_pump.make_pump(other, Imu, JointState, 10, None, threading.Lock(), mode="waitset")
        assert forced.mode == "executor"
        forced.destroy()
        other.destroy_node()
    parent = rclpy.create_node(f"pump_{mode}", context=session.context)
    got_imu, got_joint, lock = [], [], threading.Lock()

    def on_batch(imus, joints, imu_received_ns):
        # EventsExecutor gives no message info: the receive time is unknown (0) there, known elsewhere
        assert len(imu_received_ns) == len(imus)
        assert all((r == 0) if mode == "events" else (r > 0) for r in imu_received_ns)
        got_imu.extend(imus)
        got_joint.extend(joints)

    pump = input_pump.make_pump(parent, Imu, JointState, 5000, on_batch, lock, mode=mode)
    assert pump.mode == ("executor" if mode == "auto" else mode)
    pump.start()
    feeder = Feeder(session, f"pump_{mode}")
    be = None
    try:
        feeder.wait_matched(20.0)
        t0 = 1_000_000_000_000
        events = []
        for k in range(3000):
            events.append(_imu(t0 + k * 10_000_000, k * 1e-3))
            if k % 10 == 0:
                events.append(("j", 0, ["turntable"], [float(k)]))
        feeder.send(events, rate=10000.0)  # in bursts of 40
        assert wait_until(lambda: len(got_imu) >= 3000 and len(got_joint) >= 300, 30.0), \
            (len(got_imu), len(got_joint))
        with lock:
            decoded = [cdr.decode_imu(r) for r in got_imu]
        assert [d[0] for d in decoded] == [t0 + k * 10_000_000 for k in range(3000)]
        assert [d[2][0] for d in decoded] == [k * 1e-3 for k in range(3000)]
        assert pump.publishers(input_pump.IMU_TOPIC) == 1 or wait_until(
            lambda: pump.publishers(input_pump.IMU_TOPIC) == 1, 5.0)
        assert _subscription_reliability(session, "/imu/data_raw", f"pump_{mode}_input") == \
            ReliabilityPolicy.RELIABLE
        be = Feeder(session, f"pump_{mode}_best_effort", depth=10, best_effort=True)
        assert wait_until(lambda: _subscription_reliability(session, "/imu/data_raw", f"pump_{mode}_input")
                          == ReliabilityPolicy.BEST_EFFORT, 20.0)
        assert pump.qos_changes >= 1 and pump.reliability(input_pump.IMU_TOPIC) == BEST_EFFORT
        n = len(got_imu)
        assert wait_until(lambda: be.pub_imu.get_subscription_count() >= 1, 20.0)
        be.send([_imu(t0, 0.5)])
        assert wait_until(lambda: len(got_imu) > n, 20.0)  # the best-effort publisher is heard
        assert pump.error is None
    finally:
        pump.destroy()
        for f in (feeder, be):
            if f is not None:
                f.close(wait_acked=False)
        parent.destroy_node()
    assert not pump._thread.is_alive()


def _status(diags):
    from dov_align_ros.ros.diagnostics import STATUS_NAME, status_values

    for arr in reversed(diags):
        for st in arr.status:
            if st.name == STATUS_NAME:
                return status_values(st)
    return {}


@pytest.mark.parametrize("mode", ["waitset", "events", "executor", "callbacks"])
def test_node_input_modes(session, tmp_path, mode):
    """The node in each input mode: every IMU message counted, imu/data published from the input bytes
    (same stamps and rates, orientation covariance set), then SIGINT during a fast feed: exit 0, no
    traceback."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import Imu

    diags = session.collect(DiagnosticArray, "/diagnostics", QoSProfile(depth=50))
    back = session.collect(Imu, "imu/data", QoSProfile(depth=10000))
    feeder = Feeder(session, mode, site=(32.0, 118.8, 20.0))
    feeder.imu_msg.orientation_covariance[0] = 0.0  # so that the -1 on imu/data is the node's doing
    cmd = module_command("dov_align_ros.ros.alignment_node:main", ["-p", "finish_timeout_s:=0.0"])
    node = NodeProcess(cmd,
                       ros_env(DOMAIN, {input_pump.MODE_ENV: mode}), tmp_path / f"node_{mode}.log",
                       "alignment_node")
    n = 2000
    t0 = 1_000_000_000_000
    stop_feed = threading.Event()
    try:
        feeder.wait_matched(detail=node.output)
        events = []
        for k in range(n + 10):
            stamp = t0 + k * 10_000_000
            events.append(("j", stamp, ["turntable"], [0.0]))
            if k < n:
                events.append(_imu(stamp, k * 1e-6))
        feeder.send(events, rate=4000.0)
        assert wait_until(lambda: _status(diags).get("imu messages") == str(n), 30.0), \
            (_status(diags), node.output())
        assert wait_until(lambda: len(back) >= n - 5, 20.0), (len(back), node.output())
        with session.lock:
            out = list(back)
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in out]
        assert stamps == [t0 + k * 10_000_000 for k in range(len(out))]
        assert [m.angular_velocity.x for m in out] == [k * 1e-6 for k in range(len(out))]
        assert all(m.header.frame_id == "imu_link" and m.orientation_covariance[0] == -1.0 for m in out)
        assert all(math.isclose(m.linear_acceleration.z, 9.8) for m in out)

        def flood():  # as fast as this process publishes
            k = n
            while not stop_feed.is_set():
                feeder.send([_imu(t0 + k * 10_000_000, 0.0)])
                k += 1

        feeder_thread = threading.Thread(target=flood, daemon=True)
        feeder_thread.start()
        time.sleep(1.0)
        rc = node.stop()
        stop_feed.set()
        feeder_thread.join(timeout=5.0)
        text = node.output()
        assert rc == 0, text
        assert "Traceback" not in text and "input processing failed" not in text, text
        want = "executor callbacks" if mode == "callbacks" else f"{mode} thread"
        assert f"input: serialized messages, {want}" in text, text
    finally:
        stop_feed.set()
        node.stop()
        feeder.close(wait_acked=False)
