"""The results a consumer gets from a running ``alignment_node`` (issue 17), on one node fed several short
simulator runs in a row (50 Hz, 40 s, the timeline coarse 10 s + fine 30 s: the alignment ends with the
last sample, 39.98 s, one sample period short of 40 s):

* run 1: ``examples/dov_consumer.py`` gets DOV and covariance from ``alignment/gravity_disturbance`` and
  exits 0; the message, ``alignment/pose`` and ``/diagnostics`` (every key of docs/diagnostics.md) agree
  with ``dov-align replay`` of the same samples; ``survey_log`` holds the run, and ``dov-align survey``
  of the bag into the same folder gives the same row;
* run 2: the same simulator started again after ``done`` (a new publisher, stamps jumping back): NaN on
  every output, then ``done`` again with the same numbers (no finished-flag hang);
* the restart service: NaN at once on every latched output for a late subscriber, and a consumer started
  then waits for the next run (3) instead of taking the old value;
* run 4 without the turntable topic: the final result is invalid, the consumer exits 3.

The tests run in order on the module's node.
"""

from __future__ import annotations

import csv
import math
import re
import sys
import time

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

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
DOMAIN = pick_domain("test_node_results")
ARCSEC = math.pi / 180.0 / 3600.0
SPEED = 8.0
SEED = 4
PARAMS = {"coarse_s": 10.0, "fine_s": 30.0, "reuse_s": 0.0, "dov_estimator": "lsq"}
CONSUMER = REPO_DIR / "examples" / "dov_consumer.py"
LATCHED_TOPICS = ("alignment/attitude", "alignment/misalignment", "alignment/dov", "alignment/gyro_bias",
                  "alignment/accel_bias", "alignment/gravity_disturbance", "alignment/pose")
_CONSUMER_LINE = re.compile(r'DOV eta (-?[\d.]+)" \+- ([\d.]+)", xi (-?[\d.]+)" \+- ([\d.]+)", '
                            r"correlation ([-+][\d.]+)")


def _types():
    from geometry_msgs.msg import (
        AccelWithCovarianceStamped,
        PoseWithCovarianceStamped,
        QuaternionStamped,
        Vector3Stamped,
    )
    return {"alignment/attitude": QuaternionStamped, "alignment/pose": PoseWithCovarianceStamped,
            "alignment/gravity_disturbance": AccelWithCovarianceStamped}, Vector3Stamped


def _latched():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _first_number(msg) -> float:
    """The first number a consumer would read from an output message."""
    if hasattr(msg, "accel"):
        return msg.accel.accel.linear.x
    if hasattr(msg, "pose"):
        return msg.pose.pose.orientation.w
    if hasattr(msg, "quaternion"):
        return msg.quaternion.w
    return msg.vector.x


class Node:
    pass


@pytest.fixture(scope="module")
def node(tmp_path_factory):
    from diagnostic_msgs.msg import DiagnosticArray

    tmp = tmp_path_factory.mktemp("node_results")
    sim_cfg = yaml.safe_load((REPO_DIR / "config" / "sim_table1.yaml").read_text())
    sim_cfg["time"].update(rate_hz=50.0, duration_s=40.0)
    sim_cfg["turntable"]["sequence"] = [{"rest_s": 2.0}, {"move_deg": 480.0, "duration_s": 38.0}]
    (tmp / "sim.yaml").write_text(yaml.safe_dump(sim_cfg))
    (tmp / "params.yaml").write_text(yaml.safe_dump({"/**": {"ros__parameters": PARAMS}}))
    n = Node()
    n.tmp, n.sim_file, n.params = tmp, tmp / "sim.yaml", tmp / "params.yaml"
    n.survey = tmp / "survey"
    n.session = s = RosSession(DOMAIN, "test_node_results")
    types, vec = _types()
    n.out = {t: s.collect(types.get(t, vec), t, _latched()) for t in LATCHED_TOPICS}
    n.diag = s.collect(DiagnosticArray, "/diagnostics")
    n.proc = NodeProcess(module_command("dov_align_ros.ros.alignment_node:main", [
        "--params-file", str(n.params), "-p", f"survey_log:={n.survey}"]),
        ros_env(DOMAIN), tmp / "alignment_node.log", "alignment_node")
    n.runs = 0
    try:
        assert wait_until(lambda: alignment_status(n.diag) is not None, 30.0), n.proc.output()
        yield n
    finally:
        rc = n.proc.stop()
        s.close()
        assert rc == 0, n.proc.output()


def consumer(n, name: str, *params: str) -> NodeProcess:
    args = [sys.executable, str(CONSUMER), "--ros-args", "-p", "timeout_s:=120.0", *params]
    return NodeProcess(args, ros_env(DOMAIN, source_tree=False), n.tmp / f"{name}.log", name)


def sim_start(n, *extra: str) -> NodeProcess:
    """One simulator run (it waits for the aligner's subscription, exits when its samples are out)."""
    n.runs += 1
    return NodeProcess(module_command("imu_sim_ros.ros.sim_node:main", [
        "-p", f"config_file:={n.sim_file}", "-p", f"speed_factor:={SPEED}", "-p", f"seed:={SEED}",
        "-p", "exit_when_done:=true", "-p", "wait_for_subscribers:=1", *extra]),
        ros_env(DOMAIN), n.tmp / f"sim{n.runs}.log", "imu_sim_node")


def sim_end(sim: NodeProcess) -> None:
    rc = sim.wait(timeout=40.0 / SPEED + 60.0)
    if rc is None:
        sim.stop()
    assert rc == 0, sim.output()


def sim_run(n, *extra: str) -> None:
    sim_end(sim_start(n, *extra))


def wait_done(n, since: int, timeout: float = 30.0):
    """The latest status once it has phase done after a status of another phase, among those received
    after index ``since`` (the previous run's done can still arrive after the next run began)."""
    def done():
        with n.session.lock:
            arrs = n.diag[since:]
        phases = [st[2]["phase"] for st in (alignment_status([a]) for a in arrs) if st is not None]
        return "done" in phases[next((i for i, p in enumerate(phases) if p != "done"), len(phases)):]
    assert wait_until(done, timeout), (alignment_status(n.diag), n.proc.output()[-3000:])
    return alignment_status(n.diag)


@pytest.fixture(scope="module")
def replayed(node):
    """``dov-align replay`` of a bag of the same samples (same config and seed)."""
    from dov_align_ros.offline.replay import ReplayOptions, replay_bag
    from dov_align_ros.offline.writer import write_simulation
    from imu_sim_ros.config import load_sim_config
    from imu_sim_ros.simulator import Simulator

    bag = node.tmp / "same_samples"
    write_simulation(Simulator(load_sim_config(node.sim_file), seed=SEED), bag, "mcap", progress=False)
    return bag, replay_bag(bag, ReplayOptions(params_file=node.params, progress=False))


def _consumer_numbers(text: str) -> tuple[float, ...]:
    m = _CONSUMER_LINE.search(text)
    assert m, text
    return tuple(float(v) for v in m.groups())


# ------------------------------------------------------------------------------------------------
def test_run1_consumer_gets_dov_and_covariance_from_one_message(node, replayed):
    from dov_align_ros.core.gravity_disturbance import site_gravity

    before = consumer(node, "consumer1")  # started before the data: it waits
    time.sleep(2.0)
    assert before.alive(), before.output()
    since = len(node.diag)
    sim_run(node)
    _, _, values = wait_done(node, since)
    assert before.wait(30.0) == 0, before.output()
    _, outcome = replayed
    res, prim = outcome.result, outcome.result.primary_dov
    assert res.valid and res.phase == "done" and res.stats.used == 2000  # the whole 40 s, no sample more
    eta, s_eta, xi, s_xi, corr = _consumer_numbers(before.output())
    assert (eta, xi) == pytest.approx((prim.eta_rad / ARCSEC, prim.xi_rad / ARCSEC), abs=1e-3)
    assert (s_eta, s_xi) == pytest.approx((prim.eta_sigma_rad / ARCSEC, prim.xi_sigma_rad / ARCSEC), abs=1e-3)
    assert corr == pytest.approx(prim.eta_xi_corr, abs=1e-4)
    assert "normal gravity at the fix" in before.output()
    # the message itself, to the last digit: the replay's numbers
    with node.session.lock:
        dg = node.out["alignment/gravity_disturbance"][-1]
        pose = node.out["alignment/pose"][-1]
    lat, _, h = outcome.site
    g = site_gravity("paper_eq2", lat, h)
    lin, cov = dg.accel.accel.linear, np.asarray(dg.accel.covariance).reshape(6, 6)
    assert dg.header.frame_id == "enu"
    assert dg.header.stamp.sec * 10**9 + dg.header.stamp.nanosec == res.stamp_ns
    want = (-prim.eta_rad * g, -prim.xi_rad * g, 0.0)
    assert (lin.x, lin.y, lin.z) == pytest.approx(want, rel=1e-12, abs=1e-15)
    np.testing.assert_allclose(cov[:2, :2], g * g * prim.covariance_rad2(), rtol=1e-12)
    assert cov[2, 2] == -1.0 and cov[3, 3] == -1.0 and cov[4, 4] == cov[5, 5] == 0.0
    o, pcov = pose.pose.pose.orientation, np.asarray(pose.pose.covariance).reshape(6, 6)
    if res.attitude_valid:
        assert [o.x, o.y, o.z, o.w] == pytest.approx(list(res.q_bn_xyzw), abs=1e-12)
        np.testing.assert_allclose(np.sqrt(np.diag(pcov)[3:]), res.attitude_sigma_rad, rtol=1e-12)
    else:  # (the short timeline leaves the Kalman attitude spoiled: no final pose)
        assert math.isnan(o.w) and pcov[3, 3] == -1.0
    assert pcov[0, 0] == -1.0
    # /diagnostics says the same, by its documented keys
    assert values["final"] == "true" and values["valid"] == "true"
    assert float(values["DOV eta (arcsec)"]) == pytest.approx(prim.eta_rad / ARCSEC, abs=1e-3)
    assert float(values["DOV eta-xi correlation"]) == pytest.approx(prim.eta_xi_corr, abs=1e-4)
    node.first = (lin.x, lin.y, tuple(dg.accel.covariance))
    node.first_dov_arcsec = (eta, xi)


def test_diagnostics_keys_are_the_documented_ones(node):
    from dov_align_ros.core.status import FIXED_KEYS, KEY_FAMILIES
    from test_diagnostics_contract import documented_keys

    fixed, families = documented_keys()
    assert tuple(fixed) == FIXED_KEYS and tuple(families) == KEY_FAMILIES
    with node.session.lock:
        arrays = list(node.diag)
    phases = set()
    for arr in arrays:
        for st in arr.status:
            keys = [kv.key for kv in st.values]
            assert keys[:len(fixed)] == fixed, keys
            assert all(k.startswith(KEY_FAMILIES) for k in keys[len(fixed):]), keys[len(fixed):]
            phases.add({kv.key: kv.value for kv in st.values}["phase"])
    assert {"waiting", "coarse", "fine", "done"} <= phases


def test_survey_log_gives_the_table_of_replaying_the_bag(node, replayed):
    from support import run_cli_process

    rows = list(csv.DictReader(open(node.survey / "survey.csv", newline="")))
    assert len(rows) == 1 and rows[0]["kind"] == "node" and rows[0]["source"] == "/alignment_node"
    bag, _ = replayed
    proc = run_cli_process("survey", bag, "--out", node.survey, "--params-file", node.params,
                           "--workers", "1", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader(open(node.survey / "survey.csv", newline="")))
    assert sorted(r["kind"] for r in rows) == ["bag", "node"]
    live, bag_row = sorted(rows, key=lambda r: r["kind"], reverse=True)
    same = ("time_utc", "stamp_ns", "latitude_deg", "longitude_deg", "height_m", "site_source", "eta_arcsec",
            "xi_arcsec", "eta_sigma_arcsec", "xi_sigma_arcsec", "eta_xi_corr", "dov_estimator", "valid",
            "heading_deg", "samples_used", "params_hash", "software_commit", "station", "station_eta_arcsec")
    assert {k: live[k] for k in same} == {k: bag_row[k] for k in same}
    assert live["consistency"] == bag_row["consistency"] == "combined" and live["station_p"] == "1.00000"


def test_run2_a_new_publisher_after_done_restarts_and_ends_the_same_way(node):
    since, marks = len(node.diag), {t: len(v) for t, v in node.out.items()}
    sim_run(node)  # the same samples again: the stamps jump back, a new epoch
    _, _, values = wait_done(node, since)
    assert int(values["restarts"]) >= 1 and values["valid"] == "true"
    with node.session.lock:
        got = {t: list(v[marks[t]:]) for t, v in node.out.items()}
        dg = node.out["alignment/gravity_disturbance"][-1]
    for topic, msgs in got.items():  # the new run began with NaN on every output
        assert any(math.isnan(_first_number(m)) for m in msgs), topic
    assert (dg.accel.accel.linear.x, dg.accel.accel.linear.y, tuple(dg.accel.covariance)) == node.first
    assert "Traceback" not in node.proc.output()


def test_restart_publishes_nan_everywhere_and_the_consumer_waits_for_the_next_run(node):
    from std_srvs.srv import Trigger

    s = node.session
    assert s.call(Trigger, "alignment/restart", Trigger.Request()).success
    types, vec = _types()
    late = {t: s.collect(types.get(t, vec), t, _latched()) for t in LATCHED_TOPICS}
    assert wait_until(lambda: all(late.values()), 10.0), {t: len(v) for t, v in late.items()}
    for topic, msgs in late.items():
        assert math.isnan(_first_number(msgs[0])), f"{topic}: a late subscriber got the previous run's value"
    waiting = consumer(node, "consumer3")
    time.sleep(3.0)
    assert waiting.alive(), waiting.output()  # NaN: no valid result, it keeps waiting
    since = len(node.diag)
    sim_run(node)
    wait_done(node, since)
    assert waiting.wait(30.0) == 0, waiting.output()
    assert "no valid final DOV" in waiting.output()
    eta, _, xi, _, _ = _consumer_numbers(waiting.output())
    assert (eta, xi) == node.first_dov_arcsec  # the same samples: the same answer, to the printed digit
    rows = list(csv.DictReader(open(node.survey / "survey.csv", newline="")))
    # every final result was logged; runs 1-3 are the same samples (the same node and final stamp): one
    # run, replaced each time, not three
    assert sum(r["kind"] == "node" for r in rows) == 1 and "survey_log: run" in node.proc.output()
    assert node.proc.output().count("survey_log: run") == 3


def test_run4_invalid_result_ends_the_consumer_with_3(node):
    since, mark = len(node.diag), len(node.out["alignment/gravity_disturbance"])
    sim = sim_start(node, "-r", "turntable/joint_states:=/nowhere")  # the table turns, no encoder reaches it

    def new_run():  # the same stamps again: a new epoch, NaN published; then start the consumer
        with node.session.lock:
            return any(math.isnan(_first_number(msg))
                       for msg in node.out["alignment/gravity_disturbance"][mark:])
    assert wait_until(new_run, 30.0), node.proc.output()[-2000:]
    waiting = consumer(node, "consumer4")
    sim_end(sim)
    _, message, values = wait_done(node, since)
    assert values["valid"] == "false" and values["final"] == "true"
    assert waiting.wait(30.0) == 3, waiting.output()
    assert "ended INVALID" in waiting.output() and "gyro and encoder disagree" in waiting.output()
    with node.session.lock:
        dg = node.out["alignment/gravity_disturbance"][-1]
    assert math.isnan(dg.accel.accel.linear.x) and dg.accel.covariance[0] == -1.0


# ------------------------------------------------------------------------------------------------
# start-up refusals (no fixture: each node refuses to start)
@pytest.mark.parametrize("args, says", [
    (["-r", "alignment_node:imu/data_raw:=/robot9/imu"],
     "node-specific remapping not followed by the input node alignment_node_input: imu/data_raw -> "
     "/robot9/imu (the input would stay on /imu/data_raw); remap globally instead: --ros-args "
     "-r imu/data_raw:=/robot9/imu"),
    (["-p", "coarse_sec:=20.0"], "unknown parameter 'coarse_sec' (did you mean 'coarse_s'?)"),
])
def test_node_refuses_what_it_cannot_follow(tmp_path, args, says):
    proc = NodeProcess(module_command("dov_align_ros.ros.alignment_node:main", args), ros_env(DOMAIN),
                       tmp_path / "refused.log", "alignment_node")
    rc = proc.wait(60.0)
    if rc is None:
        proc.stop()
    out = proc.output()
    assert rc == 2 and says in out, out
    assert len([ln for ln in out.splitlines() if "error" in ln]) == 1 and "Traceback" not in out, out


def test_node_refuses_an_unknown_key_of_its_parameters_file(tmp_path):
    params = tmp_path / "p.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {**PARAMS, "publish_period_s": 0.5}}}))
    cmd = module_command("dov_align_ros.ros.alignment_node:main", ["--params-file", str(params)])
    proc = NodeProcess(cmd, ros_env(DOMAIN), tmp_path / "refused.log", "alignment_node")
    rc = proc.wait(60.0)
    if rc is None:
        proc.stop()
    assert rc == 2 and "unknown parameter 'publish_period_s'" in proc.output(), proc.output()
