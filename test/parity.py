"""Parity harness (test scaffolding, not shipped): the same serialized messages through ``alignment_node`` as
live topics and through ``dov-align replay`` as a bag, and every number, count and validity reason
compared.

* :func:`scenario_messages`: the messages of a short simulated run (turntable turning), each stream
  serialized once (``offline.messages``, rosbags' CDR), with a mutation applied (a case of the issue:
  frame_id change, truncated messages, zero stamps, a late or paused stream, a bag loop...).
* :func:`replay_of`: those messages in their natural order written into a rosbag2 and replayed by
  :func:`~dov_align_ros.offline.replay.replay_bag`, the code behind ``dov-align replay``.
* :class:`Feed`: how the node gets them: messages per second of each stream, a start offset (arrival lag)
  of either stream, pauses of the publisher, a SIGSTOP of the node process, busy loops beside it.
* :func:`run_node`: the node on its own process and domain, fed from this process (the publisher sends
  the very bytes), its final ``/diagnostics`` status, ``alignment/*`` messages and ``imu/data``.
* :func:`compare`: the node's outputs against what the node publishes for the replay's result
  (``ros.diagnostics.build_status``, ``ros.outputs.output_messages``): every diagnostics key but the node's
  own facts, the status level and message (the reasons), every component of every result topic (NaN where
  invalid), exactly; and ``imu/data``: the input bytes of each released sample, its orientation written in.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness import (
    FastStampCollector,
    NodeProcess,
    RosSession,
    alignment_status,
    module_command,
    ros_env,
    wait_until,
)

IMU, JOINT = "i", "j"
ALIGN = {"coarse_s": 20.0, "fine_s": 30.0, "reuse_s": 10.0}
NODE_FACT_KEYS = frozenset({"imu frame", "site", "reference", "reference rejected", "imu publishers", "input",
                            "imu stream lost"})
"""/diagnostics keys about the node itself (publishers, input mode, stalls), not about the data."""


@dataclass
class Msg:
    """One message: stream (:data:`IMU` or :data:`JOINT`), its record time (bag time: the true sample time)
    and its serialized bytes."""

    kind: str
    t_ns: int
    data: bytes


def scenario_sim(seed: int = 5, duration_s: float = 60.0):
    from imu_sim_ros.config import load_sim_config
    from imu_sim_ros.simulator import Simulator
    from support import short_sim_dict

    return Simulator(load_sim_config(short_sim_dict(duration_s=duration_s, rest_s=5.0, move_deg=660.0,
                                                    move_s=duration_s - 5.0)), seed=seed)


def serialize_imu(t: int, w, f, frame: str = "imu_link") -> bytes:
    from dov_align_ros.offline import messages as m

    return m.serialize(m.imu_msg(t, w, f, frame))


def serialize_joint(t: int, theta: float, names=("turntable",)) -> bytes:
    from dov_align_ros.offline import messages as m

    return m.serialize(m.joint_state_msg(t, list(names), [theta] * len(names), [0.0] * len(names)))


def scenario_messages(sim, imu: Callable | None = None, joint: Callable | None = None,
                      blocks=None) -> list[Msg]:
    """Joint k then IMU k for every sample (as the simulator publishes them). ``imu(k, t, w, f)`` /
    ``joint(k, t, theta)`` may return another ``Msg`` (or bytes), or None to leave the message out."""
    b = sim.all_samples() if blocks is None else blocks
    out: list[Msg] = []
    for k, t in enumerate(b.stamp_ns.tolist()):
        th = float(b.theta[k])
        got = joint(k, t, th) if joint is not None else serialize_joint(t, th)
        if got is not None:
            out.append(got if isinstance(got, Msg) else Msg(JOINT, t, got))
        w, f = b.omega_p[k].tolist(), b.f_p[k].tolist()
        got = imu(k, t, w, f) if imu is not None else serialize_imu(t, w, f)
        if got is not None:
            out.append(got if isinstance(got, Msg) else Msg(IMU, t, got))
    return out


def align_config(align: dict | None = None):
    from dov_align_ros.core.config import AlignmentConfig

    return AlignmentConfig().replace(**(align or ALIGN))


def replay_of(messages: list[Msg], truth, bag: Path, align: dict | None = None):
    """The messages, in their order, as a bag (with fix and reference), through ``replay_bag``."""
    from dov_align_ros.offline import messages as m
    from dov_align_ros.offline.replay import ReplayOptions, replay_bag
    from dov_align_ros.offline.writer import LATCHED, RELIABLE, BagWriter

    with BagWriter(bag, "mcap") as w:
        for topic, typ, qos in (("/imu/data_raw", m.IMU, RELIABLE), ("/turntable/joint_states", m.JOINT_STATE,
                                RELIABLE), ("/fix", m.NAVSATFIX, LATCHED),
                                ("/reference/attitude", m.QUATERNION_STAMPED, LATCHED)):
            w.add_topic(topic, typ, qos)
        t0 = messages[0].t_ns
        w.write("/fix", t0, m.navsatfix_msg(t0, truth.lat_deg, truth.lon_deg, truth.h_m))
        w.write("/reference/attitude", t0, m.quaternion_stamped_msg(t0, truth.q_bn_xyzw))
        last = t0
        for msg in messages:
            last = max(last + 1, msg.t_ns)  # bag time never goes back (a loop's second pass follows on)
            w.write_raw("/imu/data_raw" if msg.kind == IMU else "/turntable/joint_states", last, msg.data)
    return replay_bag(bag, ReplayOptions(config=align_config(align), progress=False))


@dataclass
class Feed:
    """How the messages reach the node (wall clock)."""

    rate: float = 2000.0  # messages per second of each stream
    imu_delay_s: float = 0.0  # the IMU stream starts this much later (and stays that far behind)
    joint_delay_s: float = 0.0  # the turntable stream, likewise
    pauses: tuple[tuple[float, float], ...] = ()  # (fraction of the feed, seconds): the publisher stops
    node_stall: tuple[float, float] | None = None  # (fraction of the feed, seconds): SIGSTOP of the node
    busy: int = 0  # `python3 -c 'while True: pass'` processes during the run
    depth: int = 40000  # the node's imu_qos_depth (its history must hold what a stall holds back)

    def describe(self) -> str:
        parts = [f"{self.rate:g}/s"]
        if self.imu_delay_s:
            parts.append(f"IMU +{self.imu_delay_s:.3g} s")
        if self.joint_delay_s:
            parts.append(f"turntable +{self.joint_delay_s:.3g} s")
        parts += [f"pause {s:.2g} s at {f:.0%}" for f, s in self.pauses]
        if self.node_stall:
            parts.append(f"node stopped {self.node_stall[1]:.2g} s at {self.node_stall[0]:.0%}")
        if self.busy:
            parts.append(f"{self.busy} busy loops")
        return ", ".join(parts)

    def schedule(self, messages: list[Msg]) -> list[tuple[float, Msg]]:
        """(due wall time from the start, message), in sending order."""
        idx = {IMU: 0, JOINT: 0}
        delay = {IMU: self.imu_delay_s, JOINT: self.joint_delay_s}
        due = []
        for msg in messages:
            due.append((delay[msg.kind] + idx[msg.kind] / self.rate, len(due), msg))
            idx[msg.kind] += 1
        span = max(d for d, _, _ in due) if due else 0.0
        shifted = []
        for d, i, msg in due:
            d += sum(s for f, s in self.pauses if d >= f * span)
            shifted.append((d, i, msg))
        shifted.sort(key=lambda e: (e[0], e[1]))
        return [(d, msg) for d, _, msg in shifted]


@dataclass
class NodeOutcome:
    level: int
    message: str
    values: dict[str, str]
    topics: dict[str, object]
    imu_data: list[bytes] = field(default_factory=list)
    log: str = ""
    seconds: float = 0.0


OUTPUT_TOPICS = ("alignment/attitude", "alignment/misalignment", "alignment/dov", "alignment/gyro_bias",
                 "alignment/accel_bias")


def run_node(session: RosSession, domain: int, messages: list[Msg], truth, feed: Feed, log_path: Path,
             align: dict | None = None, with_imu_data: bool = False) -> NodeOutcome:
    """Start alignment_node, send ``messages`` as ``feed`` says (the publishers then leave: end of data),
    and return its final outputs."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu, JointState, NavSatFix, NavSatStatus

    t_start = time.monotonic()
    args = [a for k, v in (align or ALIGN).items() for a in ("-p", f"{k}:={v}")]
    args += ["-p", f"imu_qos_depth:={feed.depth}"]
    diags = session.collect(DiagnosticArray, "/diagnostics", QoSProfile(depth=50))
    node = NodeProcess(module_command("dov_align_ros.ros.alignment_node:main", args), ros_env(domain),
                       log_path, "alignment_node")
    feeder = rclpy.create_node(f"parity_feeder_{os.getpid()}_{int(t_start * 1000) % 100000}",
                               context=session.context)
    back = None
    if with_imu_data:
        back = FastStampCollector(session, Imu, "imu/data", keep_data=True,
                                  qos=QoSProfile(depth=50000, reliability=ReliabilityPolicy.RELIABLE))
    busy: list[subprocess.Popen] = []
    stall: threading.Thread | None = None
    try:
        rel = QoSProfile(depth=len(messages) + 10, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        pub = {IMU: feeder.create_publisher(Imu, "imu/data_raw", rel),
               JOINT: feeder.create_publisher(JointState, "turntable/joint_states", rel)}
        fix = NavSatFix()
        fix.latitude, fix.longitude, fix.altitude = truth.lat_deg, truth.lon_deg, truth.h_m
        fix.status.status = NavSatStatus.STATUS_FIX
        feeder.create_publisher(NavSatFix, "fix", latched).publish(fix)
        ref = QuaternionStamped()
        ref.quaternion.x, ref.quaternion.y, ref.quaternion.z, ref.quaternion.w = \
            (float(v) for v in truth.q_bn_xyzw)
        feeder.create_publisher(QuaternionStamped, "reference/attitude", latched).publish(ref)
        ok = wait_until(lambda: pub[IMU].get_subscription_count() >= 1
                        and pub[JOINT].get_subscription_count() >= 1
                        and (back is None or back.publisher_count() >= 1), 60.0)
        assert ok, f"alignment_node did not subscribe\n{node.output()}"
        time.sleep(0.5)
        busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(feed.busy)]
        plan = feed.schedule(messages)
        t0 = time.monotonic()
        if feed.node_stall is not None:
            at, secs = feed.node_stall
            stall = threading.Thread(target=_stop_and_continue, args=(node.pid, t0 + at * plan[-1][0], secs),
                                     daemon=True)
            stall.start()
        for i, (due, msg) in enumerate(plan):
            if i % 20 == 0:
                wait = t0 + due - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            pub[msg.kind].publish(msg.data)
        if stall is not None:
            stall.join()
        from rclpy.duration import Duration

        for p in pub.values():
            assert p.wait_for_all_acked(Duration(seconds=120.0)), "the node did not acknowledge the feed"
        feeder.destroy_node()
        feeder = None
        for p in busy:
            p.kill()
            p.wait()
        busy = []
        done = wait_until(lambda: (alignment_status(diags) or (0, "", {}))[2].get("phase") == "done", 90.0)
        assert done, f"no done phase: {alignment_status(diags)}\n{node.output()}"
        # The alignment may be done before the data end: wait for the node to have taken every message
        # (a loaded node works through its backlog after the feed); a lost one shows in the comparison.
        sent = (str(sum(m.kind == IMU for m in messages)), str(sum(m.kind == JOINT for m in messages)))

        def taken() -> bool:
            v = (alignment_status(diags) or (0, "", {}))[2]
            return (v.get("imu messages"), v.get("turntable messages")) == sent
        wait_until(taken, 60.0)
        got = {t: session.collect(QuaternionStamped if t.endswith("attitude") else Vector3Stamped, t, latched)
               for t in OUTPUT_TOPICS}
        wait_until(lambda: all(got.values()), 5.0)
        n = len(diags)
        assert wait_until(lambda: len(diags) > n + 1, 10.0)
        if back is not None:  # imu/data: until it stops growing
            size = -1
            while size != len(back.data):
                size = len(back.data)
                time.sleep(0.5)
        level, message, values = alignment_status(diags)
        assert node.alive(), node.output()
        return NodeOutcome(level, message, values, {t: (v[-1] if v else None) for t, v in got.items()},
                           list(back.data) if back is not None else [], node.output(),
                           time.monotonic() - t_start)
    finally:
        for p in busy:
            p.kill()
            p.wait()
        if back is not None:
            back.close()
        if feeder is not None:
            feeder.destroy_node()
        node.stop()


def _stop_and_continue(pid: int, at: float, seconds: float) -> None:
    time.sleep(max(0.0, at - time.monotonic()))
    try:
        os.kill(pid, signal.SIGSTOP)
        time.sleep(seconds)
    finally:
        os.kill(pid, signal.SIGCONT)


# ------------------------------------------------------------------------------------------------ compare
def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def _fields(msg) -> dict[str, float]:
    if msg is None:
        return {}
    if hasattr(msg, "quaternion"):
        q = msg.quaternion
        return {"x": q.x, "y": q.y, "z": q.z, "w": q.w}
    v = msg.vector
    return {"x": v.x, "y": v.y, "z": v.z}


def compare(node: NodeOutcome, want, imu_frame: str = "imu_link") -> list[str]:
    """Every difference between the node's outputs and what the node publishes for ``want`` (the replay's
    final result); empty when they agree."""
    from dov_align_ros.ros.diagnostics import NodeFacts, build_status, level_value, status_values
    from dov_align_ros.ros.outputs import output_messages

    diffs: list[str] = []
    st = build_status(want, NodeFacts(name="/alignment_node", site="x", reference="topic", imu_publishers=1))
    expect = status_values(st)
    for key in sorted(set(expect) | set(node.values)):
        if key in NODE_FACT_KEYS:
            continue
        if expect.get(key) != node.values.get(key):
            diffs.append(f"diagnostics {key!r}: node {node.values.get(key)!r}, replay {expect.get(key)!r}")
    if level_value(st.level) != node.level:
        diffs.append(f"level: node {node.level}, replay {level_value(st.level)}")
    if st.message != node.message:
        diffs.append(f"message: node {node.message!r}, replay {st.message!r}")
    expect_msgs = output_messages(want, None, "enu", imu_frame)  # the topics compared have no g in them
    for topic in OUTPUT_TOPICS:
        a, b = _fields(node.topics.get(topic)), _fields(expect_msgs.get(topic))
        if a.keys() != b.keys():
            diffs.append(f"{topic}: node {'a message' if a else 'none'}, replay {'one' if b else 'none'}")
            continue
        for k in a:
            if not _same(a[k], b[k]):
                diffs.append(f"{topic}.{k}: node {a[k]!r}, replay {b[k]!r}")
    return diffs


def imu_data_errors(outputs: list[bytes], messages: list[Msg]) -> list[str]:
    """``imu/data`` must be the input messages, in stamp order within each loop, each the input's bytes
    with only the orientation (and its covariance) written in: compare everything but those 13 doubles."""
    from dov_align_ros.core import cdr

    def body(raw: bytes) -> tuple:
        stamp, frame, w, f = cdr.decode_imu(raw)
        return stamp, frame, w, f

    inputs = []
    for msg in messages:
        if msg.kind != IMU:
            continue
        try:
            inputs.append(body(msg.data))
        except cdr.CdrError:
            continue
    want_by_key: dict[tuple, int] = {}
    for item in inputs:
        want_by_key[item] = want_by_key.get(item, 0) + 1
    errors = []
    for raw in outputs:
        item = body(raw)
        if want_by_key.get(item, 0) <= 0:
            errors.append(f"imu/data {item[0]}: not an input message (or more often than sent)")
            if len(errors) > 5:
                break
            continue
        want_by_key[item] -= 1
    return errors


def right_within_sigma(res, truth, k: float = 4.0) -> bool:
    """A valid result's published DOV within ``k`` sigma (or 1") of the truth."""
    prim = res.primary_dov
    if prim is None:
        return False
    de, dx = prim.eta_rad - truth.eta_rad, prim.xi_rad - truth.xi_rad
    arcsec = math.pi / 180 / 3600
    return abs(de) < max(arcsec, k * prim.eta_sigma_rad) and abs(dx) < max(arcsec, k * prim.xi_sigma_rad)


def lost_seconds(messages: list[Msg], kind: str, a_ns: int, b_ns: int) -> int:
    """Messages of ``kind`` with a record time in [a, b)."""
    return int(np.count_nonzero([(m.kind == kind and a_ns <= m.t_ns < b_ns) for m in messages]))


# ------------------------------------------------------------------------------------------------ cases
@dataclass
class Case:
    """A case of the issue: its messages (from the scenario's simulator), the feed it is sent with by
    default, and what the replay's result must be (``check(result, messages, sim)`` raises)."""

    name: str
    messages: Callable
    feed: Feed
    check: Callable
    imu_data: bool = False


def _at(sim, s: float) -> int:
    return int(sim.start_ns) + int(round(s * 1e9))


def _frame_change(sim):
    n = sim.n_samples
    return scenario_messages(sim, imu=lambda k, t, w, f: serialize_imu(t, w, f, "imu_b" if k >= n // 2 else
                                                                        "imu_link"))


def _malformed(sim):
    def imu(k, t, w, f):
        raw = serialize_imu(t, w, f)
        if k == 1500:
            return raw[:-10]  # truncated Imu
        if k == 3500:
            return raw.replace(b"imu_link", b"imu_l\xffnk")  # frame_id not UTF-8
        return raw

    def joint(k, t, th):
        raw = serialize_joint(t, th)
        return raw[:30] if k == 2500 else raw  # truncated JointState
    return scenario_messages(sim, imu=imu, joint=joint)


def _zero_stamps(sim):
    def imu(k, t, w, f):  # the record time stays the true one
        return Msg(IMU, t, serialize_imu(0 if 2000 <= k < 2100 else t, w, f))
    return scenario_messages(sim, imu=imu)


def _turntable_late(late_s):
    def build(sim):
        t1 = _at(sim, late_s)
        return scenario_messages(sim, joint=lambda k, t, th: serialize_joint(t, th) if t >= t1 else None)
    return build


def _imu_late(late_s):
    def build(sim):
        t1 = _at(sim, late_s)
        return scenario_messages(sim, imu=lambda k, t, w, f: serialize_imu(t, w, f) if t >= t1 else None)
    return build


def _joint_pause(a_s, b_s):
    def build(sim):
        a, b = _at(sim, a_s), _at(sim, b_s)
        return scenario_messages(sim, joint=lambda k, t, th: None if a <= t < b else serialize_joint(t, th))
    return build


def _imu_pause(a_s, b_s):
    def build(sim):
        a, b = _at(sim, a_s), _at(sim, b_s)
        return scenario_messages(sim, imu=lambda k, t, w, f: None if a <= t < b else serialize_imu(t, w, f))
    return build


def _loop(sim):
    """[0, 35 s], then the stamps of [10 s, 60 s] again with another noise draw: a bag loop's second pass
    (the values differ, so a sample given the other pass's bytes shows on imu/data)."""
    other = scenario_sim(seed=sim.seed + 100, duration_s=sim.duration_s)
    first = [m for m in scenario_messages(sim) if m.t_ns < _at(sim, 35.0)]
    second = [m for m in scenario_messages(other) if m.t_ns >= _at(sim, 10.0)]
    return first + second


def _valid_and_right(sim, res) -> None:
    assert res.valid, res.invalid_reasons
    assert right_within_sigma(res, sim.truth), res.primary_dov


def _check_clean(res, msgs, sim):
    _valid_and_right(sim, res)
    c = res.stats
    assert (c.lost, c.uncovered, c.rejected, c.restarts, c.epochs) == (0, 0, 0, 0, 0)


def _check_frame(res, msgs, sim):
    assert not res.valid and res.stats.frame_changes == 1
    assert any("frame_id" in r for r in res.invalid_reasons)


def _check_malformed(res, msgs, sim):
    c = res.stats
    assert c.rejected_by_reason == {"malformed": 2} and c.joint_rejected_by_reason == {"malformed": 1}
    _valid_and_right(sim, res)


def _check_zero(res, msgs, sim):
    c = res.stats
    assert c.rejected_by_reason == {"zero_stamp": 100} and (c.epochs, c.restarts) == (0, 0)
    _valid_and_right(sim, res)


def _check_late(late_s):
    def check(res, msgs, sim):
        _valid_and_right(sim, res)
        assert res.stats.uncovered == int(round(late_s * sim.rate_hz)) and res.stats.restarts == 0
    return check


def _check_arrival(res, msgs, sim):
    _check_clean(res, msgs, sim)


def _check_imu_late(res, msgs, sim):
    _valid_and_right(sim, res)
    assert res.stats.uncovered == 0 and res.stats.lost == 0


def _check_joint_pause(res, msgs, sim):
    _valid_and_right(sim, res)
    assert res.stats.uncovered == 0 and res.stats.restarts == 0 and res.checks["gyro_encoder_bad"] == 0


def _check_imu_pause(a_s, b_s):
    def check(res, msgs, sim):
        _valid_and_right(sim, res)
        assert res.stats.lost == int(round((b_s - a_s) * sim.rate_hz)) and res.stats.restarts == 1
    return check


def _check_loop(res, msgs, sim):
    _valid_and_right(sim, res)
    assert res.stats.epochs == 1 and res.stats.restarts == 1 and res.checks["gyro_encoder_bad"] == 0


CASES = {c.name: c for c in (
    Case("clean", scenario_messages, Feed(rate=2000.0), _check_clean, imu_data=True),
    Case("frame_id change", _frame_change, Feed(rate=2000.0), _check_frame),
    Case("malformed", _malformed, Feed(rate=2000.0), _check_malformed),
    Case("100 zero stamps", _zero_stamps, Feed(rate=400.0), _check_zero),
    Case("turntable 2.3 s late", _turntable_late(2.3), Feed(rate=1000.0), _check_late(2.3)),
    Case("turntable sent 2.3 s late", scenario_messages, Feed(rate=2000.0, joint_delay_s=2.3),
         _check_arrival),
    Case("turntable sent 10 s late", scenario_messages, Feed(rate=1000.0, joint_delay_s=10.0),
         _check_arrival),
    Case("IMU sent 10 s late", scenario_messages, Feed(rate=1000.0, imu_delay_s=10.0), _check_arrival),
    Case("IMU 10 s late", _imu_late(10.0), Feed(rate=2000.0), _check_imu_late),
    Case("turntable pause 10 s", _joint_pause(25.0, 35.0), Feed(rate=2000.0), _check_joint_pause),
    Case("IMU pause 10 s", _imu_pause(12.0, 22.0), Feed(rate=2000.0), _check_imu_pause(12.0, 22.0)),
    Case("node stopped 5 s", scenario_messages, Feed(rate=1000.0, node_stall=(0.4, 5.0)), _check_clean),
    Case("publisher pauses", scenario_messages, Feed(rate=4000.0, pauses=((0.3, 1.5), (0.7, 3.0))),
         _check_clean),
    Case("bag loop", _loop, Feed(rate=2000.0), _check_loop, imu_data=True),
    Case("clean under load", scenario_messages, Feed(rate=2000.0, busy=2), _check_clean, imu_data=True),
)}
