"""The sqlite3 rows :class:`BagReader` fetches straight from the databases (``_sqlite3_queries``) are the rows
rosbags' reader yields: the same topics, bag times and bytes in the same order (ties of equal bag times,
bag time going back, a folder of several .db3 files, topic ids that differ between files, a topic missing
from one file's table), the same batches, and for a damaged database the same error after the same rows.
``BagReader._direct = False`` reads through rosbags as before."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import pytest
import yaml
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from dov_align_ros.core.errors import BagError
from dov_align_ros.offline import messages as m
from dov_align_ros.offline.reader import BagReader, _connections, _same_rows_sql
from dov_align_ros.offline.writer import LATCHED, RELIABLE, BagWriter
from support import damage_storage

TOPICS = (("/imu/data_raw", m.IMU, RELIABLE), ("/turntable/joint_states", m.JOINT_STATE, RELIABLE),
          ("/fix", m.NAVSATFIX, LATCHED))
N = 1200


def _rows() -> list[tuple[str, int, bytes]]:
    """IMU and joint messages two by two at the same bag time, every 7th further back in time (ties)."""
    out = [("/fix", 10**9, b"fix")]
    for k in range(N):
        t = 10**9 + (k // 2) * 5_000_000 - (k % 7 == 0) * 37_000_000
        out.append((TOPICS[k % 2][0], t, k.to_bytes(4, "little") * (1 + k % 5)))
        if k % 3 == 0:
            out.append((TOPICS[(k + 1) % 2][0], t, b"tie%d" % k))
    return out


def _write(path: Path) -> Path:
    with BagWriter(path, "sqlite3") as w:
        for topic, typ, qos in TOPICS:
            w.add_topic(topic, typ, qos)
        for topic, t, data in _rows():
            w.write_raw(topic, t, data)
    return path


def _split(src: Path, dst: Path, fractions: tuple[float, ...]) -> Path:
    """The bag as several .db3 files, its rows divided among them by id (each with every topic)."""
    shutil.copytree(src, dst)
    db = next(dst.glob("*.db3"))
    with sqlite3.connect(db) as con:
        n = con.execute("SELECT max(id) FROM messages").fetchone()[0]
    cuts = [0, *(int(n * f) for f in fractions), n]
    names = []
    for k in range(len(cuts) - 1):
        part = dst / f"{dst.name}_{k}.db3"
        shutil.copy(db, part)
        con = sqlite3.connect(part)
        con.execute("DELETE FROM messages WHERE id <= ? OR id > ?", (cuts[k], cuts[k + 1]))
        con.commit()
        con.execute("VACUUM")
        con.close()
        names.append(part.name)
    db.unlink()
    meta = yaml.safe_load((dst / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    info["relative_file_paths"] = names
    info["files"] = [{"path": x, "starting_time": info["starting_time"], "duration": info["duration"],
                      "message_count": 0} for x in names]
    (dst / "metadata.yaml").write_text(yaml.safe_dump(meta))
    return dst


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sqlite3_rows")
    one = _write(tmp / "one")
    split = _split(one, tmp / "split", (0.3, 0.71))
    renum = _split(one, tmp / "renum", (0.5,))  # the second file's topic ids others than the first's
    with sqlite3.connect(sorted(renum.glob("*.db3"))[1]) as con:
        con.execute("UPDATE topics SET id = id + 10")
        con.execute("UPDATE messages SET topic_id = topic_id + 10")
    drop = _split(one, tmp / "drop", (0.5,))  # a topic missing from a file's table: its rows are not read
    with sqlite3.connect(sorted(drop.glob("*.db3"))[1]) as con:
        con.execute("DELETE FROM topics WHERE id = 2")
    noindex = shutil.copytree(one, tmp / "noindex")  # no timestamp index: SQLite sorts (rosbags' statement)
    with sqlite3.connect(next(noindex.glob("*.db3"))) as con:
        con.execute("DROP INDEX timestamp_idx")
    return {"one": one, "file": next(one.glob("*.db3")), "split": split, "renum": renum, "drop": drop,
            "noindex": noindex}


def _read(path: Path, direct: bool, size: int | None, names: tuple[str, ...] | None = None):
    """Every batch (``size``) or message (None) read, and the BagError's message (or None) at the end."""
    got: list[object] = []
    try:
        with BagReader(path) as bag:
            bag._direct = direct
            topics = [t for t in bag.topics() if names is None or t.name in names]
            by_key, conns = _connections(topics)
            assert (bag._sqlite3_queries(conns, by_key) is not None) == direct
            if size is None:
                got.extend((t.name, stamp, data) for t, stamp, data in bag.messages(topics[::-1]))
            else:
                for tops, stamps, datas in bag.batches(topics, size):
                    assert all(type(s) is int for s in stamps)
                    assert all(t in topics for t in tops)
                    got.append(([t.name for t in tops], stamps, datas))
    except BagError as exc:
        return got, str(exc)
    return got, None


@pytest.mark.parametrize("bag", ["one", "file", "split", "renum", "drop", "noindex"])
@pytest.mark.parametrize("names", [None, ("/imu/data_raw",), ("/turntable/joint_states", "/fix")])
def test_rows_are_rosbags_rows(bags, bag, names):
    for size in (1, 7, 500, 10**6, None):
        direct, plain = _read(bags[bag], True, size, names), _read(bags[bag], False, size, names)
        assert direct == plain, (size, direct[1], plain[1])
    if bag == "drop" and names != ("/imu/data_raw",):
        assert "truncated or inconsistent" in (direct[1] or "")
    else:
        assert direct[1] is None
        assert sum(len(x[1]) for x in _read(bags[bag], True, 500, names)[0]) == \
            sum(1 for r in _rows() if names is None or r[0] in names)


@pytest.mark.parametrize("bag", ["one", "split", "noindex"])
def test_the_join_is_left_out_only_where_the_index_gives_the_order(bags, bag):
    with BagReader(bags[bag]) as reader:
        by_key, conns = _connections(reader.topics())
        queries = reader._sqlite3_queries(conns, by_key)
        assert queries
        for query in queries:
            used = _same_rows_sql(query.dbconn, query.sql, query.args)
            assert ("JOIN" in used) == (bag == "noindex"), used
            assert used == query.sql or list(query.dbconn.execute(used, query.args)) == \
                list(query.dbconn.execute(query.sql, query.args))


def test_the_order_has_ties_and_steps_back(bags):
    rows, _ = _read(bags["split"], True, None)
    stamps = [r[1] for r in rows]
    assert len(set(stamps)) < len(stamps) and stamps != sorted(stamps)  # files one after the other


@pytest.mark.parametrize("damage", ["truncate_half", "truncate_tail", "empty", "garble_head", "garble_0.3",
                                    "garble_0.6", "garble_0.95"])
@pytest.mark.parametrize("which", [0, 1])
def test_damaged_database_same_error_after_the_same_rows(bags, tmp_path, damage, which):
    bag = shutil.copytree(bags["split"], tmp_path / "bag")
    f = sorted(bag.glob("*.db3"))[which]
    damage_storage(f, damage)
    for size_ in (100, None):
        direct, plain = _read(bag, True, size_), _read(bag, False, size_)
        assert direct == plain
        assert direct[1] is not None and direct[1].startswith(("cannot read bag", "bag "))


def test_mcap_and_message_compression_read_through_rosbags(tmp_path):
    path = tmp_path / "mcap"
    with BagWriter(path, "mcap") as w:
        w.add_topic("/fix", m.NAVSATFIX, LATCHED)
        w.write_raw("/fix", 1, b"x")
    zpath = tmp_path / "zstd"
    writer = Writer(zpath, version=9, storage_plugin=StoragePlugin.SQLITE3)
    writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    with writer:
        conn = writer.add_connection("/fix", m.NAVSATFIX, typestore=m.TYPESTORE)
        for k in range(5):
            writer.write(conn, 10 + k // 2, b"x%d" % k)
    for p in (path, zpath):
        with BagReader(p) as bag:
            topics = bag.topics()
            by_key, conns = _connections(topics)
            assert bag._sqlite3_queries(conns, by_key) is None
    assert _read(zpath, False, 2) == ([(["/fix"] * 2, [10, 10], [b"x0", b"x1"]),
                                       (["/fix"] * 2, [11, 11], [b"x2", b"x3"]), (["/fix"], [12], [b"x4"])],
                                      None)
