"""A sqlite3 bag folder opened with ``BagReader(path, qos=False)`` (the replay's read) is read without
rosbags: the replay imports neither rosbags nor ruamel.yaml (nor numpy.ma, which np.unique and np.median
pull in on their first call: 25 ms of a start), and gives the document it gives through
rosbags; the reader shows the same version, storage, warnings, topics, counts, time range, messages,
batches and errors as through rosbags (``qos=True``), for several storage files, renumbered or missing
topics, QoS that differ between metadata and database, damaged databases and metadata; what it does not
take (unusual YAML, compression, another serialization format) is read through rosbags."""

from __future__ import annotations

import functools
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from dov_align_ros.core.config import AlignmentConfig
from dov_align_ros.core.errors import BagError
from dov_align_ros.offline import reader as rd
from dov_align_ros.offline.reader import BagReader
from dov_align_ros.offline.writer import write_simulation
from imu_sim_ros.config import load_sim_config
from imu_sim_ros.simulator import Simulator
from support import ROOT
from test_reader_sqlite3 import _split, _write

SHORT = {"coarse_s": 20.0, "fine_s": 20.0, "reuse_s": 10.0}
HEAVY = ("rosbags", "ruamel", "lz4", "zstandard", "backports.zstd", "compression.zstd", "numpy.ma")

CHILD = """
import json, sys
from dov_align_ros.core.config import AlignmentConfig
from dov_align_ros.offline.replay import ReplayOptions, replay_bag
from dov_align_ros.offline.report import json_document
out = replay_bag(sys.argv[1], ReplayOptions(config=AlignmentConfig().replace(**json.loads(sys.argv[2])),
                                            progress=False))
names = json.loads(sys.argv[3])
heavy = sorted(m for m in sys.modules if any(m == x or m.startswith(x + ".") for x in names))
print(json.dumps({"doc": json_document(out, None), "warnings": out.warnings, "heavy": heavy}))
"""


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory):
    data = yaml.safe_load((ROOT / "config" / "sim_table1.yaml").read_text())
    data["time"]["duration_s"] = 40.0
    data["turntable"]["sequence"] = [{"rest_s": 10.0}, {"move_deg": 300.0, "duration_s": 30.0}]
    path = tmp_path_factory.mktemp("norosbags") / "bag"
    write_simulation(Simulator(load_sim_config(data)), path, "sqlite3", progress=False)
    return path


def test_replay_of_a_sqlite3_folder_imports_no_rosbags(sim_bag, monkeypatch):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-c", CHILD, str(sim_bag), json.dumps(SHORT), json.dumps(HEAVY)],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    child = json.loads(proc.stdout)
    assert child["heavy"] == []
    # the same document through rosbags (the folder not opened without it)
    from dov_align_ros.offline.replay import ReplayOptions, replay_bag
    from dov_align_ros.offline.report import json_document

    def refuse(*_args):
        raise ValueError("read through rosbags")

    monkeypatch.setattr(rd, "_open_folder", refuse)
    out = replay_bag(sim_bag, ReplayOptions(config=AlignmentConfig().replace(**SHORT), progress=False))
    assert json.loads(json.dumps(json_document(out, None))) == child["doc"]
    assert out.warnings == child["warnings"]
    assert child["doc"]["samples"]["used"] > 0


BLAS_CHILD = """
import json, os, sys
from dov_align_ros.offline.cli import main
status = main(["replay", sys.argv[1], "--json", sys.argv[2], "--quiet"])
print(json.dumps({"status": status, "var": os.environ.get("OPENBLAS_NUM_THREADS"),
                  "threads": len(os.listdir("/proc/self/task"))}))
"""


@pytest.mark.parametrize("preset", [None, "2"])
def test_replay_runs_one_blas_thread_unless_told(sim_bag, tmp_path, preset):
    """``dov-align replay`` starts numpy with one OpenBLAS thread (no worker threads spinning beside it),
    unless the caller's environment says otherwise."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]))
    env.pop("OPENBLAS_NUM_THREADS", None)
    if preset is not None:
        env["OPENBLAS_NUM_THREADS"] = preset
    proc = subprocess.run([sys.executable, "-c", BLAS_CHILD, str(sim_bag), str(tmp_path / "r.json")],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    child = json.loads(proc.stdout)
    assert child["status"] in (0, 3) and (tmp_path / "r.json").exists()
    assert child["var"] == (preset or "1")
    if preset is None:
        assert child["threads"] == 1
    elif (os.cpu_count() or 1) >= 2:
        assert child["threads"] == 2  # (the variable is what decides)


# ------------------------------------------------------------------------------------------------
def _view(path: Path, qos: bool, size: int | None) -> tuple[object, ...]:
    """Everything the reader shows of the bag, and the BagError's message (or None) where it stopped."""
    got: list[object] = []
    try:
        with BagReader(path, qos=qos) as bag:
            got += [bag.version, bag.storage_id, list(bag.warnings), bag.message_count, bag.start_ns,
                    bag.duration_s]
            topics = bag.topics()
            got.append([(t.name, t.msgtype, t.count) for t in topics])
            got.append(bag._folder is not None)
            if size is None:
                got.extend((t.name, stamp, data) for t, stamp, data in bag.messages(topics[::-1]))
            else:
                for tops, stamps, datas in bag.batches(topics, size):
                    got.append(([t.name for t in tops], stamps, datas))
    except BagError as exc:
        return tuple(got), str(exc)
    except Exception as exc:  # noqa: BLE001 (what the plain reader lets through: the same)
        return tuple(got), f"{type(exc).__name__}: {exc}"
    return tuple(got), None


def _same(path: Path, fast: bool | None = True) -> str | None:
    """The reader shows the same with and without QoS (``fast``: opened without rosbags, or through it;
    None: either); the error, if any."""
    for size in (None, 7):
        new, old = _view(path, False, size), _view(path, True, size)
        if old[0][7:8]:
            assert old[0][7] is False  # qos=True: always through rosbags
        assert new[0][:7] + new[0][8:] == old[0][:7] + old[0][8:] and new[1] == old[1], (new[1], old[1])
        if fast is not None and len(new[0]) > 7:
            assert new[0][7] is fast
    return new[1]


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("norosbags_rows")
    one = _write(tmp / "one")
    split = _split(one, tmp / "split", (0.3, 0.71))
    renum = _split(one, tmp / "renum", (0.5,))
    import sqlite3

    with sqlite3.connect(sorted(renum.glob("*.db3"))[1]) as con:
        con.execute("UPDATE topics SET id = id + 10")
        con.execute("UPDATE messages SET topic_id = topic_id + 10")
    drop = _split(one, tmp / "drop", (0.5,))
    with sqlite3.connect(sorted(drop.glob("*.db3"))[1]) as con:
        con.execute("DELETE FROM topics WHERE id = 2")
    return {"one": one, "split": split, "renum": renum, "drop": drop}


@pytest.mark.parametrize("name", ["one", "split", "renum", "drop"])
def test_reader_shows_what_rosbags_shows(bags, name):
    error = _same(bags[name])
    assert (error is None) == (name != "drop")


def _edit_meta(bag: Path, edit) -> None:
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    edit(meta["rosbag2_bagfile_information"])
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))


def _topic(info: dict, k: int = 0) -> dict:
    return info["topics_with_message_count"][k]["topic_metadata"]


META_EDITS = {  # name: (edit of the bag information, opened without rosbags)
    "qos_differs": (lambda i: _topic(i).update(offered_qos_profiles=[
        dict(_topic(i)["offered_qos_profiles"][0], depth=11)]), True),
    "qos_as_v8_string": (lambda i: _topic(i).update(offered_qos_profiles=yaml.safe_dump(
        _topic(i)["offered_qos_profiles"])), True),
    "qos_enums_as_ints": (lambda i: _topic(i).update(offered_qos_profiles=[
        dict(_topic(i)["offered_qos_profiles"][0], history=1, reliability=1, durability=2,
             liveliness=1)]), True),
    "qos_unknown_name": (lambda i: _topic(i).update(offered_qos_profiles=[
        dict(_topic(i)["offered_qos_profiles"][0], history="sometimes")]), True),
    "qos_no_depth": (lambda i: _topic(i)["offered_qos_profiles"][0].pop("depth"), False),
    "qos_empty": (lambda i: _topic(i).update(offered_qos_profiles=""), True),
    "digest_differs": (lambda i: _topic(i).update(type_description_hash="RIHS01_00"), True),
    "no_digest": (lambda i: _topic(i).pop("type_description_hash"), True),
    "count_differs": (lambda i: i["topics_with_message_count"][0].update(message_count=5), True),
    "no_messages": (lambda i: i.update(message_count=0), True),
    "version_10": (lambda i: i.update(version=10), False),
    "version_5": (lambda i: i.update(version=5), True),
    "missing_file": (lambda i: i["relative_file_paths"].append("gone.db3"), False),
    "storage_mcap": (lambda i: i.update(storage_identifier="mcap"), False),
    "compressed_file": (lambda i: i.update(compression_mode="FILE", compression_format="zstd"), False),
    "compression_none": (lambda i: i.update(compression_mode="NONE"), True),
    "not_cdr": (lambda i: _topic(i).update(serialization_format="json"), False),
    "count_as_text": (lambda i: i.update(message_count="many"), False),
    "files_not_a_list": (lambda i: i.update(files=3), False),
    **{f"no_{key}": (functools.partial(lambda key, i: i.pop(key), key), False)
       for key in ("relative_file_paths", "storage_identifier", "duration", "starting_time", "message_count",
                   "topics_with_message_count")},
    **{f"no_topic_{key}": (functools.partial(lambda key, i: _topic(i, 1).pop(key), key), False)
       for key in ("name", "type", "serialization_format")},
    "no_files": (lambda i: i.pop("files"), True),
}


@pytest.mark.parametrize("edit", sorted(META_EDITS))
def test_metadata_edits_read_the_same(bags, tmp_path, edit):
    bag = shutil.copytree(bags["split"], tmp_path / "bag")
    change, fast = META_EDITS[edit]
    _edit_meta(bag, change)
    error = _same(bag, fast)
    if edit in ("qos_differs", "digest_differs", "count_differs"):
        assert error is not None and "truncated or inconsistent" in error


YAML_TEXT_EDITS = {  # the metadata's text edited: what rosbags' YAML loader reads otherwise goes through it
    "yes_for_false": ("avoid_ros_namespace_conventions: false", "avoid_ros_namespace_conventions: no"),
    "octal_depth": ("depth: 10", "depth: 010"),
    "underscored_count": ("message_count: 1", "message_count: 1_0"),
    "duplicate_key": ("  version:", "  version: 9\n  version:"),
    "directive": ("rosbag2_bagfile_information:", "%YAML 1.1\n---\nrosbag2_bagfile_information:"),
}


@pytest.mark.parametrize("edit", sorted(YAML_TEXT_EDITS))
def test_unusual_yaml_is_read_through_rosbags(bags, tmp_path, edit):
    bag = shutil.copytree(bags["one"], tmp_path / "bag")
    meta = bag / "metadata.yaml"
    old, new = YAML_TEXT_EDITS[edit]
    assert old in meta.read_text()
    meta.write_text(meta.read_text().replace(old, new, 1))
    _same(bag, None)
    ok, _ = rd._ordinary_yaml(meta.read_text())
    assert not ok


@pytest.mark.parametrize("damage", ["truncate_half", "empty", "garble_head", "garble_0.5", "not_sqlite",
                                    "no_topics_table", "qos_row_differs", "qos_row_garbled", "schema_text"])
def test_damaged_storage_files_give_the_same_errors(bags, tmp_path, damage):
    import sqlite3

    bag = shutil.copytree(bags["split"], tmp_path / "bag")
    f = sorted(bag.glob("*.db3"))[1]
    size = f.stat().st_size
    if damage == "truncate_half":
        os.truncate(f, size // 2)
    elif damage == "empty":
        os.truncate(f, 0)
    elif damage == "not_sqlite":
        f.write_bytes(b"not a database at all" * 100)
    elif damage.startswith("garble"):
        at = 0 if damage == "garble_head" else int(size * 0.5) // 4096 * 4096
        with f.open("r+b") as fh:
            fh.seek(at)
            fh.write(b"\xff" * 256)
    else:
        with sqlite3.connect(f) as con:
            if damage == "no_topics_table":
                con.execute("DROP TABLE topics")
            elif damage == "schema_text":
                con.execute("DROP TABLE schema")
                con.execute("CREATE TABLE schema(schema_version TEXT, ros_distro TEXT)")
                con.execute("INSERT INTO schema VALUES ('four', 'rosbags')")
            else:
                qos = "- depth: [" if damage == "qos_row_garbled" else \
                    con.execute("SELECT offered_qos_profiles FROM topics WHERE id = 1").fetchone()[0].replace(
                        "depth: 10", "depth: 12")
                con.execute("UPDATE topics SET offered_qos_profiles = ? WHERE id = 1", (qos,))
    error = _same(bag, None)
    assert error is not None


def test_qos_enums_are_rosbags_enums():
    from rosbags import interfaces as ri

    for key, enum in (("history", ri.QosHistory), ("reliability", ri.QosReliability),
                      ("durability", ri.QosDurability), ("liveliness", ri.QosLiveliness)):
        assert rd._QOS_ENUMS[key] == {m.name: m.value for m in enum}


def test_qos_keys_compare_as_rosbags_profiles():
    from rosbags.rosbag2.metadata import parse_qos

    base = {"avoid_ros_namespace_conventions": False, "deadline": {"nsec": 0, "sec": 0}, "depth": 10,
            "durability": "volatile", "history": "keep_last", "lifespan": {"nsec": 0, "sec": 0},
            "liveliness": "automatic", "liveliness_lease_duration": {"nsec": 0, "sec": 0},
            "reliability": "reliable"}
    variants = [[], "", [base], yaml.safe_dump([base]), [dict(base, history=1)], [dict(base, history=True)],
                [dict(base, history="KEEP_LAST")], [dict(base, history=7)], [dict(base, history="other")],
                [dict(base, durability=2)], [dict(base, durability=1)],
                [dict(base, reliability="best_effort")],
                [{k: v for k, v in base.items() if k != "history"}], [dict(base, history=3)],
                [dict(base, depth=11)], [dict(base, avoid_ros_namespace_conventions=True)], [base, base],
                [dict(base, deadline={"sec": 1, "nsec": 0})], [dict(base, liveliness="manual_by_topic")]]
    keys = [rd._qos_key(v) for v in variants]
    parsed = [parse_qos(v) for v in variants]
    for a in range(len(variants)):
        for b in range(len(variants)):
            assert (keys[a] == keys[b]) == (parsed[a] == parsed[b]), (variants[a], variants[b])
    for bad in ([{k: v for k, v in base.items() if k != "depth"}], [dict(base, history=None)], "- [",
                [dict(base, deadline=[0, 0])]):
        with pytest.raises(Exception):  # noqa: B017 (whatever rosbags would do, the bag goes through it)
            rd._qos_key(bad)


def test_ordinary_yaml_reads_as_rosbags_yaml(bags):
    from ruamel.yaml import YAML

    texts = [(bags["one"] / "metadata.yaml").read_text(), (bags["split"] / "metadata.yaml").read_text(),
             "a: [1, -2, 'x', 0, true, null, ~, False]\nb: '1.5'\n",
             "a: /x/y\nb: sensor_msgs/msg/Imu\nc: RIHS01_00\nd:\n"]
    for text in texts:
        ok, data = rd._ordinary_yaml(text)
        assert ok and data == YAML(typ="safe").load(text)
    for text in ("a: yes", "a: 010", "a: 1_000", "a: 0o7", "a: 1e5", "a: 1.5", "a: 1\na: 2",
                 "%YAML 1.2\n---\na: 1", "a: !!str 1", "? [1]\n: 2", "a: 2001-12-14", "a: on", "<<: {a: 1}"):
        assert rd._ordinary_yaml(text) == (False, None), text
