"""Bags as other recorders write them: namespaced absolute names, best-effort IMU, a 20 Hz turntable
with several joints, unrelated topics, another IMU frame, receive-time bag stamps; and the older
metadata layouts (version 4 sqlite3 and version 5 mcap). Topic discovery by name and by type."""

from __future__ import annotations

import json

import pytest
import yaml

from dov_align_ros.core.config import AlignmentConfig
from dov_align_ros.core.errors import BagError
from dov_align_ros.core.units import ARCSEC
from dov_align_ros.offline.reader import BagReader, TopicInfo, find_topic
from dov_align_ros.offline.replay import ReplayOptions, replay_bag
from dov_align_ros.offline.writer import write_simulation
from support import run_cli, short_sim
from synth import RecorderLayout, downgrade_metadata, write_recorder_bag

# Without the gyro/encoder calibration: on this 40-s timeline the (unconverged) filter moves by ~1" with
# the pair's offset estimate, which the 20 Hz recorder encoder's interpolation error in the ramps sets.
CFG = AlignmentConfig().replace(coarse_s=20.0, fine_s=20.0, reuse_s=10.0, encoder_calibration=False)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("recorder")
    out = {}
    sim = short_sim()
    write_simulation(sim, tmp / "plain", "sqlite3", progress=False)
    out["plain"] = tmp / "plain"
    for storage in ("sqlite3", "mcap"):
        sim = short_sim()
        write_recorder_bag(sim.blocks(), tmp / f"rec_{storage}", sim.truth, storage)
        out[f"rec_{storage}"] = tmp / f"rec_{storage}"
    sim = short_sim()
    write_recorder_bag(sim.blocks(), tmp / "rec_100hz", sim.truth, "mcap", RecorderLayout(turntable_every=1))
    out["rec_100hz"] = tmp / "rec_100hz"
    sim = short_sim()
    write_recorder_bag(sim.blocks(), tmp / "v4_sqlite3", sim.truth, "sqlite3")
    downgrade_metadata(tmp / "v4_sqlite3", 4)
    out["v4_sqlite3"] = tmp / "v4_sqlite3"
    sim = short_sim()
    write_recorder_bag(sim.blocks(), tmp / "v5_mcap", sim.truth, "mcap")
    downgrade_metadata(tmp / "v5_mcap", 5)
    out["v5_mcap"] = tmp / "v5_mcap"
    out["tmp"] = tmp
    return out


def _dov(res) -> dict[str, tuple[float, float]]:
    return {k: (v.eta_rad / ARCSEC, v.xi_rad / ARCSEC) for k, v in res.dov.items()}


@pytest.fixture(scope="module")
def plain_result(bags):
    return replay_bag(bags["plain"], ReplayOptions(config=CFG)).result


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_recorder_layout_replays_like_the_simulator_bag(bags, plain_result, storage):
    path = bags[f"rec_{storage}"]
    with BagReader(path) as bag:
        names = {t.name for t in bag.topics()}
        assert bag.version == 9
    assert {"/rosout", "/tf", "/robot1/imu/data_raw", "/robot1/turntable/joint_states"} <= names
    out = replay_bag(path, ReplayOptions(config=CFG))
    assert out.topics == {"imu": "/robot1/imu/data_raw", "turntable": "/robot1/turntable/joint_states",
                          "reference": "/robot1/reference/attitude", "fix": "/robot1/fix"}
    assert out.turntable_joint == "turntable"
    c = out.result.stats
    assert c.imu_messages == 4000 and c.joint_messages == 800  # 100 Hz IMU, 20 Hz turntable
    assert out.site_source.startswith("fix")
    res = out.result
    assert res.phase == "done" and res.stats.used == plain_result.stats.used
    got, want = _dov(res), _dov(plain_result)
    assert got.keys() == want.keys()
    # A 20 Hz encoder interpolated linearly is exact at constant rate but off by up to a h^2 / 8
    # (13" at 12 deg/s^2) in the acceleration ramps: small differences, mostly in the filter.
    assert abs(got["lsq"][0] - want["lsq"][0]) < 0.15 and abs(got["lsq"][1] - want["lsq"][1]) < 0.15
    assert abs(got["kalman"][0] - want["kalman"][0]) < 0.6 and abs(got["kalman"][1] - want["kalman"][1]) < 0.6
    assert abs(res.pitch_deg - plain_result.pitch_deg) * 3600 < 1.0
    assert abs(res.roll_deg - plain_result.roll_deg) * 3600 < 1.0


def test_recorder_layout_at_the_imu_rate_is_exact(bags, plain_result):
    """Namespace, other frame, extra topics, best-effort QoS, receive-time bag stamps, two joints:
    with the encoder at the IMU stamps the numbers are exactly those of the simulator's own bag."""
    res = replay_bag(bags["rec_100hz"], ReplayOptions(config=CFG)).result
    assert _dov(res) == _dov(plain_result)
    assert list(res.q_bn_xyzw) == list(plain_result.q_bn_xyzw)


@pytest.mark.parametrize("old,new", [("v4_sqlite3", "rec_sqlite3"), ("v5_mcap", "rec_mcap")])
def test_old_metadata_versions_give_the_same_numbers(bags, old, new):
    meta = yaml.safe_load((bags[old] / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] in (4, 5)
    assert isinstance(meta["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"], str)
    with BagReader(bags[old]) as bag:
        imu = next(t for t in bag.topics() if t.name.endswith("imu/data_raw"))
        assert imu.qos and imu.qos[0].reliability.name == "BEST_EFFORT"
    a = replay_bag(bags[old], ReplayOptions(config=CFG)).result
    b = replay_bag(bags[new], ReplayOptions(config=CFG)).result
    assert _dov(a) == _dov(b)
    assert list(a.q_bn_xyzw) == list(b.q_bn_xyzw)


def test_cli_replays_a_v4_bag_with_a_node_params_file(bags):
    params = bags["tmp"] / "node_params.yaml"
    params.write_text(yaml.safe_dump({"robot1": {"alignment_node": {"ros__parameters": {
        "coarse_s": 20.0, "fine_s": 20.0, "reuse_s": 10.0, "turntable_joint": "turntable",
        "publish_rate_hz": 2.0, "use_sim_time": True}}}}))
    js = bags["tmp"] / "v4.json"
    proc = run_cli("replay", bags["v4_sqlite3"], "--params-file", params, "--json", js)
    assert proc.returncode == 0, proc.stderr
    assert "publish_rate_hz" not in proc.stderr and "use_sim_time" not in proc.stderr  # node-only: silent
    doc = json.loads(js.read_text())
    assert doc["bag"]["metadata_version"] == 4
    assert doc["topics"]["imu"] == "/robot1/imu/data_raw"
    assert doc["config"]["coarse_s"] == 20.0
    assert doc["samples"]["joint_messages"] == 800


def test_topics_found_by_type_and_chosen_explicitly(bags):
    tmp = bags["tmp"]
    sim = short_sim()
    lay = RecorderLayout(namespace="", names={"imu": "/sensors/xsens/imu", "turntable": "/table/encoder",
                                               "reference": "/survey/attitude", "fix": "/gnss/fix"})
    write_recorder_bag(sim.blocks(), tmp / "renamed", sim.truth, "mcap", lay)
    out = replay_bag(tmp / "renamed", ReplayOptions(config=CFG))
    assert out.topics == {"imu": "/sensors/xsens/imu", "turntable": "/table/encoder",
                          "reference": "/survey/attitude", "fix": "/gnss/fix"}
    # explicit names, with or without the leading slash
    out2 = replay_bag(tmp / "renamed", ReplayOptions(config=CFG, imu_topic="sensors/xsens/imu",
                                                     turntable_topic="/table/encoder"))
    assert _dov(out2.result) == _dov(out.result)


def _topic(name: str, msgtype: str) -> TopicInfo:
    return TopicInfo(name, msgtype, 1)


def test_find_topic_rules():
    imu = "sensor_msgs/msg/Imu"
    topics = [_topic("/robot1/imu/data_raw", imu), _topic("/robot1/imu/data", imu),
              _topic("/tf", "tf2_msgs/msg/TFMessage")]
    assert find_topic(topics, "IMU", "imu/data_raw", imu).name == "/robot1/imu/data_raw"
    chosen = find_topic(topics, "IMU", "imu/data_raw", imu, explicit="robot1/imu/data")
    assert chosen.name == "/robot1/imu/data"
    two = [_topic("/a/imu/data_raw", imu), _topic("/b/imu/data_raw", imu)]
    with pytest.raises(BagError, match="several IMU topics.*--imu-topic"):
        find_topic(two, "IMU", "imu/data_raw", imu, option="--imu-topic")
    assert find_topic(two, "IMU", "imu/data_raw", imu, explicit="b/imu/data_raw").name == "/b/imu/data_raw"
    by_type = [_topic("/x", imu), _topic("/y", imu)]
    with pytest.raises(BagError, match="several sensor_msgs/msg/Imu topics"):
        find_topic(by_type, "IMU", "imu/data_raw", imu)
    with pytest.raises(BagError, match="has type tf2_msgs/msg/TFMessage, expected sensor_msgs/msg/Imu"):
        find_topic(topics, "IMU", "imu/data_raw", imu, explicit="/tf")
    assert find_topic([_topic("/tf", "tf2_msgs/msg/TFMessage")], "fix", "fix", "sensor_msgs/msg/NavSatFix",
                      required=False) is None
    # the node's own output is never taken for the reference by type
    qs = "geometry_msgs/msg/QuaternionStamped"
    assert find_topic([_topic("/alignment/attitude", qs)], "reference", "reference/attitude", qs,
                      required=False, exclude=("alignment/attitude",)) is None


def test_decoders_agree_with_rosbags():
    """The node's and replay's one decoder (core.cdr) gives what rosbags' deserializer gives, for every
    frame_id length (alignment), several joint names, and either byte order; it refuses what is not a
    whole message."""
    import numpy as np

    from dov_align_ros.core import cdr
    from dov_align_ros.offline import messages as m

    rng = np.random.default_rng(3)
    for n in range(0, 12):
        frame = "f" * n
        stamp = 1_700_000_000_123_456_789 + n
        w, f = rng.normal(size=3), rng.normal(size=3) * 9.8
        names = ["j" * (k + 1) for k in range(n % 4)] + ["turntable"]
        pos = rng.normal(size=len(names))
        for le in (True, False):
            raw = bytes(m.TYPESTORE.serialize_cdr(m.imu_msg(stamp, w, f, frame), m.IMU, little_endian=le))
            got = cdr.decode_imu(raw)
            ref = m.imu_sample(m.deserialize(raw, m.IMU))
            assert got[0] == ref[0] == stamp and got[1] == frame
            assert list(got[2]) == ref[1].tolist() and list(got[3]) == ref[2].tolist()
            raw = bytes(m.TYPESTORE.serialize_cdr(m.joint_state_msg(stamp, names, pos, pos * 0.1, frame),
                                                  m.JOINT_STATE, little_endian=le))
            assert cdr.decode_joint_state(raw)[:3] == (stamp, names, tuple(pos.tolist()))
    empty = m.serialize(m.joint_state_msg(5, [], []))
    assert cdr.decode_joint_state(empty)[:3] == (5, [], ())
    other = bytearray(m.serialize(m.imu_msg(1, [0, 0, 0], [0, 0, 9.8])))
    other[1] = 7  # not plain CDR
    for bad in (bytes(other), b"\x00\x01\x00\x00" + b"\x00" * 20, b"\x00\x01"):
        with pytest.raises(cdr.CdrError):
            cdr.decode_imu(bad)
