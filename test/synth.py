"""Bags laid out the way other recorders write them, made from simulator samples (test scaffolding).

:func:`write_recorder_bag` mimics ``ros2 bag record`` on a robot: absolute topic names under an
optional namespace, receive-time bag stamps a little after the header stamps, the turntable published
at a lower rate than the IMU, extra unrelated topics (``/rosout``, ``/tf``), an IMU frame other than
``imu_link`` and a JointState with several joints. :func:`downgrade_metadata` rewrites a bag into the
older metadata layouts (version 4 or 5, sqlite3 schema without message definitions) that Foxy and
Galactic wrote and rosbags can no longer produce.
"""

from __future__ import annotations

import math
import sqlite3
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from dov_align_ros.offline import messages as m
from dov_align_ros.offline.writer import LATCHED, RELIABLE, BagWriter, qos_profile

_T = m.TYPESTORE.types


@dataclass
class RecorderLayout:
    """How the fake recorder differs from ``dov-align simulate``."""

    namespace: str = "robot1"
    imu_frame: str = "robot1/imu"
    turntable_every: int = 5  # one JointState per this many IMU samples (100 Hz -> 20 Hz)
    joint_names: tuple[str, ...] = ("base_yaw_lock", "turntable")
    turntable_joint: str = "turntable"  # which of joint_names carries the angle (else the first)
    extra_topics: bool = True
    latency_ns: int = 1_500_000  # bag (receive) time = header stamp + latency
    with_reference: bool = True
    with_fix: bool = True
    with_turntable: bool = True
    imu_best_effort: bool = True  # sensor-data QoS, as IMU drivers publish
    names: dict[str, str] | None = None  # role -> topic name (default: the spec's names under namespace)


def _jazzy_sensor_qos() -> Any:
    """A best-effort offer as ``ros2 bag record`` on Jazzy stores it (infinite durations spelled out)."""
    from rosbags.interfaces import QosTime

    infinite = QosTime(9223372036, 854775807)
    return qos_profile(reliability="best_effort", depth=5)._replace(
        deadline=infinite, lifespan=infinite, liveliness_lease_duration=infinite)


def _tf_msg(stamp: int, parent: str, child: str, yaw: float) -> Any:
    q = _T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    tr = _T["geometry_msgs/msg/Transform"](translation=_T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.1),
                                           rotation=q)
    ts = _T["geometry_msgs/msg/TransformStamped"](header=m.header(stamp, parent), child_frame_id=child,
                                                  transform=tr)
    return _T["tf2_msgs/msg/TFMessage"](transforms=[ts])


def _log_msg(stamp: int, text: str) -> Any:
    return _T["rcl_interfaces/msg/Log"](stamp=m.time_msg(stamp), level=20, name="imu_driver", msg=text,
                                        file="driver.cpp", function="run", line=42)


def write_recorder_bag(blocks: Iterable[Any], out: str | Path, truth: Any, storage: str = "sqlite3",
                       layout: RecorderLayout | None = None) -> dict[str, str]:
    """Write simulator blocks (``SampleBlock``) as a robot's recorder would; returns the topic names."""
    lay = layout or RecorderLayout()
    ns = "/" + lay.namespace.strip("/") if lay.namespace.strip("/") else ""
    names = {"imu": f"{ns}/imu/data_raw", "turntable": f"{ns}/turntable/joint_states",
             "reference": f"{ns}/reference/attitude", "fix": f"{ns}/fix"}
    names.update(lay.names or {})
    imu_qos = _jazzy_sensor_qos() if lay.imu_best_effort else RELIABLE
    joints = lay.joint_names
    i_turn = joints.index(lay.turntable_joint) if lay.turntable_joint in joints else 0
    with BagWriter(out, storage) as bag:
        if lay.extra_topics:
            bag.add_topic("/rosout", "rcl_interfaces/msg/Log", qos_profile("transient_local", depth=1000))
            bag.add_topic("/tf", "tf2_msgs/msg/TFMessage", qos_profile(depth=100))
        bag.add_topic(names["imu"], m.IMU, imu_qos)
        if lay.with_turntable:
            bag.add_topic(names["turntable"], m.JOINT_STATE, RELIABLE)
        if lay.with_reference:
            bag.add_topic(names["reference"], m.QUATERNION_STAMPED, LATCHED)
        if lay.with_fix:
            bag.add_topic(names["fix"], m.NAVSATFIX, LATCHED)
        started = False
        k = 0
        for block in blocks:
            stamps = block.stamp_ns.tolist()
            w, f = block.omega_p.tolist(), block.f_p.tolist()
            th, thd = block.theta.tolist(), block.theta_dot.tolist()
            for i, stamp in enumerate(stamps):
                t_rx = stamp + lay.latency_ns
                if not started:
                    started = True
                    if lay.extra_topics:
                        bag.write("/rosout", stamp, _log_msg(stamp, "imu driver started"))
                    if lay.with_reference:
                        bag.write(names["reference"], t_rx,
                                  m.quaternion_stamped_msg(stamp, truth.q_bn_xyzw, "map"))
                    if lay.with_fix:
                        bag.write(names["fix"], t_rx,
                                  m.navsatfix_msg(stamp, truth.lat_deg, truth.lon_deg, truth.h_m))
                bag.write(names["imu"], t_rx, m.imu_msg(stamp, w[i], f[i], lay.imu_frame))
                if lay.with_turntable and k % lay.turntable_every == 0:
                    pos = [0.0] * len(lay.joint_names)
                    vel = [0.0] * len(lay.joint_names)
                    pos[i_turn], vel[i_turn] = th[i], thd[i]
                    bag.write(names["turntable"], t_rx + 300_000,
                              m.joint_state_msg(stamp, list(lay.joint_names), pos, vel))
                if lay.extra_topics and k % 10 == 0:
                    bag.write("/tf", t_rx + 100_000, _tf_msg(stamp, "base_link", lay.imu_frame, th[i]))
                k += 1
    return names


# ------------------------------------------------------------------------------------------------
def _qos_v4(profiles: list[dict[str, Any]]) -> str:
    """offered_qos_profiles as the YAML string with integer enums of metadata versions 4-8."""
    enums = {"history": {"system_default": 0, "keep_last": 1, "keep_all": 2, "unknown": 3},
             "reliability": {"system_default": 0, "reliable": 1, "best_effort": 2, "unknown": 3},
             "durability": {"system_default": 0, "transient_local": 1, "volatile": 2, "unknown": 3},
             "liveliness": {"system_default": 0, "automatic": 1, "manual_by_topic": 3, "unknown": 4}}
    out = []
    for p in profiles:
        q = dict(p)
        for key, table in enums.items():
            value = q[key]
            q[key] = table.get(str(value).lower(), 3) if isinstance(value, str) else int(value)
        out.append(q)
    return yaml.safe_dump(out, default_flow_style=False).strip() if out else ""


def downgrade_metadata(bag: str | Path, version: int = 4) -> None:
    """Rewrite a version-9 bag (from :class:`BagWriter`) as a version-4 or -5 bag of Foxy/Galactic.

    metadata.yaml: QoS as a YAML string with integer enums, no ``type_description_hash``,
    ``ros_distro``, ``custom_data``; version 4 also without the per-file ``files`` list.
    sqlite3 storage: the old schema (no ``schema`` or ``message_definitions`` table, topics without
    ``type_description_hash``).
    """
    if version not in (4, 5):
        raise ValueError("version must be 4 or 5")
    bag = Path(bag)
    meta_path = bag / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    info = meta["rosbag2_bagfile_information"]
    info["version"] = version
    for key in ("ros_distro", "custom_data"):
        info.pop(key, None)
    if version == 4:
        info.pop("files", None)
    for entry in info["topics_with_message_count"]:
        tm = entry["topic_metadata"]
        tm.pop("type_description_hash", None)
        tm["offered_qos_profiles"] = _qos_v4(tm.get("offered_qos_profiles") or [])
    if info["storage_identifier"] == "sqlite3":
        qos_by_topic = {e["topic_metadata"]["name"]: e["topic_metadata"]["offered_qos_profiles"]
                        for e in info["topics_with_message_count"]}
        for rel in info["relative_file_paths"]:
            _downgrade_db3(bag / rel, qos_by_topic)
    meta_path.write_text(yaml.safe_dump(meta, default_flow_style=False, sort_keys=False))


def _downgrade_db3(path: Path, qos_by_topic: dict[str, str]) -> None:
    old = path.with_suffix(".db3.new")
    src = sqlite3.connect(path)
    dst = sqlite3.connect(old)
    dst.executescript("""
        CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
                            serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);
        CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
                              timestamp INTEGER NOT NULL, data BLOB NOT NULL);
        CREATE INDEX timestamp_idx ON messages (timestamp ASC);
    """)
    for tid, name, typ, fmt in src.execute("SELECT id, name, type, serialization_format FROM topics"):
        dst.execute("INSERT INTO topics VALUES (?, ?, ?, ?, ?)",
                    (tid, name, typ, fmt, qos_by_topic.get(name, "")))
    dst.executemany("INSERT INTO messages VALUES (?, ?, ?, ?)",
                    src.execute("SELECT id, topic_id, timestamp, data FROM messages ORDER BY id"))
    dst.commit()
    dst.close()
    src.close()
    old.replace(path)


def array_blocks(stamp_ns: np.ndarray, omega: np.ndarray, f: np.ndarray, theta: np.ndarray,
                 theta_dot: np.ndarray | None = None) -> list[Any]:
    """One block-like object of plain arrays, for :func:`write_recorder_bag`."""
    from types import SimpleNamespace

    rate = np.zeros(len(stamp_ns)) if theta_dot is None else np.asarray(theta_dot)
    return [SimpleNamespace(stamp_ns=np.asarray(stamp_ns, dtype=np.int64), omega_p=np.asarray(omega),
                            f_p=np.asarray(f), theta=np.asarray(theta), theta_dot=rate)]
