"""``dov-align replay`` behaviour: where the site comes from, static alignment without a turntable,
no reference attitude, NaN samples, joint choice, the JSON document (spec keys, atomic), the summary."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from dov_align_ros.core.config import AlignmentConfig
from dov_align_ros.core.errors import UsageError
from dov_align_ros.offline.replay import ReplayOptions, load_params_file, replay_bag
from dov_align_ros.offline.writer import write_simulation
from imu_sim_ros.config import load_sim_config
from imu_sim_ros.simulator import Simulator
from support import ROOT, run_cli
from synth import RecorderLayout, array_blocks, write_recorder_bag

SHORT = {"coarse_s": 20.0, "fine_s": 20.0, "reuse_s": 10.0}
CFG = AlignmentConfig().replace(**SHORT)
SPEC_KEYS = {
    "dov": {"eta_arcsec", "xi_arcsec", "eta_sigma_arcsec", "xi_sigma_arcsec"},
    "misalignment_arcsec": {"east", "north", "up"},
    "attitude": {"quaternion_xyzw", "pitch_deg", "roll_deg", "heading_deg"},
    "samples": {"used", "rejected", "gaps"},
}


def sim_dict(static: bool = False) -> dict:
    data = yaml.safe_load((ROOT / "config" / "sim_table1.yaml").read_text())
    data["time"]["duration_s"] = 40.0
    data["turntable"]["sequence"] = [{"rest_s": 40.0}] if static else [
        {"rest_s": 10.0}, {"move_deg": 300.0, "duration_s": 30.0}]
    return data


def params_file(tmp: Path, **extra) -> Path:
    p = tmp / f"params_{len(list(tmp.glob('params_*')))}.yaml"
    p.write_text(yaml.safe_dump({"/**": {"ros__parameters": dict(SHORT, **extra)}}))
    return p


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cli_replay")
    write_simulation(Simulator(load_sim_config(sim_dict())), tmp / "bag", "mcap", progress=False)
    return tmp / "bag"


def test_json_has_the_spec_keys_and_is_replaced_atomically(bag, tmp_path):
    js = tmp_path / "out.json"
    js.write_text("old content")
    proc = run_cli("replay", bag, "--params-file", params_file(tmp_path), "--json", js)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(js.read_text())
    for key, sub in SPEC_KEYS.items():
        assert sub <= set(doc[key]), key
    assert len(doc["attitude"]["quaternion_xyzw"]) == 4
    assert doc["samples"]["imu_messages"] == 4000 and doc["samples"]["rejected_by_reason"] == {}
    assert doc["samples"]["lost"] == 0 and doc["samples"]["uncovered"] == 0
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []
    # the human summary: degrees, arcseconds, deg/h, ug, counts
    for text in ("pitch", "deg", "\"", "deg/h", "ug", "used 3000", "lsq", "kalman", "truth"):
        assert text in proc.stdout, text


@pytest.mark.slow
def test_site_precedence(bag, tmp_path):
    out = replay_bag(bag, ReplayOptions(config=CFG))
    assert out.site_source.startswith("fix") and out.site[0] == pytest.approx(34.03)
    p = params_file(tmp_path, latitude_deg=34.5, longitude_deg=108.0, height_m=12.0)
    out = replay_bag(bag, ReplayOptions(params_file=p))
    assert out.site_source == "parameters" and out.site == (34.5, 108.0, 12.0)
    out = replay_bag(bag, ReplayOptions(params_file=p, latitude=33.0, longitude=100.0, height=5.0))
    assert out.site_source == "command line" and out.site == (33.0, 100.0, 5.0)
    assert out.config.latitude_deg == 33.0
    out = replay_bag(bag, ReplayOptions(config=CFG, height=250.0))  # a height alone: the fix's lat/lon
    assert out.site == (pytest.approx(34.03), pytest.approx(108.76444444444444), 250.0)
    assert out.site_source.startswith("fix") and "height" in out.site_source
    # another latitude changes the answer: the site really reaches the pipeline
    a = replay_bag(bag, ReplayOptions(config=CFG)).result
    b = replay_bag(bag, ReplayOptions(config=CFG, latitude=30.0, longitude=108.76444444444444)).result
    assert a.dov["lsq"] != b.dov["lsq"] or a.heading_deg != b.heading_deg


def test_params_file_layouts(tmp_path):
    node = tmp_path / "node.yaml"
    node.write_text(yaml.safe_dump({
        "imu_sim_node": {"ros__parameters": {"rate_hz": 100.0}},
        "/robot1/alignment_node": {"ros__parameters": {"coarse_s": 200.0, "turntable_joint": "table",
                                                       "publish_rate_hz": 5.0}}}))
    pf = load_params_file(node)
    assert pf.alignment == {"coarse_s": 200.0}
    assert pf.node == {"turntable_joint": "table"}
    # the node's own parameters mean nothing offline and pass silently; anything else is refused, named
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"coarse_sec": 20.0, "frobnicate": 1}}}))
    with pytest.raises(UsageError, match="unknown parameters 'coarse_sec' \\(did you mean 'coarse_s'\\?\\), "
                                         "'frobnicate'"):
        load_params_file(bad)
    pf = load_params_file(ROOT / "config" / "alignment.yaml")
    cfg, default = AlignmentConfig.from_params(pf.alignment), AlignmentConfig()
    no_site = {"latitude_deg": 0.0, "longitude_deg": 0.0}
    assert cfg.replace(**no_site) == default.replace(**no_site)
    assert math.isnan(pf.alignment["latitude_deg"])


def test_static_alignment_without_turntable_topic(tmp_path):
    sim = Simulator(load_sim_config(sim_dict(static=True)))
    write_recorder_bag(sim.blocks(), tmp_path / "static", sim.truth, "sqlite3",
                       RecorderLayout(with_turntable=False, extra_topics=False))
    js = tmp_path / "static.json"
    proc = run_cli("replay", tmp_path / "static", "--params-file", params_file(tmp_path), "--json", js)
    assert proc.returncode == 0, proc.stderr
    assert "static alignment" in proc.stderr
    doc = json.loads(js.read_text())
    assert doc["topics"]["turntable"] is None and doc["phase"] == "done"
    assert doc["attitude"]["pitch_deg"] == pytest.approx(10.0, abs=0.05)


def test_no_reference_means_no_dov(tmp_path):
    sim = Simulator(load_sim_config(sim_dict()))
    write_recorder_bag(sim.blocks(), tmp_path / "noref", sim.truth, "mcap",
                       RecorderLayout(with_reference=False, extra_topics=False))
    js = tmp_path / "noref.json"
    proc = run_cli("replay", tmp_path / "noref", "--params-file", params_file(tmp_path), "--json", js)
    assert proc.returncode == 0, proc.stderr
    assert "no reference attitude" in proc.stderr
    doc = json.loads(js.read_text())
    assert doc["misalignment_arcsec"] is None and doc["dov"]["eta_arcsec"] is None
    assert doc["attitude"]["quaternion_xyzw"] is not None


def test_nan_samples_are_warned_and_counted(tmp_path):
    sim = Simulator(load_sim_config(sim_dict()))
    b = sim.all_samples()
    w, f = b.omega_p.copy(), b.f_p.copy()
    bad = [1500, 1501, 2750]
    w[bad[0], 1] = np.nan
    f[bad[1], 2] = np.nan
    w[bad[2], 0] = np.inf
    write_recorder_bag(array_blocks(b.stamp_ns, w, f, b.theta, b.theta_dot), tmp_path / "nan", sim.truth,
                       "sqlite3", RecorderLayout(turntable_every=1, extra_topics=False))
    js = tmp_path / "nan.json"
    proc = run_cli("replay", tmp_path / "nan", "--params-file", params_file(tmp_path), "--json", js)
    assert proc.returncode == 0, proc.stderr
    assert "3 IMU message(s) or sample(s) rejected (nonfinite 3)" in proc.stderr
    doc = json.loads(js.read_text())
    assert doc["samples"]["rejected_by_reason"] == {"nonfinite": 3}
    assert doc["samples"]["rejected"] == 3
    assert doc["dov"]["eta_arcsec"] is not None and math.isfinite(doc["dov"]["eta_arcsec"])


@pytest.mark.slow
def test_joint_choice(tmp_path):
    sim = Simulator(load_sim_config(sim_dict()))
    write_recorder_bag(sim.blocks(), tmp_path / "joints", sim.truth, "mcap",
                       RecorderLayout(joint_names=("wheel", "yaw_axis"), turntable_joint="yaw_axis",
                                      turntable_every=1, extra_topics=False))
    # no joint 'turntable' among two: no encoder angle while the table turns -> invalid, with the reason
    wrong = replay_bag(tmp_path / "joints", ReplayOptions(config=CFG))
    assert not wrong.result.valid
    assert any("joint 'turntable'" in w for w in wrong.warnings)
    assert any("gyro and encoder disagree" in r for r in wrong.result.invalid_reasons)
    good = replay_bag(tmp_path / "joints", ReplayOptions(config=CFG, turntable_joint="yaw_axis"))
    assert good.turntable_joint == "yaw_axis"
    write_recorder_bag(sim.blocks(), tmp_path / "one", sim.truth, "mcap",
                       RecorderLayout(joint_names=("yaw_axis",), turntable_every=1, extra_topics=False))
    one = replay_bag(tmp_path / "one", ReplayOptions(config=CFG))  # a single joint: used whatever its name
    assert one.result.dov == good.result.dov and "lsq" in good.result.dov


@pytest.mark.slow
def test_rounds_of_pairing_do_not_change_the_result(bag, tmp_path, monkeypatch):
    """Without ``history`` the replay pairs in rounds of ``RELEASE_EVERY_PLAIN`` messages, with it of
    ``RELEASE_EVERY``: the JSON document is the same, byte for byte, and so with rounds of 37 messages."""
    from dov_align_ros.offline import replay as rp
    from dov_align_ros.offline.report import json_document

    assert rp.RELEASE_EVERY < rp.RELEASE_EVERY_PLAIN < 8000  # the bag's messages: several rounds either way
    opts = {"params_file": str(params_file(tmp_path)), "progress": False}
    docs = [json.dumps(json_document(replay_bag(bag, ReplayOptions(history=h, **opts)), None))
            for h in (False, True)]
    monkeypatch.setattr(rp, "RELEASE_EVERY_PLAIN", 37)
    docs.append(json.dumps(json_document(replay_bag(bag, ReplayOptions(**opts)), None)))
    assert docs[0] == docs[1] == docs[2]
    assert json.loads(docs[0])["samples"]["used"] == 3000


def test_the_garbage_collector_is_paused_while_a_bag_is_read_and_restored_after(monkeypatch):
    """replay pauses Python's cyclic collector (its passes cost a tenth of a replay), runs it by hand every
    COLLECT_EVERY rounds, and leaves it as it found it, also when the replay fails."""
    import gc

    from dov_align_ros.offline import replay as rp

    calls = []
    monkeypatch.setattr(rp.gc, "collect", lambda *a: calls.append(a) or 0)
    assert gc.isenabled()
    with rp._collector_paused() as tick:
        assert not gc.isenabled()
        for _ in range(2 * rp.COLLECT_EVERY + 1):
            tick()
    assert gc.isenabled() and len(calls) == 2
    with pytest.raises(RuntimeError), rp._collector_paused():
        raise RuntimeError("a bag that breaks")
    assert gc.isenabled()
    gc.disable()
    try:
        with rp._collector_paused():
            pass
        assert not gc.isenabled()  # was off: stays off
    finally:
        gc.enable()
