"""A replay's results as a rosbag2: what ``alignment_node`` would have published, with the input stamps.

``dov-align replay BAG --out-bag OUT`` writes (names under the IMU topic's namespace, as the node
publishes them):

* ``imu/data`` (sensor_msgs/Imu, reliable): every finite input sample, the input message unchanged but
  for ``orientation`` = ``C_b^n Rz(theta)`` (the orientation of p in ENU, theta the turntable angle
  interpolated to the sample stamp exactly as the node pairs it) and ``orientation_covariance`` (the
  attitude variances from the fine alignment on; ``[0] = -1`` before). Attitude and variances are those
  of the latest result at or before the sample, as on the node;
* ``alignment/attitude``, ``alignment/misalignment``, ``alignment/dov``, ``alignment/gyro_bias``,
  ``alignment/accel_bias``, ``alignment/gravity_disturbance``, ``alignment/pose`` (transient-local, depth
  1, as the node offers them; the numbers from :func:`dov_align_ros.core.published.published_values`, as
  the node's) and ``/diagnostics`` (keys from :func:`dov_align_ros.core.status.status_report`, as the
  node's): one message per result snapshot (one per second of data,
  :data:`~dov_align_ros.offline.replay.HISTORY_PERIOD_NS`, and the final one), stamped and timed at
  the stamp of the last sample the result includes.

Bag time equals the header stamp everywhere, so ``ros2 bag play``, Foxglove or PlotJuggler show a replay
on the time axis of the recording. The input bag is read a second time (the replay keeps no messages).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core import cdr
from ..core.gravity_disturbance import site_gravity
from ..core.ingest import Ingest
from ..core.published import OUTPUT_TOPICS, published_values
from ..core.result import AlignmentResult, covariance_diag
from ..core.rotations import quat_times_rz
from ..core.status import StatusFacts, status_report
from . import messages as m
from .reader import BagReader
from .writer import LATCHED, RELIABLE, BagWriter

__all__ = [
    "ACCEL_WITH_COVARIANCE_STAMPED", "DIAGNOSTIC_ARRAY", "ENU_FRAME", "OUTPUTS", "OUTPUT_TYPES",
    "POSE_WITH_COVARIANCE_STAMPED", "ResultBagInfo", "UNKNOWN_COVARIANCE", "VECTOR3_STAMPED",
    "diagnostics_msg", "namespace_of", "result_outputs", "write_result_bag",
]

DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"
ENU_FRAME = "enu"
OUTPUTS = OUTPUT_TOPICS
ACCEL_WITH_COVARIANCE_STAMPED = "geometry_msgs/msg/AccelWithCovarianceStamped"
POSE_WITH_COVARIANCE_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
OUTPUT_TYPES = {
    "alignment/attitude": m.QUATERNION_STAMPED, "alignment/misalignment": VECTOR3_STAMPED,
    "alignment/dov": VECTOR3_STAMPED, "alignment/gyro_bias": VECTOR3_STAMPED,
    "alignment/accel_bias": VECTOR3_STAMPED, "alignment/gravity_disturbance": ACCEL_WITH_COVARIANCE_STAMPED,
    "alignment/pose": POSE_WITH_COVARIANCE_STAMPED,
}
UNKNOWN_COVARIANCE = np.array([-1.0, 0, 0, 0, 0, 0, 0, 0, 0])

_T = m.TYPESTORE.types
_Vector3 = _T["geometry_msgs/msg/Vector3"]
_Vector3Stamped = _T[VECTOR3_STAMPED]
_DiagnosticArray = _T[DIAGNOSTIC_ARRAY]
_DiagnosticStatus = _T["diagnostic_msgs/msg/DiagnosticStatus"]
_KeyValue = _T["diagnostic_msgs/msg/KeyValue"]
_Accel = _T["geometry_msgs/msg/Accel"]
_AccelWithCovariance = _T["geometry_msgs/msg/AccelWithCovariance"]
_AccelWithCovarianceStamped = _T[ACCEL_WITH_COVARIANCE_STAMPED]
_Point = _T["geometry_msgs/msg/Point"]
_Quaternion = _T["geometry_msgs/msg/Quaternion"]
_Pose = _T["geometry_msgs/msg/Pose"]
_PoseWithCovariance = _T["geometry_msgs/msg/PoseWithCovariance"]
_PoseWithCovarianceStamped = _T[POSE_WITH_COVARIANCE_STAMPED]
_ORIENTATION = struct.Struct("<13d")  # quaternion (4) + its covariance (9), little-endian CDR


@dataclass
class ResultBagInfo:
    """What :func:`write_result_bag` wrote: message count per topic."""

    path: Path
    storage: str
    counts: dict[str, int] = field(default_factory=dict)


def namespace_of(imu_topic: str) -> str:
    """``/robot1/imu/data_raw`` -> ``/robot1/``; a name not ending in ``imu/data_raw`` -> ``/``."""
    name = "/" + imu_topic.strip("/")
    tail = "/imu/data_raw"
    return name[: -len(tail)] + "/" if name.endswith(tail) else "/"


# ------------------------------------------------------------------------------------------------
# messages of one result
def _vector3_stamped(stamp: int, values: Any, frame_id: str) -> Any:
    x, y, z = (float(v) for v in values)
    return _Vector3Stamped(header=m.header(stamp, frame_id), vector=_Vector3(x=x, y=y, z=z))


def _vector3(values: Any) -> Any:
    x, y, z = (float(v) for v in values)
    return _Vector3(x=x, y=y, z=z)


def result_outputs(result: AlignmentResult, imu_frame: str, g: float | None = None) -> dict[str, Any]:
    """The ``alignment/*`` messages the node publishes for ``result`` (topic -> rosbags message): the
    numbers of :func:`~dov_align_ros.core.published.published_values` (NaN while invalid; the gravity
    disturbance, scaled by ``g``, and the pose only once final)."""
    stamp = int(result.stamp_ns or 0)
    out: dict[str, Any] = {}
    for topic, value in published_values(result, g).items():
        hdr = m.header(stamp, imu_frame if topic.endswith("_bias") else ENU_FRAME)
        if topic == "alignment/attitude":
            out[topic] = m.quaternion_stamped_msg(stamp, list(value), ENU_FRAME)
        elif topic == "alignment/gravity_disturbance":
            linear, cov = value
            accel = _Accel(linear=_vector3(linear), angular=_vector3((0.0, 0.0, 0.0)))
            out[topic] = _AccelWithCovarianceStamped(header=hdr, accel=_AccelWithCovariance(
                accel=accel, covariance=np.asarray(cov, dtype=np.float64)))
        elif topic == "alignment/pose":
            q, cov = value
            pose = _Pose(position=_Point(x=0.0, y=0.0, z=0.0),
                         orientation=_Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))
            out[topic] = _PoseWithCovarianceStamped(header=hdr, pose=_PoseWithCovariance(
                pose=pose, covariance=np.asarray(cov, dtype=np.float64)))
        else:
            out[topic] = _Vector3Stamped(header=hdr, vector=_vector3(value))
    return out


def diagnostics_msg(result: AlignmentResult, status_name: str, hardware_id: str,
                    facts: StatusFacts | None = None) -> Any:
    """``/diagnostics`` for ``result``: level, message and keys as the node's
    (:func:`dov_align_ros.core.status.status_report`)."""
    facts = facts or StatusFacts(name=status_name, imu_frame=hardware_id, imu_publishers=None,
                                 input_mode="bag")
    level, message, kv = status_report(result, facts)
    status = _DiagnosticStatus(level=level, name=status_name, message=message, hardware_id=status_name,
                               values=[_KeyValue(key=k, value=v) for k, v in kv])
    return _DiagnosticArray(header=m.header(int(result.stamp_ns or 0), ""), status=[status])


# ------------------------------------------------------------------------------------------------
class _ResultStream:
    """The result snapshots in stamp order; :meth:`advance` writes those up to a stamp."""

    def __init__(self, bag: BagWriter, results: list[AlignmentResult], ns: str,
                 facts: StatusFacts, g: float, counts: dict[str, int]) -> None:
        self.bag, self.ns, self.facts, self.g, self.counts = bag, ns, facts, g, counts
        self.results = sorted((r for r in results if r.stamp_ns is not None), key=lambda r: int(r.stamp_ns))
        self.next = 0
        self.q_bn: np.ndarray | None = None
        self.cov = UNKNOWN_COVARIANCE.copy()
        self.imu_frame = "imu_link"

    def advance(self, stamp: int | None) -> None:
        while self.next < len(self.results):
            res = self.results[self.next]
            if stamp is not None and int(res.stamp_ns) > stamp:
                return
            self.next += 1
            t = int(res.stamp_ns)
            for topic, msg in result_outputs(res, self.imu_frame, self.g).items():
                self._write(self.ns + topic, t, msg)
            self.facts.imu_frame = self.imu_frame
            self._write("/diagnostics", t, diagnostics_msg(res, self.facts.name, self.imu_frame, self.facts))
            if res.q_bn_xyzw is not None:  # as the node fills imu/data
                self.q_bn = np.asarray(res.q_bn_xyzw, dtype=float)
                fine = res.phase in ("fine", "done")
                self.cov = covariance_diag(res.attitude_sigma_rad) if fine and res.attitude_valid \
                    else UNKNOWN_COVARIANCE.copy()

    def _write(self, topic: str, t: int, msg: Any) -> None:
        self.bag.write(topic, t, msg)
        self.counts[topic] = self.counts.get(topic, 0) + 1


def write_result_bag(outcome: Any, out: str | Path, storage: str = "mcap",
                     status_name: str = "/alignment_node") -> ResultBagInfo:
    """Write the node's outputs for a finished replay (``ReplayOptions(history=True)``) into a new bag.

    ``outcome`` is the :class:`~dov_align_ros.offline.replay.ReplayOutcome` of ``outcome.bag``; its
    ``history`` snapshots (and final ``result``) give the ``alignment/*`` and ``/diagnostics`` messages,
    and the input bag is read again for ``imu/data``. Raises :class:`BagError`; leaves no half bag.
    """

    results = [p.result for p in outcome.history]
    if outcome.result is not None and (not results or results[-1] is not outcome.result):
        results.append(outcome.result)
    lat, _, h = outcome.site
    facts = StatusFacts(name=status_name, site=f"{lat:.6f}, {outcome.site[1]:.6f}, {h:.1f} m "
                                                 f"({outcome.site_source})",
                        reference="topic" if outcome.reference_q_xyzw is not None else "none",
                        imu_publishers=None, input_mode="bag")
    g = site_gravity(outcome.config.gravity_model, lat, h)
    ns = namespace_of(outcome.topics["imu"])
    info = ResultBagInfo(Path(out), storage)
    with BagReader(outcome.bag) as src, BagWriter(out, storage) as bag:
        by_name = {t.name: t for t in src.topics()}
        imu = by_name[outcome.topics["imu"]]
        table = by_name.get(outcome.topics.get("turntable") or "")
        bag.add_topic(ns + "imu/data", m.IMU, RELIABLE)
        for topic in OUTPUTS:
            bag.add_topic(ns + topic, OUTPUT_TYPES[topic], LATCHED)
        bag.add_topic("/diagnostics", DIAGNOSTIC_ARRAY, RELIABLE)
        stream = _ResultStream(bag, results, ns, facts, g, info.counts)
        cfg = outcome.config
        ingest = Ingest(None, outcome.turntable_joint or "turntable", cfg.turntable_timeout_s, cfg.max_gap_s)

        def release(flush: bool = False) -> None:
            for rel in ingest.release(flush):
                ok = (np.isfinite(rel.omega_p).all(axis=1) & np.isfinite(rel.f_p).all(axis=1)).tolist()
                for k, (stamp, theta, data) in enumerate(zip(rel.stamp_ns.tolist(), rel.theta.tolist(),
                                                            rel.payload)):
                    if not ok[k]:
                        continue
                    stream.advance(stamp)
                    if rel.uncovered[k]:  # no turntable angle: the input orientation, covariance unknown
                        out_data = cdr.imu_with_orientation(data, None, UNKNOWN_COVARIANCE)
                    else:
                        q = (0.0, 0.0, 0.0, 1.0) if stream.q_bn is None else quat_times_rz(stream.q_bn, theta)
                        out_data = cdr.imu_with_orientation(data, q, stream.cov)
                    bag.write_raw(ns + "imu/data", stamp, out_data)
                    info.counts[ns + "imu/data"] = info.counts.get(ns + "imu/data", 0) + 1

        first = True
        streams = [imu] + ([table] if table is not None else [])
        for n_msg, (topic, t_bag, data) in enumerate(src.messages(streams)):
            if topic is imu:  # the node's decode path (core.ingest / core.cdr), the input bytes kept
                ingest.add_imu_cdr(data, recv_ns=t_bag, payload=bytes(data))
                if first and ingest.frame is not None:  # the frame of the bias vectors, as the node's
                    stream.imu_frame = ingest.frame or "imu_link"
                    first = False
            else:
                ingest.add_joint_cdr(data, recv_ns=t_bag)
            if n_msg % 500 == 499:
                release()
        release(flush=True)
        stream.advance(None)
    return info
