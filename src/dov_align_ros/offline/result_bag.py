"""A replay's results as a rosbag2: what ``alignment_node`` would have published, with the input stamps.

``dov-align replay BAG --out-bag OUT`` writes (names under the IMU topic's namespace, as the node
publishes them):

* ``imu/data`` (sensor_msgs/Imu, reliable): every finite input sample, the input message unchanged but
  for ``orientation`` = ``C_b^n Rz(theta)`` (the orientation of p in ENU, theta the turntable angle
  interpolated to the sample stamp exactly as the node pairs it) and ``orientation_covariance`` (the
  attitude variances from the fine alignment on; ``[0] = -1`` before). Attitude and variances are those
  of the latest result at or before the sample, as on the node;
* ``alignment/attitude``, ``alignment/misalignment``, ``alignment/dov``, ``alignment/gyro_bias``,
  ``alignment/accel_bias`` (transient-local, depth 1, as the node offers them) and ``/diagnostics``: one
  message per result snapshot (one per second of data,
  :data:`~dov_align_ros.offline.replay.HISTORY_PERIOD_NS`, and the final one), stamped and timed at
  the stamp of the last sample the result includes.

Bag time equals the header stamp everywhere, so ``ros2 bag play``, Foxglove or PlotJuggler show a replay
on the time axis of the recording. The input bag is read a second time (the replay keeps no messages).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core import cdr
from ..core.health import status_level
from ..core.ingest import Ingest
from ..core.result import AlignmentResult, covariance_diag
from ..core.rotations import quat_times_rz
from ..core.units import ARCSEC
from . import messages as m
from .reader import BagReader
from .writer import LATCHED, RELIABLE, BagWriter

__all__ = [
    "DIAGNOSTIC_ARRAY", "ENU_FRAME", "OUTPUTS", "ResultBagInfo", "UNKNOWN_COVARIANCE",
    "VECTOR3_STAMPED", "diagnostics_msg", "namespace_of", "result_outputs", "write_result_bag",
]

DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"
ENU_FRAME = "enu"
OUTPUTS = ("alignment/attitude", "alignment/misalignment", "alignment/dov", "alignment/gyro_bias",
           "alignment/accel_bias")
UNKNOWN_COVARIANCE = np.array([-1.0, 0, 0, 0, 0, 0, 0, 0, 0])

_T = m.TYPESTORE.types
_Vector3 = _T["geometry_msgs/msg/Vector3"]
_Vector3Stamped = _T[VECTOR3_STAMPED]
_DiagnosticArray = _T[DIAGNOSTIC_ARRAY]
_DiagnosticStatus = _T["diagnostic_msgs/msg/DiagnosticStatus"]
_KeyValue = _T["diagnostic_msgs/msg/KeyValue"]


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


def _fmt(value: float | None, digits: int) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def result_outputs(result: AlignmentResult, imu_frame: str) -> dict[str, Any]:
    """The ``alignment/*`` messages the node publishes for ``result`` (topic -> rosbags message).

    As the node publishes them (ros/outputs.py): NaN in the DOV while the result is invalid, NaN in the
    attitude and misalignment while they are (``attitude_valid``); sensor biases from the fine alignment
    on only.
    """
    stamp = int(result.stamp_ns or 0)
    out: dict[str, Any] = {}
    if result.q_bn_xyzw is None:
        return out
    att_ok = result.attitude_valid
    q = [float(v) for v in result.q_bn_xyzw] if att_ok else [math.nan] * 4
    out["alignment/attitude"] = m.quaternion_stamped_msg(stamp, q, ENU_FRAME)
    if result.misalignment_rad is not None:
        mis = result.misalignment_rad if att_ok else [math.nan] * 3
        out["alignment/misalignment"] = _vector3_stamped(stamp, mis, ENU_FRAME)
    prim = result.primary_dov
    if result.dov:
        dov = (prim.eta_rad, prim.xi_rad, 0.0) if result.valid and prim is not None else [math.nan] * 3
        out["alignment/dov"] = _vector3_stamped(stamp, dov, ENU_FRAME)
    if result.phase in ("fine", "done"):
        out["alignment/gyro_bias"] = _vector3_stamped(stamp, result.gyro_bias_rps, imu_frame)
        out["alignment/accel_bias"] = _vector3_stamped(stamp, result.accel_bias_mps2, imu_frame)
    return out


def diagnostics_msg(result: AlignmentResult, status_name: str, hardware_id: str) -> Any:
    """``/diagnostics`` for ``result``: phase, samples, every DOV estimate with 1-sigma, attitude.

    Level and message as the node's (:func:`dov_align_ros.core.health.status_level`).
    """
    stats = result.stats
    kv = [("phase", result.phase), ("samples used", str(stats.used)),
          ("samples rejected", str(stats.rejected)), ("gaps", str(stats.gaps)),
          ("restarts", str(stats.restarts)), ("DOV estimator", str(result.dov_primary or "n/a"))]
    prim = result.primary_dov
    for label, est in [("DOV", prim)] + [(f"DOV {n}", e) for n, e in sorted(result.dov.items())]:
        vals = (None,) * 4 if est is None else (est.eta_rad, est.xi_rad, est.eta_sigma_rad, est.xi_sigma_rad)
        for key, v in zip(("eta", "xi", "eta 1-sigma", "xi 1-sigma"), vals):
            kv.append((f"{label} {key} (arcsec)", _fmt(None if v is None else v / ARCSEC, 3)))
    sig = np.asarray(result.attitude_sigma_rad, dtype=float) / ARCSEC
    kv += [("heading 1-sigma (arcsec)", _fmt(float(sig[2]), 2)),
           ("level E 1-sigma (arcsec)", _fmt(float(sig[0]), 3)),
           ("level N 1-sigma (arcsec)", _fmt(float(sig[1]), 3)),
           ("heading (deg)", _fmt(result.heading_deg, 6)), ("pitch (deg)", _fmt(result.pitch_deg, 6)),
           ("roll (deg)", _fmt(result.roll_deg, 6))]
    kv.append(("valid", "true" if result.valid else "false"))
    level, message = status_level(result)
    status = _DiagnosticStatus(level=level, name=status_name, message=message, hardware_id=hardware_id,
                               values=[_KeyValue(key=k, value=v) for k, v in kv])
    return _DiagnosticArray(header=m.header(int(result.stamp_ns or 0), ""), status=[status])


# ------------------------------------------------------------------------------------------------
class _ResultStream:
    """The result snapshots in stamp order; :meth:`advance` writes those up to a stamp."""

    def __init__(self, bag: BagWriter, results: list[AlignmentResult], ns: str, status_name: str,
                 counts: dict[str, int]) -> None:
        self.bag, self.ns, self.status_name, self.counts = bag, ns, status_name, counts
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
            for topic, msg in result_outputs(res, self.imu_frame).items():
                self._write(self.ns + topic, t, msg)
            self._write("/diagnostics", t, diagnostics_msg(res, self.status_name, self.imu_frame))
            if res.q_bn_xyzw is not None:
                self.q_bn = np.asarray(res.q_bn_xyzw, dtype=float)
                fine = res.phase in ("fine", "done")
                self.cov = covariance_diag(res.attitude_sigma_rad) if fine else UNKNOWN_COVARIANCE.copy()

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
    ns = namespace_of(outcome.topics["imu"])
    info = ResultBagInfo(Path(out), storage)
    with BagReader(outcome.bag) as src, BagWriter(out, storage) as bag:
        by_name = {t.name: t for t in src.topics()}
        imu = by_name[outcome.topics["imu"]]
        table = by_name.get(outcome.topics.get("turntable") or "")
        bag.add_topic(ns + "imu/data", m.IMU, RELIABLE)
        for topic in OUTPUTS:
            bag.add_topic(ns + topic, m.QUATERNION_STAMPED if topic.endswith("attitude") else VECTOR3_STAMPED,
                          LATCHED)
        bag.add_topic("/diagnostics", DIAGNOSTIC_ARRAY, RELIABLE)
        stream = _ResultStream(bag, results, ns, status_name, info.counts)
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
