"""docs/diagnostics.md is the contract of ``/diagnostics``: the page's key table is the list every status
starts with, in order, followed only by the documented key families, in the node (checked live in
test_node_results.py) and in ``dov-align replay --out-bag`` (here), in every phase."""

from __future__ import annotations

import re

import numpy as np
import pytest
import yaml

from dov_align_ros.core.config import AlignmentConfig
from dov_align_ros.core.status import FIXED_KEYS, KEY_FAMILIES, PHASES, StatusFacts, status_report
from dov_align_ros.core.stream import AlignmentStream
from dov_align_ros.offline import messages as m
from dov_align_ros.offline.reader import BagReader
from dov_align_ros.offline.writer import write_simulation
from support import ROOT, run_cli, short_sim

PAGE = ROOT / "docs" / "diagnostics.md"
SHORT = {"coarse_s": 10.0, "fine_s": 20.0, "reuse_s": 0.0}


def documented_keys() -> tuple[list[str], list[str]]:
    """(fixed keys, key family prefixes) from the tables of the page's ``/diagnostics`` section."""
    text = PAGE.read_text(encoding="utf-8").split("## `/diagnostics`", 1)[1]
    tables = re.findall(r"\| key \| value \|\n\| --- \| --- \|\n((?:\|.*\|\n)+)", text)
    assert len(tables) == 2, "expected the fixed-key and the key-family tables"
    fixed = [re.match(r"\| `([^`]+)` \|", row).group(1) for row in tables[0].splitlines()]
    families = [re.match(r"\| `([^`<]+)<", row).group(1) for row in tables[1].splitlines()]
    return fixed, families


def test_the_page_lists_the_keys_the_code_writes():
    fixed, families = documented_keys()
    assert tuple(fixed) == FIXED_KEYS
    assert tuple(families) == KEY_FAMILIES
    page = PAGE.read_text(encoding="utf-8")
    for phase in PHASES:
        assert f"| `{phase}` |" in page, phase


def _check(kv):
    keys = [k for k, _ in kv]
    assert keys[:len(FIXED_KEYS)] == list(FIXED_KEYS)
    extra = keys[len(FIXED_KEYS):]
    assert all(k.startswith(KEY_FAMILIES) for k in extra), extra
    values = dict(kv)
    for k in ("valid", "final", "attitude valid"):
        assert values[k] in ("true", "false"), (k, values[k])
    assert values["phase"] in PHASES
    assert values["final"] == ("true" if values["phase"] == "done" else "false")
    return values


def test_status_report_in_every_phase():
    sim = short_sim()
    stream = AlignmentStream(AlignmentConfig().replace(**SHORT))
    tr = sim.truth
    seen = {}
    blk = sim.all_samples()
    facts = StatusFacts(site="x", reference="topic", imu_publishers=1, input_mode="test")
    seen["waiting"] = _check(status_report(stream.result(), facts)[2])
    stream.set_site(tr.lat_deg, tr.lon_deg, tr.h_m)
    stream.set_reference(tr.q_bn_xyzw)
    for k, t in enumerate(blk.stamp_ns.tolist()):
        stream.add_joint(t, ["turntable"], [float(blk.theta[k])])
        stream.add_imu(t, blk.omega_p[k].tolist(), blk.f_p[k].tolist(), "imu_link")
        if k % 200 == 0:
            stream.process()
            res = stream.result()
            seen.setdefault(res.phase, _check(status_report(res, facts)[2]))
    res = stream.finish()
    seen["done"] = _check(status_report(res, facts)[2])
    assert set(seen) == set(PHASES)
    assert seen["waiting"]["valid"] == "false" and seen["done"]["valid"] == "true"
    assert seen["done"]["DOV lsq valid"] == "true" and seen["waiting"]["DOV lsq valid"] == "n/a"


def test_out_bag_diagnostics_follow_the_contract(tmp_path):
    write_simulation(short_sim(), tmp_path / "in", "mcap", progress=False)
    params = tmp_path / "p.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": SHORT}}))
    proc = run_cli("replay", tmp_path / "in", "--params-file", params, "--out-bag", tmp_path / "out",
                   "--quiet")
    assert proc.returncode == 0, proc.stderr
    phases = []
    with BagReader(tmp_path / "out") as bag:
        diag = [t for t in bag.topics() if t.name == "/diagnostics"]
        for topic, _, data in bag.messages(diag):
            st = m.deserialize(data, topic.msgtype).status[0]
            assert st.name == st.hardware_id == "/alignment_node"
            values = _check([(kv.key, kv.value) for kv in st.values])
            phases.append(values["phase"])
            assert values["input"] == "bag" and values["imu publishers"] == "n/a"
    assert phases[-1] == "done" and {"coarse", "fine", "done"} <= set(phases)
    assert np.count_nonzero(np.array(phases) == "done") >= 1


@pytest.mark.parametrize("key", ["coarse_sec", "publish_period_s"])
def test_unknown_parameters_file_key_refused_by_replay(tmp_path, key):
    params = tmp_path / "p.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {**SHORT, key: 1.0}}}))
    proc = run_cli("replay", tmp_path / "nothing", "--params-file", params)
    assert proc.returncode == 2 and f"unknown parameter '{key}'" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
