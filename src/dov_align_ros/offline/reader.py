"""Open any rosbag2 (sqlite3 or mcap storage, metadata versions 4 to 9) and find its topics.

A thin layer over :class:`rosbags.rosbag2.Reader` that turns every failure (missing path, missing or
broken metadata, truncated or garbled storage files, messages that do not decode) into one
:class:`~dov_align_ros.core.errors.BagError` with a one-line message, and checks that the number of
messages read agrees with the metadata (a truncated database otherwise just ends early).

A sqlite3 bag folder opened with ``qos=False`` (the replay) is read without rosbags, from ``metadata.yaml``
and the databases as rosbags reads them (:func:`_open_folder`; rosbags is imported only for another bag,
or to report what is wrong with a damaged one).

Topic discovery (:func:`find_topic`) follows how recorders name topics: absolute names
(``/imu/data_raw``), the same under a namespace (``/robot1/imu/data_raw``), or any name of the right
type when none matches.
"""

from __future__ import annotations

import functools
import importlib
import re
import sqlite3
import struct
from collections import Counter
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from itertools import islice
from pathlib import Path, PurePath
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any, NamedTuple

import apsw
import yaml

from ..core.errors import BagError
from ..core.units import NS_PER_S

if TYPE_CHECKING:
    from rosbags.interfaces import Qos
    from rosbags.rosbag2 import Reader

__all__ = ["BagReader", "find_topic", "name_matches", "sqlite_truncation", "TopicInfo"]

# rosbags (its reader module pulls in the mcap storage, lz4, zstandard and ruamel.yaml: ~0.15 s) is imported
# only when a bag is read through it: not for a sqlite3 bag folder opened with ``qos=False`` (the replay),
# unless it is damaged (its error is then the plain open's, :meth:`BagReader._read_error`).
_ERRORS: tuple[type[Exception], ...] = (
    OSError, EOFError, sqlite3.Error, apsw.Error,  # files, sqlite3 storage
    struct.error, RuntimeError,  # mcap records, lz4 chunks
    ArithmeticError, MemoryError,  # garbled lengths and counts
    ValueError, KeyError, IndexError, TypeError, yaml.YAMLError,  # malformed metadata or records
)


def _zstd_error(default: type[Exception]) -> type[Exception]:
    """The error class of the zstd module rosbags decompresses mcap chunks with."""
    for name in ("compression.zstd", "backports.zstd"):
        try:
            return importlib.import_module(name).ZstdError
        except (ImportError, AttributeError):
            continue
    return default


@functools.cache
def _read_errors() -> tuple[type[Exception], ...]:
    """:data:`READ_ERRORS` (imports rosbags)."""
    from rosbags.rosbag2 import ReaderError

    return (ReaderError, *_ERRORS, _zstd_error(ReaderError))


def __getattr__(name: str) -> Any:
    if name == "READ_ERRORS":  # what reading a damaged bag raises below us (made, and rosbags imported, at
        # first use; no longer in __all__, which lists what the module defines)
        return _read_errors()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _is_read_error(exc: BaseException) -> bool:
    """``exc`` is one of :data:`READ_ERRORS` (rosbags imported only to tell)."""
    return isinstance(exc, _ERRORS) or (isinstance(exc, Exception) and isinstance(exc, _read_errors()))


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a bag: name, type, message count and the QoS profiles it was recorded with (empty when
    the bag was opened with ``qos=False``)."""

    name: str
    msgtype: str
    count: int
    qos: tuple[Qos, ...] = ()
    connections: tuple[Any, ...] = field(default=(), repr=False, compare=False)  # rosbags' or _MetaConn


@functools.cache
def _rosbags() -> SimpleNamespace:
    """rosbags' reader, and the classes of it that open a bag folder's sqlite3 storages without scans."""
    from rosbags.interfaces import (
        Connection,
        ConnectionExtRosbag2,
        MessageDefinition,
        MessageDefinitionFormat,
    )
    from rosbags.rosbag2 import Reader, ReaderError
    from rosbags.rosbag2.metadata import parse_qos
    from rosbags.rosbag2.reader import DirectoryReader
    from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

    class _FolderSqlite3(Sqlite3Reader):
        """rosbags' sqlite3 storage of a bag folder, opened without the two scans of the whole messages
        table its ``open`` makes (a count per topic through an automatic index, the time range): a folder's
        reader takes both from ``metadata.yaml`` and uses of its storages only the connections (ids, names,
        types, QoS, digests, message definitions), which are the same. What those scans would have found
        wrong (a damaged database) is found by reading, and then reported as the plain open reports it
        (:meth:`BagReader._read_error`)."""

        def _open(self) -> None:
            assert self.dbconn is not None
            cur = self.dbconn.cursor()
            schema = _storage_schema(cur)
            if schema is None:
                raise ReaderError(f"Cannot open database {self.path} or database missing tables.")
            msgtypes = [{"name": x[0], "encoding": x[1], "msgdef": x[2], "digest": x[3]} for x in cur.execute(
                "SELECT topic_type, encoding, encoded_message_definition, type_description_hash "
                "FROM message_definitions ORDER BY id")] if schema >= 4 else []
            fmtmap = {"ros2msg": MessageDefinitionFormat.MSG, "ros2idl": MessageDefinitionFormat.IDL}

            def msgdef(name: str) -> MessageDefinition:
                if found := next((x for x in msgtypes if x["name"] == name), None):
                    return MessageDefinition(fmtmap[found["encoding"]], found["msgdef"])
                return MessageDefinition(MessageDefinitionFormat.NONE, "")

            connections = []
            for row in cur.execute(_topics_query(schema)):  # (the plain open's order)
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
        """:class:`rosbags.rosbag2.Reader`, a bag folder's sqlite3 storages opened by
        :class:`_FolderSqlite3`."""

        STORAGE_PLUGINS = {**Reader.STORAGE_PLUGINS, "dir": _FolderReader}

    return SimpleNamespace(Reader=Reader, Sqlite3Reader=Sqlite3Reader,
                           ConnectionExtRosbag2=ConnectionExtRosbag2, FolderSqlite3=_FolderSqlite3,
                           FolderReader=_FolderReader, FolderBagReader=_Reader)


# ------------------------------------------------------------------------------------------------
# a sqlite3 bag folder without rosbags
_STR, _INT, _BOOL, _NULL, _SEQ, _MAP = (f"tag:yaml.org,2002:{x}"
                                        for x in ("str", "int", "bool", "null", "seq", "map"))
_PLAIN = {_BOOL: {"true", "True", "TRUE", "false", "False", "FALSE"},
          _NULL: {"", "~", "null", "Null", "NULL"}}
_DECIMAL = re.compile(r"[-+]?(?:0|[1-9][0-9]*)\Z")


def _ordinary(node: yaml.Node, seen: set[int]) -> bool:
    """``node`` reads the same in PyYAML (YAML 1.1) as in ruamel.yaml's safe loader (1.2, rosbags' reader):
    plain scalars only as strings not starting like a number, decimal integers, true/false and null in the
    spellings both take, string keys without duplicates, no tags but the implicit ones."""
    if id(node) in seen:
        return True  # an alias (of a node that is checked where it is anchored)
    seen.add(id(node))
    if isinstance(node, yaml.ScalarNode):
        value = node.value
        if node.tag == _STR:
            return bool(node.style) or value[:1] not in "-+.0123456789<="  # style "" or None: plain
        if node.style:
            return False
        if node.tag == _INT:
            return _DECIMAL.match(value) is not None
        return value in _PLAIN.get(node.tag, ())
    if isinstance(node, yaml.SequenceNode):
        return node.tag == _SEQ and all(_ordinary(x, seen) for x in node.value)
    if isinstance(node, yaml.MappingNode) and node.tag == _MAP:
        keys = [k.value for k, _ in node.value if isinstance(k, yaml.ScalarNode) and k.tag == _STR]
        return len(keys) == len(node.value) == len(set(keys)) and all(
            _ordinary(k, seen) and _ordinary(v, seen) for k, v in node.value)
    return False


def _ordinary_yaml(text: str) -> tuple[bool, Any]:
    """(True, the document) when libyaml parses ``text`` and it reads the same to rosbags' YAML loader
    (:func:`_ordinary`, no directives); (False, None) otherwise."""
    fast = getattr(yaml, "CSafeLoader", None)
    if fast is None or re.search(r"^%", text, re.M):
        return False, None
    loader = fast(text)
    try:
        node = loader.get_single_node()
        if node is None or not _ordinary(node, set()):
            return False, None
        return True, loader.construct_document(node)
    except yaml.YAMLError:
        return False, None
    finally:
        loader.dispose()


_QOS_ENUMS = {  # rosbags.interfaces' QoS enums, name -> value (test_reader_norosbags checks them)
    "history": {"SYSTEM_DEFAULT": 0, "KEEP_LAST": 1, "KEEP_ALL": 2, "UNKNOWN": 3},
    "reliability": {"SYSTEM_DEFAULT": 0, "RELIABLE": 1, "BEST_EFFORT": 2, "UNKNOWN": 3,
                    "BEST_AVAILABLE": 4},
    "durability": {"SYSTEM_DEFAULT": 0, "TRANSIENT_LOCAL": 1, "VOLATILE": 2, "UNKNOWN": 3,
                   "BEST_AVAILABLE": 4},
    "liveliness": {"SYSTEM_DEFAULT": 0, "AUTOMATIC": 1, "MANUAL_BY_NODE": 2, "MANUAL_BY_TOPIC": 3,
                   "UNKNOWN": 4, "BEST_AVAILABLE": 5},
}


def _qos_enum(item: dict[str, Any], key: str) -> int:
    """The value of the enum ``rosbags.rosbag2.metadata.parse_qos`` makes of ``item[key]``."""
    names = _QOS_ENUMS[key]
    if key not in item:
        return names["UNKNOWN"]
    value = item[key]
    if isinstance(value, int):
        return int(value) if value in names.values() else names["UNKNOWN"]
    if not isinstance(value, str):
        raise TypeError(f"QoS {key} {value!r}")  # rosbags: an AttributeError
    return names.get(value.upper(), names["UNKNOWN"])


def _qos_key(value: Any) -> tuple[tuple[Any, ...], ...]:
    """What ``parse_qos(value)`` returns as a tuple of tuples (its enums as their values, which compare
    the same): equal keys for equal profiles. Raises on anything that parse_qos might read otherwise
    (then the bag is read through rosbags)."""
    if not value:
        return ()
    if isinstance(value, str):
        ok, value = _ordinary_yaml(value)
        if not ok:
            raise ValueError("QoS profiles")
    if type(value) is not list:
        raise TypeError("QoS profiles")
    out = []
    for item in value:
        if type(item) is not dict:
            raise TypeError("QoS profile")
        times = []
        for key in ("deadline", "lifespan", "liveliness_lease_duration"):
            t = item[key]
            if type(t) is not dict:
                raise TypeError(f"QoS {key}")
            times.append((t["sec"], t["nsec"]))
        out.append((_qos_enum(item, "history"), item["depth"], _qos_enum(item, "reliability"),
                    _qos_enum(item, "durability"), times[0], times[1], _qos_enum(item, "liveliness"),
                    times[2], item["avoid_ros_namespace_conventions"]))
    return tuple(out)


class _MetaConn(NamedTuple):
    """A connection of ``metadata.yaml`` as rosbags' folder reader makes it (ext: serialization format,
    :func:`_qos_key` of the QoS profiles)."""

    id: int
    topic: str
    msgtype: str
    digest: str
    msgcount: int
    ext: tuple[str, tuple[tuple[Any, ...], ...]]


class _DbConn(NamedTuple):
    """A row of a storage file's ``topics`` table as rosbags' sqlite3 storage reads it."""

    id: int
    topic: str
    msgtype: str
    digest: Any
    ext: tuple[Any, tuple[tuple[Any, ...], ...]]


@dataclass
class _Folder:
    """A sqlite3 bag folder opened without rosbags: what its reader would hold (the metadata's counts,
    time range and connections, each storage file's connection and table rows)."""

    message_count: int
    start_time: int
    duration: int
    connections: list[_MetaConn]
    storages: list[tuple[apsw.Connection, list[_DbConn]]]

    def close(self) -> None:
        storages, self.storages = self.storages, []
        for dbconn, _ in storages:
            dbconn.close()


def _int(value: Any) -> int:
    if type(value) is not int:
        raise TypeError(f"{value!r} is not an int")
    return value


def _str(value: Any) -> str:
    if type(value) is not str:
        raise TypeError(f"{value!r} is not a str")
    return value


def _storage_schema(cur: Any) -> Any:
    """A sqlite3 storage file's schema version as rosbags' storage finds it (its ``schema`` table, else 2
    or 1 by the ``topics`` table's columns), None without the ``messages`` and ``topics`` tables."""
    cur.execute('SELECT count(*) FROM sqlite_master WHERE type="table" AND name IN ("messages", "topics")')
    if (x := cur.fetchone()) is None or x[0] != 2:
        return None
    if cur.execute("PRAGMA table_info(schema)").fetchall():
        (schema,) = cur.execute("SELECT schema_version FROM schema").fetchone() or (-1,)
        return schema
    if any(x[1] == "offered_qos_profiles" for x in cur.execute("PRAGMA table_info(topics)")):
        return 2
    return 1


def _topics_query(schema: int) -> str:
    """The query of a storage file's topics (rosbags' columns for the schema), in id order."""
    cols = "id, name, type, serialization_format" + (", offered_qos_profiles" if schema >= 2 else "") \
        + (", type_description_hash" if schema >= 4 else "")
    return f"SELECT {cols} FROM topics ORDER BY id"


def _open_storage(path: Path) -> tuple[apsw.Connection, list[_DbConn]]:
    """A storage file opened as rosbags' sqlite3 storage opens it (same URI and flags), and its
    connections as :class:`_FolderSqlite3` reads them. Raises on what rosbags would refuse or read
    otherwise."""
    dbconn = apsw.Connection(f"file:{path}?immutable=1",
                             flags=apsw.SQLITE_OPEN_READONLY | apsw.SQLITE_OPEN_URI)
    try:
        cur = dbconn.cursor()
        found = _storage_schema(cur)
        if found is None:
            raise ValueError(f"{path}: tables missing")
        schema = _int(found)
        encodings: dict[Any, Any] = {}
        if schema >= 4:
            for name, encoding, _, _ in cur.execute(  # rosbags' query (the same columns must be there)
                    "SELECT topic_type, encoding, encoded_message_definition, type_description_hash "
                    "FROM message_definitions ORDER BY id"):
                encodings.setdefault(name, encoding)  # the first of a type, as rosbags takes it
        conns = []
        for row in cur.execute(_topics_query(schema)):
            cid, topic, msgtype, fmt = row[:4]
            if msgtype in encodings and encodings[msgtype] not in ("ros2msg", "ros2idl"):
                raise ValueError(f"message definition encoding {encodings[msgtype]!r}")
            conns.append(_DbConn(cid, topic, msgtype, row[5] if schema >= 4 else "",
                                 (fmt, _qos_key(row[4]) if schema >= 2 else ())))
        return dbconn, conns
    except BaseException:
        dbconn.close()
        raise


def _open_folder(path: Path, meta: Any) -> _Folder:
    """The sqlite3 bag folder ``path`` of metadata ``meta`` (its ``rosbag2_bagfile_information``) as
    rosbags' folder reader would open it, or an exception where it might fail or differ: an unsupported
    version or storage, missing files, compression, another serialization format, values of unusual
    types, a storage file it refuses."""
    if type(meta) is not dict or _int(meta["version"]) > 9 or meta["storage_identifier"] != "sqlite3":
        raise ValueError("not a plain sqlite3 bag folder")
    paths = [path / PurePath(_str(x)).name for x in meta["relative_file_paths"]]
    if not paths or not all(p.exists() for p in paths):
        raise ValueError("storage files missing")
    if _str(meta.get("compression_mode", "")).lower() not in ("", "none"):
        raise ValueError("compressed")
    if type(meta.get("files", [])) is not list:
        raise TypeError("files")
    connections = []
    for idx, x in enumerate(meta["topics_with_message_count"]):
        tm = x["topic_metadata"]
        if _str(tm["serialization_format"]) != "cdr":
            raise ValueError("not cdr")
        connections.append(_MetaConn(idx + 1, _str(tm["name"]), _str(tm["type"]),
                                     _str(tm.get("type_description_hash", "")), _int(x["message_count"]),
                                     ("cdr", _qos_key(tm.get("offered_qos_profiles", [])))))
    duration = _int(meta["duration"]["nanoseconds"])
    start_time = _int(meta["starting_time"]["nanoseconds_since_epoch"])
    message_count = _int(meta["message_count"])
    folder = _Folder(message_count, start_time if message_count else 2**63 - 1,
                     duration + 1 if message_count else 0, connections, [])
    try:
        for p in paths:
            folder.storages.append(_open_storage(p))
    except BaseException:
        folder.close()
        raise
    return folder


@dataclass(frozen=True)
class _Query:
    """One storage file's rows of the topics read, as rosbags' sqlite3 storage selects them."""

    dbconn: apsw.Connection
    sql: str
    args: tuple[int, ...]
    topic_of: dict[int, TopicInfo]  # the topic of each topic id of the file

    def rows(self) -> Iterator[tuple[int, int, bytes]]:
        """(topic id, timestamp, data) rows in the storage's order (the query runs now): rosbags' statement,
        or its rows without the join where SQLite walks them in the same order (:func:`_same_rows_sql`)."""
        return iter(self.dbconn.execute(_same_rows_sql(self.dbconn, self.sql, self.args), self.args))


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


_INDEX_SCAN = "SCAN messages USING INDEX timestamp_idx"


def _same_rows_sql(dbconn: apsw.Connection, sql: str, args: tuple[int, ...]) -> str:
    """``sql`` (:func:`_sqlite3_sql`) or the same selection without its join on ``topics``, when both plans
    walk the ``timestamp_idx`` index in order (its entries sorted by timestamp, then row id, so ties come in
    the same order) and the join only looks each row's topic up by primary key: its ``topics.id IN`` ids are
    ids of that table, so the join keeps every row the plain ``topic_id IN`` does and adds none. The join's
    per-row lookup is about 15 % of the statement's time (measured in-process on a 72,000-row bag); any
    other plan keeps rosbags' statement."""
    def plan(statement: str) -> list[str]:
        return [str(row[3]) for row in dbconn.execute("EXPLAIN QUERY PLAN " + statement, args)]

    marks = ",".join("?" for _ in args)
    plain = f"SELECT topic_id,timestamp,data FROM messages WHERE topic_id IN ({marks}) ORDER BY timestamp"
    joined = plan(sql)
    if (joined[:1] == [_INDEX_SCAN] and len(joined) == 2
            and joined[1].startswith("SEARCH topics USING INTEGER PRIMARY KEY (rowid=?)")
            and plan(plain) == [_INDEX_SCAN]):
        return plain
    return sql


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


def _folder_queries(storages: Iterable[tuple[apsw.Connection, list[Any]]], conns: list[Any],
                    by_key: dict[tuple[str, str], TopicInfo]) -> list[_Query]:
    """The queries of a bag folder's storage files (database, connections of its ``topics`` table) for the
    bag connections ``conns``: ``DirectoryReader.messages``' connection matching as it is (same topic,
    type, serialization format and QoS, digests that do not differ), a storage file without any skipped."""
    queries = []
    for dbconn, storage_connections in storages:
        connmap: dict[int, Any] = {
            x.id: conn
            for x in storage_connections
            if (conn := next((y for y in conns
                              if y.topic == x.topic and y.msgtype == x.msgtype and y.ext == x.ext
                              and (not x.digest or not y.digest or y.digest == x.digest)), None))
            is not None
        }
        storage_conns = [x for x in storage_connections if x.id in connmap]
        if not storage_conns:
            continue
        ids = tuple({x.id for x in storage_conns})
        queries.append(_Query(dbconn, _sqlite3_sql(ids), ids,
                              {i: by_key[(connmap[i].topic, connmap[i].msgtype)] for i in ids}))
    return queries


def _describe(exc: BaseException) -> str:
    text = str(exc).strip().rstrip(".") or type(exc).__name__
    return " ".join(text.split())


class BagReader:
    """A rosbag2 opened for reading; use as a context manager.

    ``path`` is the bag folder (with ``metadata.yaml``), or a single ``.db3``/``.mcap`` file (also a
    folder holding one storage file but no ``metadata.yaml``, as a recorder killed hard leaves it).

    With ``qos=False`` (the topics' QoS profiles are not needed: :attr:`TopicInfo.qos` is then empty) a
    sqlite3 bag folder whose metadata reads the same to rosbags' YAML loader as to libyaml is opened
    without rosbags (:func:`_open_folder`: the same topics, counts, connections, time range and rows);
    anything it does not take (mcap, compression, a storage file it cannot open, unusual metadata) is
    opened through rosbags, as every bag is with ``qos=True``.
    """

    def __init__(self, path: str | Path, qos: bool = True) -> None:
        self.path = Path(path)
        self.version: int | None = None
        self.storage_id: str = ""
        self.warnings: list[str] = []
        self._reader: Reader | None = None
        self._folder: _Folder | None = None  # the bag opened without rosbags
        self._meta: Any = None  # metadata.yaml's bag information, when it reads the same to rosbags
        self._expected: dict[str, int] = {}
        self._direct = True  # sqlite3 rows fetched straight from the databases (False: through rosbags)
        target = self._target()
        self._check_storage_files(target)
        self._target_path = target
        if not qos and self._meta is not None and self.storage_id == "sqlite3" and target.is_dir():
            try:
                self._folder = _open_folder(target, self._meta)
            except Exception:  # noqa: BLE001 (rosbags' open below decides, and says what is wrong)
                self._folder = None
        if self._folder is not None:
            for meta_conn in self._folder.connections:
                self._expected[meta_conn.topic] = self._expected.get(meta_conn.topic, 0) + meta_conn.msgcount
            return
        try:
            self._reader = _rosbags().FolderBagReader(target)
            self._reader.open()
        except Exception as exc:
            self._reader = None
            if not _is_read_error(exc):
                raise
            raise BagError(f"cannot read bag {self.path}: {_describe(exc)}") from exc
        try:
            for conn in self._reader.connections:
                self._expected[conn.topic] = self._expected.get(conn.topic, 0) + conn.msgcount
        except Exception as exc:
            if not _is_read_error(exc):
                raise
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
            text = meta.read_text()
            ordinary, data = _ordinary_yaml(text)
            info = (data if ordinary else _load_yaml(text))["rosbag2_bagfile_information"]
            self.version = int(info["version"])
            self.storage_id = str(info.get("storage_identifier", ""))
        except Exception as exc:
            if not _is_read_error(exc):
                raise
            raise BagError(f"cannot read bag {path}: broken metadata.yaml ({_describe(exc)})") from exc
        if ordinary:
            self._meta = info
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
        folder, self._folder = self._folder, None
        if folder is not None:
            folder.close()
        reader, self._reader = self._reader, None
        if reader is not None:
            try:
                reader.close()
            except Exception as exc:  # closing a damaged bag: nothing left to report
                if not _is_read_error(exc):
                    raise

    # --------------------------------------------------------------------------------------------
    @property
    def reader(self) -> Reader:
        """rosbags' reader of the bag (not there when it was opened without rosbags)."""
        if self._reader is None:
            raise BagError(f"bag {self.path} is closed" if self._folder is None else
                           f"bag {self.path} was opened without rosbags (qos=False)")
        return self._reader

    @property
    def _opened(self) -> _Folder | Reader:
        return self._folder if self._folder is not None else self.reader

    @property
    def message_count(self) -> int:
        return int(self._opened.message_count)

    @property
    def start_ns(self) -> int:
        return int(self._opened.start_time) if self.message_count else 0

    @property
    def duration_s(self) -> float:
        return float(self._opened.duration) / NS_PER_S if self.message_count else 0.0

    def topics(self) -> list[TopicInfo]:
        """Every topic, in the order of the metadata."""
        by_name: dict[tuple[str, str], list[Any]] = {}
        for conn in self._opened.connections:
            by_name.setdefault((conn.topic, conn.msgtype), []).append(conn)
        ext_type = _rosbags().ConnectionExtRosbag2 if self._folder is None else None
        out = []
        for (name, msgtype), conns in by_name.items():
            qos: list[Qos] = []
            for conn in conns:
                if ext_type is not None and isinstance(conn.ext, ext_type):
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
                                                                  Iterator[tuple[Any, int, bytes]],
                                                                  dict[str, int], list[_Query] | None]]:
        """The bag's rows of ``topics``, the topic of each (topic name, message type) and a count per topic
        for the reader to keep: read errors become :class:`BagError`, and once every row has been read
        the counts are checked against the metadata (not when the reader stops early). For a sqlite3 bag
        the rows come as the queries rosbags would run (:meth:`_sqlite3_queries`; then no row iterator)."""
        by_key, conns = _connections(topics)
        seen: dict[str, int] = {t.name: 0 for t in topics}
        try:
            queries = self._sqlite3_queries(conns, by_key) if conns else None
            rows: Iterator[tuple[Any, int, bytes]] = iter(())
            if conns and queries is None:
                rows = self.reader.messages(connections=conns)
            yield by_key, rows, seen, queries
        except Exception as exc:
            if not _is_read_error(exc):
                raise
            self._read_error(exc)
        if conns:
            self._check_counts(topics, seen)

    def _sqlite3_queries(self, conns: list[Any], by_key: dict[tuple[str, str], TopicInfo]
                         ) -> list[_Query] | None:
        """The SQL queries ``self.reader.messages(connections=conns)`` runs, one per storage file in the
        order it reads them (a folder's files one after the other, no merge), and the topic each row's
        topic id stands for; None unless the bag is sqlite3 storage read as rosbags 0.10 reads it (a bag
        folder of .db3 files not compressed per message, or one .db3 file): then rosbags reads."""
        if self._folder is not None:  # opened without rosbags (``_direct`` does not apply)
            return _folder_queries(self._folder.storages, conns, by_key)
        rb = _rosbags()
        reader = self._reader
        if not self._direct or type(reader) is not rb.FolderBagReader or not reader.is_open:
            return None
        folder = reader.storage
        if type(folder) is rb.Sqlite3Reader:  # a .db3 file alone: its connections are the bag's
            if folder.dbconn is None:
                return None
            storage_ids = {c.id for c in folder.connections}
            if any(c.owner is not folder or c.id not in storage_ids for c in conns):
                return None
            ids = tuple({c.id for c in conns})
            own = {c.id: c for c in folder.connections}
            return [_Query(folder.dbconn, _sqlite3_sql(ids), ids,
                           {i: by_key[(own[i].topic, own[i].msgtype)] for i in ids})]
        if type(folder) is not rb.FolderReader or folder.metadata.compression_mode == "message":
            return None
        if not all(type(st) is rb.FolderSqlite3 and st.dbconn is not None for st in folder.storages):
            return None
        return _folder_queries([(st.dbconn, st.connections) for st in folder.storages], conns, by_key)

    def _read_error(self, exc: BaseException) -> None:
        """Raise the :class:`BagError` of a read that failed: what the plain rosbags open says of the bag
        when it refuses it (it scans every sqlite3 database, which :class:`_FolderSqlite3` does not), else
        the read error."""
        if self._folder is not None or (self._reader is not None
                                        and isinstance(self._reader.storage, _rosbags().FolderReader)):
            try:
                with _rosbags().Reader(self._target_path):
                    pass
            except Exception as plain:
                if not _is_read_error(plain):
                    raise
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


def _connections(topics: list[TopicInfo]) -> tuple[dict[tuple[str, str], TopicInfo], list[Any]]:
    """The topics' connections, and the topic of each (topic name, message type)."""
    by_key: dict[tuple[str, str], TopicInfo] = {}
    conns: list[Any] = []
    for topic in topics:
        for conn in topic.connections:
            by_key[(conn.topic, conn.msgtype)] = topic
            conns.append(conn)
    return by_key, conns
