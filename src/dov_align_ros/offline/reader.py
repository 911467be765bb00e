"""Open any rosbag2 (sqlite3 or mcap storage, metadata versions 4 to 9) and find its topics.

A thin layer over :class:`rosbags.rosbag2.Reader` that turns every failure (missing path, missing or
broken metadata, truncated or garbled storage files, messages that do not decode) into one
:class:`~dov_align_ros.core.errors.BagError` with a one-line message, and checks that the number of
messages read agrees with the metadata (a truncated database otherwise just ends early).

Topic discovery (:func:`find_topic`) follows how recorders name topics: absolute names
(``/imu/data_raw``), the same under a namespace (``/robot1/imu/data_raw``), or any name of the right
type when none matches.
"""

from __future__ import annotations

import importlib
import sqlite3
import struct
from collections import Counter
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from itertools import islice
from pathlib import Path
from typing import Any

import apsw
import yaml
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
    Qos,
)
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.rosbag2.metadata import parse_qos
from rosbags.rosbag2.reader import DirectoryReader
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

from ..core.errors import BagError
from ..core.units import NS_PER_S

__all__ = ["READ_ERRORS", "BagReader", "find_topic", "name_matches", "sqlite_truncation", "TopicInfo"]


def _zstd_error() -> type[Exception]:
    """The error class of the zstd module rosbags decompresses mcap chunks with."""
    for name in ("compression.zstd", "backports.zstd"):
        try:
            return importlib.import_module(name).ZstdError
        except (ImportError, AttributeError):
            continue
    return ReaderError


READ_ERRORS: tuple[type[Exception], ...] = (
    ReaderError,  # rosbags' own
    OSError, EOFError, sqlite3.Error, apsw.Error,  # files, sqlite3 storage
    struct.error, RuntimeError, _zstd_error(),  # mcap records, lz4 and zstd chunks
    ArithmeticError, MemoryError,  # garbled lengths and counts
    ValueError, KeyError, IndexError, TypeError, yaml.YAMLError,  # malformed metadata or records
)
"""What reading a damaged bag raises below us: each is reported as a :class:`BagError` (cause kept)."""


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a bag: name, type, message count and the QoS profiles it was recorded with."""

    name: str
    msgtype: str
    count: int
    qos: tuple[Qos, ...] = ()
    connections: tuple[Connection, ...] = field(default=(), repr=False, compare=False)


class _FolderSqlite3(Sqlite3Reader):
    """rosbags' sqlite3 storage of a bag folder, opened without the two scans of the whole messages table
    its ``open`` makes (a count per topic through an automatic index, the time range): a folder's reader
    takes both from ``metadata.yaml`` and uses of its storages only the connections (ids, names, types,
    QoS, digests, message definitions), which are the same. What those scans would have found wrong (a
    damaged database) is found by reading, and then reported as the plain open reports it
    (:meth:`BagReader._read_error`)."""

    def _open(self) -> None:
        assert self.dbconn is not None
        cur = self.dbconn.cursor()
        cur.execute('SELECT count(*) FROM sqlite_master WHERE type="table" '
                    'AND name IN ("messages", "topics")')
        if (x := cur.fetchone()) is None or x[0] != 2:
            raise ReaderError(f"Cannot open database {self.path} or database missing tables.")
        if cur.execute("PRAGMA table_info(schema)").fetchall():
            (schema,) = cur.execute("SELECT schema_version FROM schema").fetchone() or (-1,)
        elif any(x[1] == "offered_qos_profiles" for x in cur.execute("PRAGMA table_info(topics)")):
            schema = 2
        else:
            schema = 1
        msgtypes = [{"name": x[0], "encoding": x[1], "msgdef": x[2], "digest": x[3]} for x in cur.execute(
            "SELECT topic_type, encoding, encoded_message_definition, type_description_hash "
            "FROM message_definitions ORDER BY id")] if schema >= 4 else []
        fmtmap = {"ros2msg": MessageDefinitionFormat.MSG, "ros2idl": MessageDefinitionFormat.IDL}

        def msgdef(name: str) -> MessageDefinition:
            if found := next((x for x in msgtypes if x["name"] == name), None):
                return MessageDefinition(fmtmap[found["encoding"]], found["msgdef"])
            return MessageDefinition(MessageDefinitionFormat.NONE, "")

        cols = "id, name, type, serialization_format" + (", offered_qos_profiles" if schema >= 2 else "") \
            + (", type_description_hash" if schema >= 4 else "")
        connections = []
        for row in cur.execute(f"SELECT {cols} FROM topics ORDER BY id"):  # (the plain open's order)
            cid, topic, msgtype, fmt = row[:4]
            ext = ConnectionExtRosbag2(fmt, parse_qos(row[4]) if schema >= 2 else [])
            digest = row[5] if schema >= 4 else ""
            connections.append(Connection(cid, topic, msgtype, msgdef(msgtype), digest, 0, ext, self))
        self.connections = connections
        self.schema = schema
        self.msgtypes = msgtypes


class _FolderReader(DirectoryReader):
    STORAGE_PLUGINS = {**DirectoryReader.STORAGE_PLUGINS, "sqlite3": _FolderSqlite3}


class _Reader(Reader):
    """:class:`rosbags.rosbag2.Reader`, a bag folder's sqlite3 storages opened by :class:`_FolderSqlite3`."""

    STORAGE_PLUGINS = {**Reader.STORAGE_PLUGINS, "dir": _FolderReader}


@dataclass(frozen=True)
class _Query:
    """One storage file's rows of the topics read, as rosbags' sqlite3 storage selects them."""

    dbconn: apsw.Connection
    sql: str
    args: tuple[int, ...]
    topic_of: dict[int, TopicInfo]  # the topic of each topic id of the file

    def rows(self) -> Iterator[tuple[int, int, bytes]]:
        """(topic id, timestamp, data) rows in the storage's order: the query runs at the first row."""
        yield from self.dbconn.execute(self.sql, self.args)


def _sqlite3_sql(ids: tuple[int, ...]) -> str:
    """The query of :meth:`rosbags.rosbag2.storage_sqlite3.Sqlite3Reader.messages` (no time limits), to
    the character: the same statement with the same bindings steps through rows in the same order (ties
    of ``ORDER BY timestamp`` included) in the same SQLite (apsw's)."""
    return " ".join([
        "SELECT topics.id,messages.timestamp,messages.data",
        "FROM messages JOIN topics ON messages.topic_id=topics.id",
        f'WHERE topics.id IN ({",".join("?" for _ in ids)})',
        "ORDER BY timestamp",
    ])


def _load_yaml(text: str) -> Any:
    """``yaml.safe_load`` through libyaml when PyYAML has it (the same values, about 8x faster); a document
    it refuses is parsed again the plain way, so that the error is the plain one."""
    fast = getattr(yaml, "CSafeLoader", None)
    if fast is not None:
        try:
            return yaml.load(text, Loader=fast)  # noqa: S506 (the safe loader)
        except yaml.YAMLError:
            pass
    return yaml.safe_load(text)


def _describe(exc: BaseException) -> str:
    text = str(exc).strip().rstrip(".") or type(exc).__name__
    return " ".join(text.split())


class BagReader:
    """A rosbag2 opened for reading; use as a context manager.

    ``path`` is the bag folder (with ``metadata.yaml``), or a single ``.db3``/``.mcap`` file (also a
    folder holding one storage file but no ``metadata.yaml``, as a recorder killed hard leaves it).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.version: int | None = None
        self.storage_id: str = ""
        self.warnings: list[str] = []
        self._reader: Reader | None = None
        self._expected: dict[str, int] = {}
        self._direct = True  # sqlite3 rows fetched straight from the databases (False: through rosbags)
        target = self._target()
        self._check_storage_files(target)
        try:
            self._target_path = target
            self._reader = _Reader(target)
            self._reader.open()
        except READ_ERRORS as exc:
            self._reader = None
            raise BagError(f"cannot read bag {self.path}: {_describe(exc)}") from exc
        try:
            for conn in self._reader.connections:
                self._expected[conn.topic] = self._expected.get(conn.topic, 0) + conn.msgcount
        except READ_ERRORS as exc:
            self.close()
            raise BagError(f"cannot read bag {self.path}: {_describe(exc)}") from exc

    # --------------------------------------------------------------------------------------------
    def _target(self) -> Path:
        path = self.path
        if not path.exists():
            raise BagError(f"bag {path} does not exist")
        if path.is_file():
            if path.suffix not in (".db3", ".mcap"):
                if path.name == "metadata.yaml":
                    self.path = path = path.parent
                else:
                    raise BagError(f"{path} is not a rosbag2 (expected a folder, a .db3 or an .mcap file)")
            else:
                self.storage_id = "sqlite3" if path.suffix == ".db3" else "mcap"
                return path
        meta = path / "metadata.yaml"
        if not meta.exists():
            files = sorted(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
            if len(files) == 1:
                self.warnings.append(f"{path} has no metadata.yaml; reading {files[0].name} alone")
                self.storage_id = "sqlite3" if files[0].suffix == ".db3" else "mcap"
                return files[0]
            raise BagError(f"{path} is not a rosbag2: no metadata.yaml")
        try:
            info = _load_yaml(meta.read_text())["rosbag2_bagfile_information"]
            self.version = int(info["version"])
            self.storage_id = str(info.get("storage_identifier", ""))
        except READ_ERRORS as exc:
            raise BagError(f"cannot read bag {path}: broken metadata.yaml ({_describe(exc)})") from exc
        if self.version < 4:
            raise BagError(f"bag {path} has metadata version {self.version}; versions 4 to 9 are supported")
        return path

    def _check_storage_files(self, target: Path) -> None:
        """Cheap checks rosbags does not make: a sqlite3 file shorter than its header says."""
        files = [target] if target.is_file() else sorted(target.glob("*.db3"))
        for path in files:
            if path.suffix != ".db3" or not path.is_file():
                continue
            problem = sqlite_truncation(path)
            if problem:
                raise BagError(f"cannot read bag {self.path}: {path.name} is truncated ({problem})")
            wal = path.with_name(path.name + "-wal")
            if wal.exists() and wal.stat().st_size > 0:
                self.warnings.append(f"{wal.name} beside the bag holds unmerged data that is not read "
                                     "(open the .db3 once with sqlite3 to merge it)")

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        reader, self._reader = self._reader, None
        if reader is not None:
            try:
                reader.close()
            except READ_ERRORS:  # closing a damaged bag: nothing left to report
                pass

    # --------------------------------------------------------------------------------------------
    @property
    def reader(self) -> Reader:
        if self._reader is None:
            raise BagError(f"bag {self.path} is closed")
        return self._reader

    @property
    def message_count(self) -> int:
        return int(self.reader.message_count)

    @property
    def start_ns(self) -> int:
        return int(self.reader.start_time) if self.message_count else 0

    @property
    def duration_s(self) -> float:
        return float(self.reader.duration) / NS_PER_S if self.message_count else 0.0

    def topics(self) -> list[TopicInfo]:
        """Every topic, in the order of the metadata."""
        by_name: dict[tuple[str, str], list[Connection]] = {}
        for conn in self.reader.connections:
            by_name.setdefault((conn.topic, conn.msgtype), []).append(conn)
        out = []
        for (name, msgtype), conns in by_name.items():
            qos: list[Qos] = []
            for conn in conns:
                if isinstance(conn.ext, ConnectionExtRosbag2):
                    qos.extend(conn.ext.offered_qos_profiles)
            out.append(TopicInfo(name, msgtype, sum(c.msgcount for c in conns), tuple(qos), tuple(conns)))
        return out

    def batches(self, topics: Iterable[TopicInfo], size: int
                ) -> Iterator[tuple[list[TopicInfo], list[int], list[bytes]]]:
        """:meth:`messages` in lists of ``size`` (the last one shorter): (topics, bag timestamps ns, CDR
        bytes), with the same errors and the same count check at the end."""
        with self._reading(list(topics)) as (by_key, rows, seen, queries):
            if queries is not None:
                yield from self._direct_batches(queries, size, seen)
                return
            while True:
                chunk = list(islice(rows, size))
                if not chunk:
                    break
                tops = [by_key[(row[0].topic, row[0].msgtype)] for row in chunk]
                for topic in tops:
                    seen[topic.name] += 1
                yield tops, [int(row[1]) for row in chunk], [row[2] for row in chunk]

    @staticmethod
    def _direct_batches(queries: list[_Query], size: int, seen: dict[str, int]
                        ) -> Iterator[tuple[list[TopicInfo], list[int], list[bytes]]]:
        """The batches of :meth:`batches` from the storage files' rows, fetched a batch at a time (a
        batch may span two files, as it does through rosbags)."""
        tops: list[TopicInfo] = []
        stamps: list[int] = []
        datas: list[bytes] = []
        for query in queries:
            rows = query.rows()
            topic_of = query.topic_of
            while True:
                chunk = list(islice(rows, size - len(datas)))
                if not chunk:
                    break
                ids, ts, data = zip(*chunk)
                tops.extend(map(topic_of.__getitem__, ids))
                stamps.extend(map(int, ts))
                datas.extend(data)
                for tid, n in Counter(ids).items():
                    seen[topic_of[tid].name] += n
                if len(datas) == size:
                    yield tops, stamps, datas
                    tops, stamps, datas = [], [], []
        if datas:
            yield tops, stamps, datas

    def messages(self, topics: Iterable[TopicInfo]) -> Iterator[tuple[TopicInfo, int, bytes]]:
        """(topic, bag timestamp ns, CDR bytes) in timestamp order; errors become :class:`BagError`.

        At the end the count of each topic is checked against the metadata.
        """
        with self._reading(list(topics)) as (by_key, rows, seen, queries):
            if queries is not None:
                for query in queries:
                    topic_of = query.topic_of
                    for tid, timestamp, data in query.rows():
                        topic = topic_of[tid]
                        seen[topic.name] += 1
                        yield topic, int(timestamp), data
                return
            for conn, timestamp, data in rows:
                topic = by_key[(conn.topic, conn.msgtype)]
                seen[topic.name] += 1
                yield topic, int(timestamp), data

    @contextmanager
    def _reading(self, topics: list[TopicInfo]) -> Iterator[tuple[dict[tuple[str, str], TopicInfo],
                                                                  Iterator[tuple[Connection, int, bytes]],
                                                                  dict[str, int], list[_Query] | None]]:
        """The bag's rows of ``topics``, the topic of each (topic name, message type) and a count per topic
        for the reader to keep: read errors become :class:`BagError`, and once every row has been read
        the counts are checked against the metadata (not when the reader stops early). For a sqlite3 bag
        the rows come as the queries rosbags would run (:meth:`_sqlite3_queries`; then no row iterator)."""
        by_key, conns = _connections(topics)
        seen: dict[str, int] = {t.name: 0 for t in topics}
        try:
            queries = self._sqlite3_queries(conns, by_key) if conns else None
            rows: Iterator[tuple[Connection, int, bytes]] = iter(())
            if conns and queries is None:
                rows = self.reader.messages(connections=conns)
            yield by_key, rows, seen, queries
        except READ_ERRORS as exc:
            self._read_error(exc)
        if conns:
            self._check_counts(topics, seen)

    def _sqlite3_queries(self, conns: list[Connection], by_key: dict[tuple[str, str], TopicInfo]
                         ) -> list[_Query] | None:
        """The SQL queries ``self.reader.messages(connections=conns)`` runs, one per storage file in the
        order it reads them (a folder's files one after the other, no merge), and the topic each row's
        topic id stands for; None unless the bag is sqlite3 storage read as rosbags 0.10 reads it (a bag
        folder of .db3 files not compressed per message, or one .db3 file): then rosbags reads."""
        reader = self._reader
        if not self._direct or type(reader) is not _Reader or not reader.is_open:
            return None
        folder = reader.storage
        if type(folder) is Sqlite3Reader:  # a .db3 file alone: its connections are the bag's
            if folder.dbconn is None:
                return None
            storage_ids = {c.id for c in folder.connections}
            if any(c.owner is not folder or c.id not in storage_ids for c in conns):
                return None
            ids = tuple({c.id for c in conns})
            own = {c.id: c for c in folder.connections}
            return [_Query(folder.dbconn, _sqlite3_sql(ids), ids,
                           {i: by_key[(own[i].topic, own[i].msgtype)] for i in ids})]
        if type(folder) is not _FolderReader or folder.metadata.compression_mode == "message":
            return None
        if not all(type(st) is _FolderSqlite3 and st.dbconn is not None for st in folder.storages):
            return None
        queries = []
        for storage in folder.storages:  # DirectoryReader.messages, its connection matching as it is
            assert isinstance(storage, _FolderSqlite3)
            connmap: dict[int, Connection] = {
                x.id: conn
                for x in storage.connections
                if (conn := next((y for y in conns
                                  if y.topic == x.topic and y.msgtype == x.msgtype and y.ext == x.ext
                                  and (not x.digest or not y.digest or y.digest == x.digest)), None))
                is not None
            }
            storage_conns = [x for x in storage.connections if x.id in connmap]
            if not storage_conns:
                continue
            ids = tuple({x.id for x in storage_conns})
            assert storage.dbconn is not None
            queries.append(_Query(storage.dbconn, _sqlite3_sql(ids), ids,
                                  {i: by_key[(connmap[i].topic, connmap[i].msgtype)] for i in ids}))
        return queries

    def _read_error(self, exc: BaseException) -> None:
        """Raise the :class:`BagError` of a read that failed: what the plain rosbags open says of the bag
        when it refuses it (it scans every sqlite3 database, which :class:`_FolderSqlite3` does not), else
        the read error."""
        if isinstance(self._reader, Reader) and isinstance(self._reader.storage, _FolderReader):
            try:
                with Reader(self._target_path):
                    pass
            except READ_ERRORS as plain:
                raise BagError(f"cannot read bag {self.path}: {_describe(plain)}") from plain
        raise BagError(f"cannot read bag {self.path} (corrupt or truncated?): {_describe(exc)}") from exc

    def _check_counts(self, topics: list[TopicInfo], seen: dict[str, int]) -> None:
        for topic in topics:
            expected = self._expected.get(topic.name)
            if self.version is not None and expected is not None and seen[topic.name] != expected:
                raise BagError(
                    f"bag {self.path} is truncated or inconsistent: read {seen[topic.name]} of "
                    f"{expected} messages on {topic.name}")


def sqlite_truncation(path: Path) -> str:
    """Why a sqlite3 file is shorter than its header's page count says ("" when it is not)."""
    size = path.stat().st_size
    with path.open("rb") as fh:
        head = fh.read(100)
    if len(head) < 100 or not head.startswith(b"SQLite format 3\x00"):
        return ""  # not a database at all: left to the reader's message
    page_size = int.from_bytes(head[16:18], "big")
    page_size = 65536 if page_size == 1 else page_size
    change_counter = int.from_bytes(head[24:28], "big")
    pages = int.from_bytes(head[28:32], "big")
    valid_for = int.from_bytes(head[92:96], "big")
    if pages and valid_for == change_counter and size < pages * page_size:
        return f"{size} bytes, its header says {pages * page_size}"
    return ""


# ------------------------------------------------------------------------------------------------
# topic discovery
def _strip(name: str) -> str:
    return name.strip().strip("/")


def name_matches(topic: str, wanted: str) -> bool:
    """``topic`` is ``wanted`` with or without a leading slash, or ``wanted`` under a namespace."""
    t, w = _strip(topic), _strip(wanted)
    if not w:
        return False
    if wanted.strip().startswith("/"):
        return t == w  # an absolute name asks for exactly that topic
    return t == w or t.endswith("/" + w)


def find_topic(topics: list[TopicInfo], role: str, default_name: str, msgtype: str,
               explicit: str | None = None, required: bool = True, option: str = "",
               exclude: tuple[str, ...] = ()) -> TopicInfo | None:
    """Choose the topic playing ``role`` (e.g. "IMU").

    With ``explicit`` (a command-line name): that topic, with or without the leading slash or under a
    namespace, and it must have ``msgtype``. Else the topic named ``default_name`` the same way, else the
    only topic of type ``msgtype`` (names ending in one of ``exclude`` are never taken by type).
    Raises :class:`BagError` when a named topic is missing or of the wrong type, or when the choice is
    ambiguous; returns None when nothing fits and ``required`` is false.
    """
    hint = f" (choose one with {option})" if option else ""
    if explicit:
        hits = [t for t in topics if name_matches(t.name, explicit)]
        if not hits:
            raise BagError(f"{role} topic {explicit} is not in the bag (topics: "
                           f"{', '.join(t.name for t in topics) or 'none'})")
        typed = [t for t in hits if t.msgtype == msgtype]
        if not typed:
            t = hits[0]
            raise BagError(f"{role} topic {t.name} has type {t.msgtype}, expected {msgtype}")
        exact = [t for t in typed if _strip(t.name) == _strip(explicit)]
        if len(exact) == 1:
            return exact[0]
        if len(typed) > 1:
            raise BagError(f"{role} topic {explicit} is ambiguous: {', '.join(t.name for t in typed)}{hint}")
        return typed[0]
    named = [t for t in topics if name_matches(t.name, default_name) and t.msgtype == msgtype]
    exact = [t for t in named if _strip(t.name) == _strip(default_name)]
    if len(exact) == 1:
        return exact[0]
    if len(named) == 1:
        return named[0]
    if len(named) > 1:
        raise BagError(f"several {role} topics: {', '.join(t.name for t in named)}{hint}")
    typed = [t for t in topics if t.msgtype == msgtype
             and not any(name_matches(t.name, e) for e in exclude)]
    if len(typed) == 1:
        return typed[0]
    if len(typed) > 1:
        raise BagError(f"no topic named {default_name} and several {msgtype} topics: "
                       f"{', '.join(t.name for t in typed)}{hint}")
    if required:
        raise BagError(f"no {role} topic in the bag: no {default_name} and no {msgtype} topic "
                       f"(topics: {', '.join(f'{t.name} [{t.msgtype}]' for t in topics) or 'none'})")
    return None


def _connections(topics: list[TopicInfo]) -> tuple[dict[tuple[str, str], TopicInfo], list[Connection]]:
    """The topics' connections, and the topic of each (topic name, message type)."""
    by_key: dict[tuple[str, str], TopicInfo] = {}
    conns: list[Connection] = []
    for topic in topics:
        for conn in topic.connections:
            by_key[(conn.topic, conn.msgtype)] = topic
            conns.append(conn)
    return by_key, conns
