"""simulate -> replay round trip: the bag carries the simulator's samples bit for bit, and replaying it
gives exactly the pipeline's answer for the same samples fed directly; a full Table 1 run lands on the
truth. Every CLI call runs in a subprocess (LOCALHOST discovery, private ROS domain)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from dov_align_ros.core.config import AlignmentConfig
from dov_align_ros.core.pipeline import AlignmentPipeline
from dov_align_ros.core.units import ARCSEC
from dov_align_ros.offline import messages as m
from dov_align_ros.offline.jsonio import to_jsonable
from dov_align_ros.offline.reader import BagReader
from dov_align_ros.offline.replay import ReplayOptions, replay_bag
from imu_sim_ros.config import load_sim_config
from imu_sim_ros.simulator import Simulator
from support import ROOT, run_cli, short_sim_dict, stream_result

SHORT_ALIGN = {"coarse_s": 20.0, "fine_s": 20.0, "reuse_s": 10.0}
TRUTH_KEYS = {"eta_arcsec", "xi_arcsec", "q_bn_xyzw", "lat_deg", "lon_deg", "h_m", "dg_mgal"}


def write_params(path: Path, **params: float) -> Path:
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
    return path


def direct_result(sim_source, cfg: AlignmentConfig):
    """The stream fed the simulator's samples directly (no bag), site and reference from the truth."""
    sim = Simulator(load_sim_config(sim_source))
    return stream_result(sim, cfg), sim


def test_pipeline_answer_does_not_depend_on_the_push_split():
    """The contract replay relies on (docs/architecture.md): any split of the same samples gives the
    same numbers. Replay pushes about one second at a time, the node one sample at a time."""
    cfg = AlignmentConfig().replace(**SHORT_ALIGN)
    answers = []
    for size in (4000, 1000, 100, 7):
        sim = Simulator(load_sim_config(short_sim_dict()))
        pipe = AlignmentPipeline(cfg)
        pipe.set_site(sim.truth.lat_deg, sim.truth.lon_deg, sim.truth.h_m)
        pipe.set_reference(sim.truth.q_bn_xyzw)
        for block in sim.blocks(size):
            pipe.push(block.stamp_ns, block.omega_p, block.f_p, block.theta)
        res = pipe.finish()
        answers.append((size, res.q_bn_xyzw.tolist(), {k: v for k, v in res.dov.items()}))
    for size, q, dov in answers[1:]:
        assert dov == answers[0][2], f"DOV with pushes of {size} differs from one push of 4000"
        assert q == answers[0][1], f"attitude with pushes of {size} differs from one push of 4000"


@pytest.fixture(scope="module")
def short_bags(tmp_path_factory):
    """One short simulated bag per storage, made by the CLI."""
    tmp = tmp_path_factory.mktemp("roundtrip")
    cfg_path = tmp / "short.yaml"
    cfg_path.write_text(yaml.safe_dump(short_sim_dict()))
    params = write_params(tmp / "params.yaml", **SHORT_ALIGN)
    bags = {}
    for storage in ("sqlite3", "mcap"):
        out = tmp / f"short_{storage}"
        proc = run_cli("simulate", "--config", cfg_path, "--out", out, "--storage", storage)
        assert proc.returncode == 0, proc.stderr
        bags[storage] = out
    return {"bags": bags, "config": cfg_path, "params": params, "tmp": tmp}


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_simulate_writes_the_spec_topics(short_bags, storage):
    bag_path = short_bags["bags"][storage]
    sim = Simulator(load_sim_config(short_sim_dict()))
    first = next(sim.blocks(10))
    with BagReader(bag_path) as bag:
        assert bag.version == 9 and bag.storage_id == storage
        topics = {t.name: t for t in bag.topics()}
        assert {n: t.msgtype for n, t in topics.items()} == {
            "/imu/data_raw": m.IMU, "/turntable/joint_states": m.JOINT_STATE,
            "/reference/attitude": m.QUATERNION_STAMPED, "/fix": m.NAVSATFIX}
        assert topics["/imu/data_raw"].count == sim.n_samples == topics["/turntable/joint_states"].count
        assert topics["/reference/attitude"].count == topics["/fix"].count == 1
        for name in topics:
            qos = topics[name].qos[0]
            assert qos.reliability.name == "RELIABLE"
            want = "TRANSIENT_LOCAL" if name in ("/reference/attitude", "/fix") else "VOLATILE"
            assert qos.durability.name == want, name
        imu, joint, ref, fix = [], [], None, None
        for topic, t_bag, data in bag.messages(list(topics.values())):
            msg = m.deserialize(data, topic.msgtype)
            if topic.msgtype == m.IMU and len(imu) < 10:
                imu.append((t_bag, msg))
            elif topic.msgtype == m.JOINT_STATE and len(joint) < 10:
                joint.append(msg)
            elif topic.msgtype == m.QUATERNION_STAMPED:
                ref = msg
            elif topic.msgtype == m.NAVSATFIX:
                fix = msg
    for k, (t_bag, msg) in enumerate(imu):
        stamp, w, f = m.imu_sample(msg)
        assert stamp == t_bag == int(first.stamp_ns[k])
        assert np.array_equal(w, first.omega_p[k]) and np.array_equal(f, first.f_p[k])
        assert msg.header.frame_id == "imu_link" and msg.orientation_covariance[0] == -1.0
    for k, msg in enumerate(joint):
        assert list(msg.name) == ["turntable"]
        assert msg.position[0] == first.theta[k] and msg.velocity[0] == first.theta_dot[k]
    assert np.array_equal(m.quaternion_xyzw(ref), np.asarray(sim.truth.q_bn_xyzw, dtype=float))
    assert ref.header.frame_id == "enu"
    site = (sim.truth.lat_deg, sim.truth.lon_deg, sim.truth.h_m)
    assert (fix.latitude, fix.longitude, fix.altitude) == site
    sidecar = json.loads(bag_path.with_name(bag_path.name + ".truth.json").read_text())
    assert TRUTH_KEYS <= set(sidecar)
    assert sidecar["eta_arcsec"] == pytest.approx(5.0, abs=1e-9)
    assert sidecar["xi_arcsec"] == pytest.approx(18.0, abs=1e-9)
    assert sidecar["q_bn_xyzw"] == [float(v) for v in sim.truth.q_bn_xyzw]
    assert sidecar["motion"]["active"] is False and sidecar["motion"]["bumps"] == []


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_batches_are_the_messages_in_lists(short_bags, storage):
    """``BagReader.batches`` (replay's read) gives :meth:`messages`' sequence in lists of the size asked."""
    with BagReader(short_bags["bags"][storage]) as bag:
        want = [(t.name, ts, bytes(d)) for t, ts, d in bag.messages(bag.topics())]
    with BagReader(short_bags["bags"][storage]) as bag:
        lists = list(bag.batches(bag.topics(), 37))
    got = [(t.name, ts, bytes(d)) for tops, tss, ds in lists for t, ts, d in zip(tops, tss, ds)]
    assert got == want and len(want) > 1000
    assert [len(x[0]) for x in lists[:-1]] == [37] * (len(lists) - 1) and 0 < len(lists[-1][0]) <= 37


def test_a_moving_base_bag_carries_the_reference_attitude_and_the_motion_summary(tmp_path):
    """The reference written (topic and sidecar) is the base's mean attitude before the bump, not the
    configured centre; the sidecar's `motion` is the simulator's summary."""
    from dov_align_ros.offline.writer import write_simulation

    data = short_sim_dict(duration_s=12.0, rest_s=4.0, move_deg=60.0, move_s=8.0)
    data["motion"] = {"sway": [{"axis": "pitch", "amplitude_deg": 2.0, "period_s": 5.0, "phase_deg": 90.0}],
                      "bumps": [{"time_s": 8.0, "duration_s": 0.5, "rotation_arcsec": [30.0, 0.0, 0.0]}],
                      "lever_arm_m": [0.0, 0.0, 1.0]}
    sim = Simulator(load_sim_config(data))
    write_simulation(sim, tmp_path / "sway", "mcap", progress=False)
    with BagReader(tmp_path / "sway") as bag:
        topics = [t for t in bag.topics() if t.msgtype == m.QUATERNION_STAMPED]
        refs = [m.deserialize(d, t.msgtype) for t, _, d in bag.messages(topics)]
    assert len(refs) == 1
    q = m.quaternion_xyzw(refs[0])
    assert np.array_equal(q, np.asarray(sim.truth.q_bn_xyzw, dtype=float))
    np.testing.assert_allclose(sim.truth.C_b_n, sim.reference_C_b_n(0.0, 8.0), atol=1e-15)
    C_c = sim.truth.C_b_n_centre
    off = np.arccos(min(1.0, (np.trace(C_c.T @ sim.truth.C_b_n) - 1) / 2)) / ARCSEC
    assert off > 10.0  # the mean of a 2 deg cosine sway over 8 s is not the centre
    sidecar = json.loads((tmp_path / "sway.truth.json").read_text())
    assert sidecar["q_bn_xyzw"] == [float(v) for v in sim.truth.q_bn_xyzw]
    assert sidecar["motion"] == json.loads(json.dumps(sim.motion_summary()))
    assert sidecar["motion"]["bumps"][0]["size_arcsec"] == pytest.approx(30.0)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_replay_equals_the_pipeline_fed_directly(short_bags, storage):
    cfg = AlignmentConfig().replace(**SHORT_ALIGN)
    want, _ = direct_result(short_sim_dict(), cfg)
    assert want.phase == "done" and want.dov, "the short run must give a DOV to compare"
    out_json = short_bags["tmp"] / f"replay_{storage}.json"
    proc = run_cli("replay", short_bags["bags"][storage], "--params-file", short_bags["params"],
                   "--json", out_json)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(out_json.read_text())
    ref = json.loads(json.dumps(to_jsonable(want.to_json_dict())))
    for key in ("dov", "misalignment_arcsec", "attitude", "estimators"):
        assert got[key] == ref[key], key
    assert got["samples"]["used"] == want.stats.used and got["samples"]["rejected"] == 0
    assert got["site"]["source"].startswith("fix")
    # the same in-process, on the result object itself
    res = replay_bag(short_bags["bags"][storage], ReplayOptions(config=cfg)).result
    assert np.array_equal(res.q_bn_xyzw, want.q_bn_xyzw)
    assert np.array_equal(res.misalignment_rad, want.misalignment_rad)
    assert res.dov.keys() == want.dov.keys()
    for name in want.dov:
        assert res.dov[name] == want.dov[name], name
    # and the summary shows what the JSON says
    assert f"{got['dov']['eta_arcsec']:.3f}" in proc.stdout


def test_simulate_refuses_an_existing_output(short_bags):
    out = short_bags["bags"]["sqlite3"]
    before = sorted(p.name for p in out.iterdir())
    proc = run_cli("simulate", "--config", short_bags["config"], "--out", out)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dov-align: error:") and "exists" in lines[0]
    assert sorted(p.name for p in out.iterdir()) == before


def test_simulate_bad_config_is_one_line(tmp_path):
    bad = short_sim_dict()
    bad["time"]["rate_hz"] = -5.0
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml.safe_dump(bad))
    proc = run_cli("simulate", "--config", cfg, "--out", tmp_path / "out")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "rate_hz" in lines[0]
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.truth.json").exists()


@pytest.mark.slow
def test_full_table1_run_lands_on_the_truth(tmp_path):
    """Paper Table 1 (6 min, continuous rotation): DOV within 1 arcsec of the truth (5", 18")."""
    out = tmp_path / "table1"
    table1 = ROOT / "config" / "sim_table1.yaml"
    proc = run_cli("simulate", "--config", table1, "--out", out, "--storage", "mcap")
    assert proc.returncode == 0, proc.stderr
    out_json = tmp_path / "table1.json"
    proc = run_cli("replay", out, "--params-file", ROOT / "config" / "alignment.yaml", "--json", out_json)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(out_json.read_text())
    truth = json.loads((tmp_path / "table1.truth.json").read_text())
    assert got["attitude"]["quaternion_xyzw"] is not None
    for name, est in got["estimators"].items():
        assert abs(est["eta_arcsec"] - truth["eta_arcsec"]) < 1.0, name
        assert abs(est["xi_arcsec"] - truth["xi_arcsec"]) < 1.0, name
    assert abs(got["dov"]["eta_arcsec"] - truth["eta_arcsec"]) < 1.0
    assert abs(got["dov"]["xi_arcsec"] - truth["xi_arcsec"]) < 1.0
    assert got["samples"]["used"] == 36000
    assert got["dov_error_arcsec"]  # the sidecar was found and compared
