"""Run the alignment pipeline over a recorded bag, the same way the node runs it live.

:func:`replay_bag` opens the bag, picks the topics (:func:`~dov_align_ros.offline.reader.find_topic`),
decides the site (options, else the parameters file, else the bag's ``fix``), takes the reference
attitude from the bag, then feeds IMU and joint-state messages in bag order through
:class:`~dov_align_ros.core.stream.AlignmentStream` (ingest, checks, pipeline) into
:class:`~dov_align_ros.core.pipeline.AlignmentPipeline`, and returns the final result with a coarse time
history (one ``result()`` per second of data) for the plots.
"""

from __future__ import annotations

import gc
import math
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core import cdr
from ..core.config import AlignmentConfig
from ..core.errors import BagError, UsageError
from ..core.result import AlignmentResult
from ..core.stream import AlignmentStream
from ..core.units import NS_PER_S
from . import msgtypes as m
from .params_file import REPLAY_NODE_PARAMS, SILENT_NODE_PARAMS, ParamsFile, load_params_file
from .reader import BagReader, TopicInfo, find_topic

__all__ = [
    "DEFAULT_TOPICS", "HISTORY_PERIOD_NS", "RELEASE_EVERY", "RELEASE_EVERY_PLAIN", "REPLAY_NODE_PARAMS",
    "SILENT_NODE_PARAMS",
    "HistoryPoint", "load_params_file", "ParamsFile", "replay_bag", "ReplayOptions", "ReplayOutcome",
]

HISTORY_PERIOD_NS = NS_PER_S

DEFAULT_TOPICS = {
    "imu": "imu/data_raw",
    "turntable": "turntable/joint_states",
    "reference": "reference/attitude",
    "fix": "fix",
}
RELEASE_EVERY = 500
"""Messages between two rounds of pairing with ``history`` (how often is speed only: the result is the
same; the history takes a snapshot per second of data at most once a round)."""
RELEASE_EVERY_PLAIN = 5000
"""The same without ``history``: fewer, larger rounds (the per-block work is vectorised over the block)."""


# ------------------------------------------------------------------------------------------------
# options and outcome
@dataclass
class ReplayOptions:
    """What ``dov-align replay`` was asked for (None: not given)."""

    params_file: str | Path | None = None
    latitude: float | None = None
    longitude: float | None = None
    height: float | None = None
    imu_topic: str | None = None
    turntable_topic: str | None = None
    reference_topic: str | None = None
    fix_topic: str | None = None
    turntable_joint: str | None = None
    config: AlignmentConfig | None = None  # instead of a parameters file (tests, experiments)
    history: bool = False
    progress: bool | None = None  # None: a tqdm bar when stderr is a terminal


@dataclass
class HistoryPoint:
    """One snapshot of the running alignment: seconds of data since the first IMU sample, result (its
    ``stats``: every count then, for the ``/diagnostics`` of ``--out-bag``)."""

    t_s: float
    result: AlignmentResult


@dataclass
class ReplayOutcome:
    """Everything :func:`replay_bag` found and computed."""

    bag: Path
    storage: str
    version: int | None
    duration_s: float
    message_count: int
    topics: dict[str, str | None]
    turntable_joint: str | None
    site: tuple[float, float, float]
    site_source: str
    reference_q_xyzw: np.ndarray | None
    config: AlignmentConfig
    result: AlignmentResult  # its ``stats``: every count (core.ingest.Counts)
    first_stamp_ns: int | None = None
    history: list[HistoryPoint] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


# ------------------------------------------------------------------------------------------------
def _resolve_config(opts: ReplayOptions, warn: Callable[[str], None]) -> tuple[AlignmentConfig, str]:
    joint = opts.turntable_joint
    if opts.config is not None:
        cfg = opts.config
    elif opts.params_file is not None:
        pf = load_params_file(opts.params_file)  # an unknown key is refused there, as the node does
        cfg = AlignmentConfig.from_params(pf.alignment)
        if joint is None and "turntable_joint" in pf.node:
            joint = str(pf.node["turntable_joint"])
    else:
        cfg = AlignmentConfig()
    return cfg, joint or REPLAY_NODE_PARAMS["turntable_joint"]


def _site_from_options(opts: ReplayOptions, cfg: AlignmentConfig) -> tuple[float, float, float] | None:
    if (opts.latitude is None) != (opts.longitude is None):
        raise UsageError("--latitude and --longitude go together")
    if opts.latitude is None:
        return None  # a height alone overrides the height of the site found elsewhere
    height = opts.height if opts.height is not None else cfg.height_m
    for name, value in (("--latitude", opts.latitude), ("--longitude", opts.longitude), ("--height", height)):
        if not math.isfinite(value):
            raise UsageError(f"{name} must be a finite number, got {value}")
    return float(opts.latitude), float(opts.longitude), float(height)


def _decode_first(data: bytes, topic: TopicInfo) -> Any:
    """A reference attitude (its (x, y, z, w) as an array) or a fix ((latitude, longitude, altitude,
    status)): read straight from the CDR (:mod:`..core.cdr`) when it has the plain layout, else through
    rosbags' typestore (imported only then), whose error is the one reported."""
    try:
        if topic.msgtype == m.QUATERNION_STAMPED:
            return np.array(cdr.decode_quaternion_stamped(data)[2], dtype=np.float64)
        if topic.msgtype == m.NAVSATFIX:
            _, _, status, _, (lat, lon, alt) = cdr.decode_navsatfix(data)
            return lat, lon, alt, status
    except cdr.CdrError:
        pass
    from . import messages

    try:
        msg = messages.deserialize(data, topic.msgtype)
    except Exception as exc:
        raise BagError(f"cannot decode a {topic.msgtype} message on {topic.name}: {exc}") from exc
    if topic.msgtype == m.NAVSATFIX:
        return msg.latitude, msg.longitude, msg.altitude, msg.status.status
    return messages.quaternion_xyzw(msg)


def _first_messages(bag: BagReader, topics: list[TopicInfo]) -> dict[str, Any]:
    """The first decodable message of each topic (a short read: these topics hold a few messages)."""
    first: dict[str, Any] = {}
    if not topics:
        return first
    for topic, _, data in bag.messages(topics):
        if topic.name in first:
            continue
        msg = _decode_first(data, topic)
        if topic.msgtype == m.NAVSATFIX and not (
                math.isfinite(msg[0]) and math.isfinite(msg[1]) and int(msg[3]) >= 0):
            continue
        first[topic.name] = msg
    return first


def replay_bag(path: str | Path, opts: ReplayOptions | None = None,
               warn: Callable[[str], None] | None = None) -> ReplayOutcome:
    """Replay ``path`` through the alignment pipeline; raises :class:`BagError` on any bag problem."""
    opts = opts or ReplayOptions()
    warnings: list[str] = []

    def _warn(text: str) -> None:
        warnings.append(text)
        if warn is not None:
            warn(text)

    cfg, joint = _resolve_config(opts, _warn)
    site = _site_from_options(opts, cfg)
    site_source = "command line" if site else ""
    if site is None and cfg.has_site:
        h = opts.height if opts.height is not None else cfg.height_m
        site, site_source = (cfg.latitude_deg, cfg.longitude_deg, float(h)), "parameters"

    with BagReader(path, qos=False) as bag:  # (no QoS needed: a sqlite3 folder is read without rosbags)
        for text in bag.warnings:
            _warn(text)
        topics = bag.topics()
        imu = find_topic(topics, "IMU", DEFAULT_TOPICS["imu"], m.IMU, opts.imu_topic,
                         option="--imu-topic", exclude=("imu/data",))
        assert imu is not None
        if imu.count == 0 and bag.version is not None:
            raise BagError(f"IMU topic {imu.name} has no messages")
        table = find_topic(topics, "turntable", DEFAULT_TOPICS["turntable"], m.JOINT_STATE,
                           opts.turntable_topic, required=False, option="--turntable-topic")
        ref = find_topic(topics, "reference attitude", DEFAULT_TOPICS["reference"], m.QUATERNION_STAMPED,
                         opts.reference_topic, required=False, option="--reference-topic",
                         exclude=("alignment/attitude",))
        fix = find_topic(topics, "fix", DEFAULT_TOPICS["fix"], m.NAVSATFIX, opts.fix_topic,
                         required=False, option="--fix-topic")
        if table is None:
            _warn("no turntable topic: static alignment (theta = 0)")

        first = _first_messages(bag, [t for t in (ref, fix) if t is not None
                                      and (t is not fix or site is None)])
        q_ref = None
        if ref is not None and ref.name in first:
            q_ref = first[ref.name]
            norm = float(np.linalg.norm(q_ref))
            if not math.isfinite(norm) or abs(norm - 1.0) > 1e-3:
                raise BagError(f"reference attitude on {ref.name} is not a unit quaternion: {q_ref.tolist()}")
        else:
            _warn("no reference attitude in the bag: misalignment and DOV are not computed")
        if site is None:
            if fix is not None and fix.name in first:
                lat, lon, alt, _ = first[fix.name]
                site = (float(lat), float(lon), float(alt))
                site_source = f"fix ({fix.name})"
            else:
                raise UsageError("no site: give --latitude/--longitude, latitude_deg/longitude_deg in "
                                 "--params-file, or record a NavSatFix fix topic")
        if opts.height is not None and site_source != "command line":
            site = (site[0], site[1], float(opts.height))
            site_source += ", height from command line"
        try:
            cfg = cfg.replace(latitude_deg=site[0], longitude_deg=site[1], height_m=site[2])
        except ValueError as exc:
            raise UsageError(f"site from {site_source}: {exc}") from exc

        stream = AlignmentStream(cfg, joint)
        stream.set_site(*site)
        if q_ref is not None:
            stream.set_reference(q_ref)

        out = ReplayOutcome(
            bag=Path(path), storage=bag.storage_id, version=bag.version, duration_s=bag.duration_s,
            message_count=bag.message_count,
            topics={"imu": imu.name, "turntable": table.name if table else None,
                    "reference": ref.name if ref else None, "fix": fix.name if fix else None},
            turntable_joint=joint if table else None, site=site, site_source=site_source,
            reference_q_xyzw=q_ref, config=cfg, result=AlignmentResult("waiting"), warnings=warnings)

        show = sys.stderr.isatty() if opts.progress is None else opts.progress
        feeder = _Feeder(stream, opts.history, out)
        bar = _progress_bar(imu.count, show)
        datas: list[bytes] = []
        stamps: list[int] = []
        is_imu: list[bool] = []
        every = RELEASE_EVERY if opts.history else RELEASE_EVERY_PLAIN

        def feed() -> None:
            # the node's decode path (core.cdr via core.stream, a batch at a time): a message that does
            # not decode is counted (malformed) and dropped, as the node does; a zero stamp takes the
            # bag time
            stream.add_cdr_batch(datas, stamps, is_imu)
            if bar is not None:
                bar.update(sum(is_imu))
            datas.clear(), stamps.clear(), is_imu.clear()

        try:
            streams = [imu] + ([table] if table is not None else [])
            with _collector_paused() as tick:
                for tops, t_bags, chunk in bag.batches(streams, every):
                    datas.extend(chunk)
                    stamps.extend(t_bags)
                    is_imu.extend([topic is imu for topic in tops])
                    if len(datas) >= every:  # releasing is deterministic: how often is speed only
                        feed()
                        feeder.process()
                        tick()
                feed()
                feeder.process(flush=True)
        finally:
            if bar is not None:
                bar.close()
        out.result = stream.finish()
        feeder.snapshot(out.result)

    c = out.result.stats
    if c.zero_stamps:
        _warn(f"{c.zero_stamps} message(s) of a stream without header stamps: used the bag time instead")
    if c.rejected:
        _warn(f"{c.rejected} IMU message(s) or sample(s) rejected ("
              + ", ".join(f"{k} {v}" for k, v in sorted(c.rejected_by_reason.items())) + ")"
              + (f"; last malformed: {stream.ingest.last_malformed}" if stream.ingest.last_malformed else ""))
    if c.uncovered:
        _warn(f"{c.uncovered} IMU sample(s) without a turntable angle (the turntable stream paused, "
              "stopped or started late): not used")
    bad_joints = c.joint_rejected_by_reason
    if bad_joints:
        _warn(f"{c.joint_rejected} turntable message(s) rejected ("
              + ", ".join(f"{k} {v}" for k, v in sorted(bad_joints.items())) + ")")
    if bad_joints.get("joint_name") and table is not None:
        _warn(f"{bad_joints['joint_name']} JointState message(s) without joint {joint!r} "
              "(set turntable_joint in --params-file or --turntable-joint)")
    if not out.result.valid:
        _warn("result INVALID: " + "; ".join(out.result.invalid_reasons))
    return out


COLLECT_EVERY = 200
"""While a bag is read, Python's cyclic garbage collector runs by hand once per this many rounds of
pairing (a million messages without ``--history``)."""


@contextmanager
def _collector_paused() -> Iterator[Callable[[], None]]:
    """Python's cyclic garbage collector paused while the bag is read; the ``tick`` it yields, called once
    a round, runs it every :data:`COLLECT_EVERY` rounds instead. Its automatic passes over the run's many
    small objects cost a tenth of a replay (Table 1 bag, 2026-12-17: 2.10-2.23 s against 2.43 s), and
    the pipeline makes few reference cycles (about 1,000 objects over that bag; maximum RSS 61.9 MB
    against 61.5 MB). Nothing else changes; the collector's state is restored after."""
    was_enabled = gc.isenabled()
    gc.disable()
    rounds = 0

    def tick() -> None:
        nonlocal rounds
        rounds += 1
        if rounds % COLLECT_EVERY == 0:
            gc.collect()

    try:
        yield tick
    finally:
        if was_enabled:
            gc.enable()


def _progress_bar(total: int, show: bool) -> Any:
    """A tqdm bar on stderr, or None when it is not shown (tqdm is not imported then)."""
    if not show:
        return None
    from tqdm import tqdm

    return tqdm(total=total or None, unit="msg", desc="replay", file=sys.stderr, dynamic_ncols=True,
                mininterval=0.5)


class _Feeder:
    """Runs the stream's pairing and, when asked, keeps one snapshot of the result per second of data
    for the plots. The stream gives the same numbers however often it is processed."""

    def __init__(self, stream: AlignmentStream, history: bool, out: ReplayOutcome) -> None:
        self.stream = stream
        self.history = history
        self.out = out
        self.last_snapshot: int | None = None

    def process(self, flush: bool = False) -> None:
        released = self.stream.process(flush)
        if not released:
            return
        if self.out.first_stamp_ns is None:
            self.out.first_stamp_ns = int(released[0].stamp_ns[0])
        if self.history:
            last = int(released[-1].stamp_ns[-1])
            if self.last_snapshot is None or last - self.last_snapshot >= HISTORY_PERIOD_NS:
                self.last_snapshot = last
                self.snapshot(self.stream.result())

    def snapshot(self, result: AlignmentResult) -> None:
        if not self.history or self.out.first_stamp_ns is None or result.stamp_ns is None:
            return
        self.out.history.append(HistoryPoint((int(result.stamp_ns) - self.out.first_stamp_ns) / NS_PER_S,
                                             result))
