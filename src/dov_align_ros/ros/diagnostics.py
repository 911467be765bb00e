"""The node's ``/diagnostics`` status: one ``DiagnosticStatus`` named after the node's fully qualified
name (``/alignment_node``, ``/robot1/alignment_node``: unique per node), hardware_id the same.

Level (:func:`dov_align_ros.core.health.status_level`): ERROR while the result from the fine alignment
on is invalid (it stays ERROR as long as the latched result is invalid), WARN while waiting or coarse and
when one estimator is spoiled (the message says which one is published), OK otherwise. In rclpy the
level is bytes (``DiagnosticStatus.OK`` is ``b'\\x00'``); :func:`level_name` turns it into text.

Keys (values are text, numbers with the unit in the key): ``phase``, ``valid`` (``true``/``false``),
``attitude valid``, every count of :class:`~dov_align_ros.core.ingest.Counts` under its label
(:data:`~dov_align_ros.core.ingest.COUNT_LABELS`: ``samples used``, ``samples rejected``, ``gaps``,
``samples lost``, ``samples without turntable angle``, ``samples without encoder``, ``frame changes``,
``samples skipped``, ``restarts``, ``stream epochs``, ``imu messages``, ``turntable messages``,
``turntable rejected``, ``zero stamps``) with ``rejected <reason>`` and ``turntable rejected <reason>``
(``malformed`` among them), ``DOV eta (arcsec)``,
``DOV xi (arcsec)`` and their ``1-sigma`` (n/a while invalid), the same per estimator with ``DOV <name>
valid``, ``heading estimator`` (``kalman`` or ``lsq``), ``heading 1-sigma (arcsec)``,
``level E/N 1-sigma (arcsec)``, ``misalignment E/N/U (arcsec)``,
``heading/pitch/roll (deg)``, ``check <name>`` for every integrity check, ``site``, ``reference``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..core.health import WARN, status_level
from ..core.ingest import COUNT_LABELS
from ..core.result import AlignmentResult
from ..core.units import ARCSEC

__all__ = [
    "LEVEL_NAMES", "STATUS_NAME", "NodeFacts", "build_status", "count_values", "level_name", "level_value",
    "status_values",
]

LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
STATUS_NAME = "/alignment_node"
"""The status name of a node started without namespace or renaming (its fully qualified name)."""


def level_value(level) -> int:
    """bytes (rclpy) or int (rosbags) -> int."""
    if isinstance(level, (bytes, bytearray)):
        return level[0] if level else 0
    return int(level)


def level_name(level) -> str:
    return LEVEL_NAMES.get(level_value(level), str(level))


@dataclass
class NodeFacts:
    """What the node knows beyond the stream: its name, the site, the reference, the publishers."""

    name: str = "/alignment_node"
    imu_frame: str = ""
    site: str = "none"
    reference: str = "none"  # none | topic | parameter
    reference_rejected: int = 0
    imu_publishers: int = 0
    dov_publishers: int = 0
    input_mode: str = ""
    imu_stalls: int = 0  # times the IMU stream stopped for STALL_S of wall time while aligning
    imu_idle_s: float = 0.0  # wall seconds since the last IMU message while stalled, else 0


def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return "n/a" if not math.isfinite(v) else f"{v:.{digits}f}"
    return str(v)


def count_values(counts) -> list[tuple[str, str]]:
    """Every count under its /diagnostics key (:data:`~dov_align_ros.core.ingest.COUNT_LABELS`)."""
    kv = [(label, str(getattr(counts, name))) for name, label in COUNT_LABELS.items()]
    kv += [(f"rejected {reason}", str(n)) for reason, n in sorted(counts.rejected_by_reason.items())]
    kv += [(f"turntable rejected {reason}", str(n))
           for reason, n in sorted(counts.joint_rejected_by_reason.items())]
    return kv


def build_status(result: AlignmentResult, facts: NodeFacts):
    """A ``diagnostic_msgs/DiagnosticStatus`` for the current result (level: :func:`status_level`)."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    kv: list[tuple[str, str]] = [("phase", result.phase), ("valid", "true" if result.valid else "false"),
                                 ("attitude valid", "true" if result.attitude_valid else "false")]
    kv += count_values(result.stats)
    prim = result.primary_dov if result.valid else None
    kv += [("DOV estimator", str(result.dov_primary or "n/a")),
           ("heading estimator", str(result.heading_estimator or "n/a")),
           ("DOV eta (arcsec)", _fmt(prim.eta_rad / ARCSEC if prim else None, 3)),
           ("DOV xi (arcsec)", _fmt(prim.xi_rad / ARCSEC if prim else None, 3)),
           ("DOV eta 1-sigma (arcsec)", _fmt(prim.eta_sigma_rad / ARCSEC if prim else None, 3)),
           ("DOV xi 1-sigma (arcsec)", _fmt(prim.xi_sigma_rad / ARCSEC if prim else None, 3))]
    for name, est in sorted(result.dov.items()):
        kv += [(f"DOV {name} eta (arcsec)", _fmt(est.eta_rad / ARCSEC, 3)),
               (f"DOV {name} xi (arcsec)", _fmt(est.xi_rad / ARCSEC, 3)),
               (f"DOV {name} eta 1-sigma (arcsec)", _fmt(est.eta_sigma_rad / ARCSEC, 3)),
               (f"DOV {name} xi 1-sigma (arcsec)", _fmt(est.xi_sigma_rad / ARCSEC, 3)),
               (f"DOV {name} valid", "false" if name in result.estimator_reasons else "true")]
    sig = result.attitude_sigma_rad
    kv += [("heading 1-sigma (arcsec)", _fmt(float(sig[2]) / ARCSEC, 2)),
           ("level E 1-sigma (arcsec)", _fmt(float(sig[0]) / ARCSEC, 3)),
           ("level N 1-sigma (arcsec)", _fmt(float(sig[1]) / ARCSEC, 3))]
    if result.misalignment_rad is not None:
        m = result.misalignment_rad / ARCSEC
        kv += [("misalignment E (arcsec)", _fmt(float(m[0]), 3)),
               ("misalignment N (arcsec)", _fmt(float(m[1]), 3)),
               ("misalignment U (arcsec)", _fmt(float(m[2]), 3))]
    kv += [("heading (deg)", _fmt(result.heading_deg, 6)), ("pitch (deg)", _fmt(result.pitch_deg, 6)),
           ("roll (deg)", _fmt(result.roll_deg, 6)), ("coarse time (s)", _fmt(result.coarse_time_s, 1)),
           ("fine time (s)", _fmt(result.fine_time_s, 1))]
    for k, v in result.checks.items():
        kv.append((f"check {k}", _fmt(v, 4)))
    kv += [("imu frame", facts.imu_frame or "n/a"), ("site", facts.site), ("reference", facts.reference),
           ("reference rejected", str(facts.reference_rejected)),
           ("imu publishers", str(facts.imu_publishers)), ("input", facts.input_mode),
           ("imu stream lost", str(facts.imu_stalls))]
    level, msg = status_level(result)
    if result.stamp_ns is None and facts.imu_publishers == 0:
        msg += " (waiting for imu/data_raw)"
    if facts.site.startswith("none"):
        msg += " (no site)"
    if facts.reference == "none":
        msg += " (no reference attitude: misalignment and DOV not computed)"
    if facts.imu_idle_s > 0.0:
        level = max(level, WARN)
        msg += f" (no IMU data for {facts.imu_idle_s:.1f} s)"
    if facts.dov_publishers > 1:
        level = max(level, WARN)
        msg += f" ({facts.dov_publishers} publishers on alignment/dov: another alignment_node?)"
    st = DiagnosticStatus(level=bytes([level]), name=facts.name, message=msg, hardware_id=facts.name)
    st.values = [KeyValue(key=k, value=v) for k, v in kv]
    return st


def status_values(status) -> dict[str, str]:
    """``{key: value}`` of a DiagnosticStatus (rclpy or rosbags message)."""
    return {kv.key: kv.value for kv in status.values}
