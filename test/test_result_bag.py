"""``dov-align replay BAG --out-bag OUT``: the node's outputs as a rosbag2, read back.

The bag must hold what the node publishes (``imu/data`` for every finite input sample, ``alignment/*``,
``/diagnostics``) with the input stamps as header and bag time, the final values equal to the replay's
JSON, the orientation of each ``imu/data`` sample equal to ``C_b^n Rz(theta)`` from the result known at
its stamp, and the recorded QoS the node offers.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from dov_align_ros.core.rotations import quat_times_rz
from dov_align_ros.core.units import ARCSEC, stamp_ns
from dov_align_ros.offline import messages as m
from dov_align_ros.offline.reader import BagReader
from dov_align_ros.offline.writer import write_simulation
from imu_sim_ros.config import load_sim_config
from imu_sim_ros.simulator import Simulator
from support import run_cli, short_sim_dict

pytestmark = pytest.mark.slow  # one replay with --out-bag shared by the module (~12 s of CPU)

# long enough for a valid result (a shorter fine alignment leaves the Kalman DOV off its own sigma:
# then the node, and so the result bag, publishes NaN attitude; test_invalid_result_carries_nan)
SHORT = {"coarse_s": 40.0, "fine_s": 60.0, "reuse_s": 20.0}
OUTPUTS = ("alignment/attitude", "alignment/misalignment", "alignment/dov", "alignment/gyro_bias",
           "alignment/accel_bias", "alignment/gravity_disturbance", "alignment/pose")
TYPES = {"alignment/attitude": m.QUATERNION_STAMPED,
         "alignment/gravity_disturbance": "geometry_msgs/msg/AccelWithCovarianceStamped",
         "alignment/pose": "geometry_msgs/msg/PoseWithCovarianceStamped"}


def _read(path) -> tuple[dict, dict[str, list], str]:
    """(topic -> TopicInfo, topic -> [(bag time, message)], storage id)."""
    with BagReader(path) as bag:
        topics = {t.name: t for t in bag.topics()}
        msgs: dict[str, list] = {name: [] for name in topics}
        for topic, t_bag, data in bag.messages(list(topics.values())):
            msgs[topic.name].append((t_bag, m.deserialize(data, topic.msgtype)))
        storage = bag.storage_id
    return topics, msgs, storage


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("result_bag")
    sim = Simulator(load_sim_config(short_sim_dict(duration_s=85.0, rest_s=5.0, move_deg=1200.0,
                                                   move_s=80.0)))
    write_simulation(sim, tmp / "in", "sqlite3", progress=False, namespace="robot1")
    params = tmp / "params.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": SHORT}}))
    proc = run_cli("replay", tmp / "in", "--params-file", params, "--json", tmp / "out.json",
                   "--out-bag", tmp / "out")
    assert proc.returncode == 0, proc.stderr  # a valid result
    assert "out bag" in proc.stdout
    topics, msgs, storage = _read(tmp / "out")
    _, inputs, _ = _read(tmp / "in")
    return {"tmp": tmp, "params": params, "doc": json.loads((tmp / "out.json").read_text()), "topics": topics,
            "msgs": msgs, "storage": storage, "inputs": inputs}


def test_topics_types_qos_and_storage(replayed):
    topics = replayed["topics"]
    assert replayed["storage"] == "mcap"  # the default
    want = {"/robot1/imu/data": m.IMU, "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}
    want.update({f"/robot1/{t}": TYPES.get(t, "geometry_msgs/msg/Vector3Stamped") for t in OUTPUTS})
    assert {n: t.msgtype for n, t in topics.items()} == want
    for name in OUTPUTS:
        qos = topics[f"/robot1/{name}"].qos[0]
        assert qos.durability.name == "TRANSIENT_LOCAL" and qos.reliability.name == "RELIABLE", name
    assert all(t.count > 0 for t in topics.values()), {n: t.count for n, t in topics.items()}


def test_final_values_equal_the_replay_json(replayed):
    doc, msgs = replayed["doc"], replayed["msgs"]
    t_dov, dov = msgs["/robot1/alignment/dov"][-1]
    assert t_dov == stamp_ns(dov.header.stamp)
    assert dov.vector.x / ARCSEC == pytest.approx(doc["dov"]["eta_arcsec"], abs=1e-9)
    assert dov.vector.y / ARCSEC == pytest.approx(doc["dov"]["xi_arcsec"], abs=1e-9)
    _, mis = msgs["/robot1/alignment/misalignment"][-1]
    got = [mis.vector.x / ARCSEC, mis.vector.y / ARCSEC, mis.vector.z / ARCSEC]
    want = [doc["misalignment_arcsec"][k] for k in ("east", "north", "up")]
    assert got == pytest.approx(want, abs=1e-9)
    _, att = msgs["/robot1/alignment/attitude"][-1]
    assert list(m.quaternion_xyzw(att)) == pytest.approx(doc["attitude"]["quaternion_xyzw"], abs=1e-12)
    _, diag = msgs["/diagnostics"][-1]
    values = {kv.key: kv.value for kv in diag.status[0].values}
    assert values["phase"] == "done" and int(diag.status[0].level) == 0
    assert float(values["DOV eta (arcsec)"]) == pytest.approx(doc["dov"]["eta_arcsec"], abs=1e-3)
    assert int(values["samples used"]) == doc["samples"]["used"]
    # every output is stamped (header and bag time) with an input stamp, the last one with the last sample's
    in_stamps = {t for t, _ in replayed["inputs"]["/robot1/imu/data_raw"]}
    for name in [f"/robot1/{t}" for t in OUTPUTS] + ["/diagnostics"]:
        for t_bag, msg in msgs[name]:
            assert t_bag == stamp_ns(msg.header.stamp) and t_bag in in_stamps, name
    # biases only from the fine alignment on: fewer messages than the attitude (coarse has it too)
    assert len(msgs["/robot1/alignment/gyro_bias"]) < len(msgs["/robot1/alignment/attitude"])
    # the gravity disturbance and the pose: NaN until the final result, then the result with its sigmas
    t_final = msgs["/robot1/alignment/dov"][-1][0]  # the final result's stamp (snapshots at done share it)
    dgs = [g for _, g in msgs["/robot1/alignment/gravity_disturbance"]]
    running = [g for t, g in msgs["/robot1/alignment/gravity_disturbance"] if t < t_final]
    assert len(running) > 10 and all(math.isnan(g.accel.accel.linear.x) and g.accel.covariance[0] == -1.0
                                     for g in running)
    g = dgs[-1].accel
    grav = -g.accel.linear.x / (doc["dov"]["eta_arcsec"] * ARCSEC)
    assert 9.79 < grav < 9.80 and -g.accel.linear.y / grav / ARCSEC == pytest.approx(doc["dov"]["xi_arcsec"])
    cov = np.asarray(g.covariance).reshape(6, 6)
    assert math.sqrt(cov[0, 0]) / grav / ARCSEC == pytest.approx(doc["dov"]["eta_sigma_arcsec"])
    assert math.sqrt(cov[1, 1]) / grav / ARCSEC == pytest.approx(doc["dov"]["xi_sigma_arcsec"])
    assert cov[0, 1] / math.sqrt(cov[0, 0] * cov[1, 1]) == pytest.approx(doc["dov"]["eta_xi_corr"])
    assert cov[2, 2] == -1.0 and cov[3, 3] == -1.0 and g.accel.linear.z == 0.0
    poses = [p for _, p in msgs["/robot1/alignment/pose"]]
    assert all(math.isnan(p.pose.pose.orientation.w)
               for t, p in msgs["/robot1/alignment/pose"] if t < t_final)
    pose = poses[-1].pose
    o = pose.pose.orientation
    assert [o.x, o.y, o.z, o.w] == pytest.approx(doc["attitude"]["quaternion_xyzw"], abs=1e-12)
    pcov = np.asarray(pose.covariance).reshape(6, 6)
    sig = doc["attitude"]["sigma_arcsec"]
    assert pcov[0, 0] == -1.0 and np.sqrt(np.diag(pcov)[3:]) / ARCSEC == pytest.approx(
        [sig["east"], sig["north"], sig["up"]])


def test_imu_data_is_the_input_with_the_orientation_known_at_its_stamp(replayed):
    msgs, inputs = replayed["msgs"], replayed["inputs"]
    raw = inputs["/robot1/imu/data_raw"]
    joints = inputs["/robot1/turntable/joint_states"]
    theta = {stamp_ns(j.header.stamp): float(j.position[0]) for _, j in joints}
    out = msgs["/robot1/imu/data"]
    assert len(out) == len(raw)  # every sample is finite here
    attitudes = [(stamp_ns(a.header.stamp), m.quaternion_xyzw(a))
                 for _, a in msgs["/robot1/alignment/attitude"]]
    fine_from = min(stamp_ns(g.header.stamp) for _, g in msgs["/robot1/alignment/gyro_bias"])
    unknown = known = 0
    for (_, msg_in), (t_out, msg_out) in zip(raw, out):
        stamp = stamp_ns(msg_in.header.stamp)
        assert t_out == stamp == stamp_ns(msg_out.header.stamp)
        assert msg_out.angular_velocity.z == msg_in.angular_velocity.z
        assert msg_out.linear_acceleration.x == msg_in.linear_acceleration.x
        assert msg_out.header.frame_id == msg_in.header.frame_id
        before = [q for t, q in attitudes if t <= stamp]
        q_out = np.array([msg_out.orientation.x, msg_out.orientation.y, msg_out.orientation.z,
                          msg_out.orientation.w])
        if before:
            np.testing.assert_allclose(q_out, quat_times_rz(before[-1], theta[stamp]), atol=1e-12)
        cov = np.asarray(msg_out.orientation_covariance)
        if stamp < fine_from:
            assert cov[0] == -1.0
            unknown += 1
        else:
            assert cov[0] > 0.0 and cov[4] > 0.0 and cov[8] > 0.0 and cov[1] == 0.0
            known += 1
    assert unknown > 100 and known > 100, (unknown, known)


def test_sqlite3_storage_and_refusals(replayed, tmp_path):
    tmp = replayed["tmp"]
    out = tmp_path / "out_sqlite"
    proc = run_cli("replay", tmp / "in", "--params-file", replayed["params"], "--out-bag", out,
                   "--out-bag-storage", "sqlite3", "--quiet")
    assert proc.returncode == 0, proc.stderr
    topics, msgs, storage = _read(out)
    assert storage == "sqlite3"
    assert {n: len(v) for n, v in msgs.items()} == {n: len(v) for n, v in replayed["msgs"].items()}
    for bad, why in ((out, "exists already"), (tmp_path / "missing" / "x", "does not exist")):
        proc = run_cli("replay", tmp / "in", "--params-file", replayed["params"], "--out-bag", bad)
        assert proc.returncode == 2 and why in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "missing").exists()


def test_invalid_result_carries_nan(replayed):
    """A result marked invalid (``valid``/``invalid_reasons``, the validity of the interface spec) is
    written as NaN with an ERROR status, as the node publishes it."""
    import dataclasses

    from dov_align_ros.offline.replay import ReplayOptions, replay_bag
    from dov_align_ros.offline.result_bag import diagnostics_msg, result_outputs

    res = replay_bag(replayed["tmp"] / "in", ReplayOptions(params_file=replayed["params"],
                                                            progress=False)).result
    good = result_outputs(res, "imu_link")
    assert math.isfinite(good["alignment/dov"].vector.x)
    assert math.isfinite(good["alignment/attitude"].quaternion.w)
    bad = dataclasses.replace(res)
    bad.valid, bad.attitude_valid, bad.invalid_reasons = False, False, ["estimators disagree"]
    out = result_outputs(bad, "imu_link")
    assert math.isnan(out["alignment/dov"].vector.x) and math.isnan(out["alignment/attitude"].quaternion.w)
    assert math.isnan(out["alignment/misalignment"].vector.z)
    # the DOV invalid but the attitude sound (lsq spoiled, kalman published as NaN here): attitude kept
    half = dataclasses.replace(res)
    half.valid, half.attitude_valid = False, True
    out = result_outputs(half, "imu_link")
    assert math.isnan(out["alignment/dov"].vector.x) and math.isfinite(out["alignment/attitude"].quaternion.w)
    status = diagnostics_msg(bad, "/alignment_node", "imu_link").status[0]
    assert int(status.level) == 2 and "estimators disagree" in status.message
    assert {kv.key: kv.value for kv in status.values}["valid"] == "false"
