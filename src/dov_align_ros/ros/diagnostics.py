"""The node's ``/diagnostics`` status: one ``DiagnosticStatus`` named ``dov_align: alignment``.

Level: ERROR while an input stream is bad (rejected samples, restarts, IMU frame changes, turntable
angles held, IMU stream lost in the last ``BAD_INPUT_WINDOW_S``); otherwise WARN while ``waiting`` or
``coarse`` (and for gaps / a missing reference), OK in ``fine`` and ``done``. In rclpy the level is
bytes (``DiagnosticStatus.OK`` is ``b'\\x00'``); :func:`level_name` turns it into text.

Keys (values are text, numbers with the unit in the key): ``phase``, ``samples used``, ``samples
rejected``, ``rejected <reason>``, ``samples skipped``, ``gaps``, ``restarts``, ``input rate (Hz)``,
``sample rate (Hz)``, ``DOV eta (arcsec)``, ``DOV xi (arcsec)`` and their ``1-sigma``, the same per
estimator (``DOV <name> eta (arcsec)`` ...), ``heading 1-sigma (arcsec)``, ``level E/N 1-sigma
(arcsec)``, ``misalignment E/N/U (arcsec)``, ``heading (deg)``, ``pitch (deg)``, ``roll (deg)``,
``frame changes``, ``turntable``, ``turntable held samples``, ``reference``, ``site``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..core.units import ARCSEC

__all__ = [
    "BAD_INPUT_WINDOW_S", "LEVEL_NAMES", "STATUS_NAME", "build_status", "level_name", "level_value",
    "NodeHealth", "status_values",
]

STATUS_NAME = "dov_align: alignment"
BAD_INPUT_WINDOW_S = 5.0
LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


def level_value(level) -> int:
    """bytes (rclpy) or int (rosbags) -> int."""
    if isinstance(level, (bytes, bytearray)):
        return level[0] if level else 0
    return int(level)


def level_name(level) -> str:
    return LEVEL_NAMES.get(level_value(level), str(level))


@dataclass
class NodeHealth:
    """What the node knows beyond the pipeline: stream states and its own counters."""

    imu_frame: str = ""
    frame_changes: int = 0
    imu_messages: int = 0
    joint_messages: int = 0
    joint_rejected: int = 0
    turntable_state: str = "waiting"  # waiting | ok | static | stale
    turntable_held: int = 0
    turntable_lost: int = 0
    reference_state: str = "none"  # none | topic | parameter
    reference_rejected: int = 0
    site_text: str = "none"
    imu_lost: int = 0
    imu_idle_s: float | None = None  # wall seconds since the last IMU message (None: never)
    stream_restarts: int = 0
    pre_site_dropped: int = 0
    input_rate_hz: float = 0.0
    sample_rate_hz: float = math.nan
    issues_error: list[str] = field(default_factory=list)
    issues_warn: list[str] = field(default_factory=list)


def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return "n/a" if not math.isfinite(v) else f"{v:.{digits}f}"
    return str(v)


def build_status(result, stats, health: NodeHealth, hardware_id: str | None = None):
    """A ``diagnostic_msgs/DiagnosticStatus`` for the current state."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    phase = result.phase if result is not None else "waiting"
    kv: list[tuple[str, str]] = [("phase", phase)]
    kv += [("samples used", str(stats.used)), ("samples rejected", str(stats.rejected))]
    for reason, n in sorted(stats.rejected_by_reason.items()):
        kv.append((f"rejected {reason}", str(n)))
    kv += [("samples skipped", str(stats.skipped)), ("gaps", str(stats.gaps)),
           ("restarts", str(stats.restarts)),
           ("input rate (Hz)", _fmt(health.input_rate_hz, 1)),
           ("sample rate (Hz)", _fmt(health.sample_rate_hz, 2))]
    if result is not None:
        prim = result.primary_dov
        kv += [("DOV estimator", str(result.dov_primary or "n/a")),
               ("DOV eta (arcsec)", _fmt(prim.eta_rad / ARCSEC if prim else None, 3)),
               ("DOV xi (arcsec)", _fmt(prim.xi_rad / ARCSEC if prim else None, 3)),
               ("DOV eta 1-sigma (arcsec)", _fmt(prim.eta_sigma_rad / ARCSEC if prim else None, 3)),
               ("DOV xi 1-sigma (arcsec)", _fmt(prim.xi_sigma_rad / ARCSEC if prim else None, 3))]
        for name, est in sorted(result.dov.items()):
            kv += [(f"DOV {name} eta (arcsec)", _fmt(est.eta_rad / ARCSEC, 3)),
                   (f"DOV {name} xi (arcsec)", _fmt(est.xi_rad / ARCSEC, 3)),
                   (f"DOV {name} eta 1-sigma (arcsec)", _fmt(est.eta_sigma_rad / ARCSEC, 3)),
                   (f"DOV {name} xi 1-sigma (arcsec)", _fmt(est.xi_sigma_rad / ARCSEC, 3))]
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
               ("roll (deg)", _fmt(result.roll_deg, 6)),
               ("coarse time (s)", _fmt(float(result.coarse_time_s), 1)),
               ("fine time (s)", _fmt(float(result.fine_time_s), 1))]
    kv += [("imu frame", health.imu_frame or "n/a"), ("imu messages", str(health.imu_messages)),
           ("frame changes", str(health.frame_changes)), ("imu stream lost", str(health.imu_lost)),
           ("stream restarts", str(health.stream_restarts)),
           ("turntable", health.turntable_state), ("turntable messages", str(health.joint_messages)),
           ("turntable rejected", str(health.joint_rejected)),
           ("turntable held samples", str(health.turntable_held)),
           ("turntable lost", str(health.turntable_lost)),
           ("reference", health.reference_state), ("reference rejected", str(health.reference_rejected)),
           ("site", health.site_text), ("samples dropped before site", str(health.pre_site_dropped))]

    if health.issues_error:
        level, msg = DiagnosticStatus.ERROR, "bad input: " + "; ".join(health.issues_error)
    elif phase in ("waiting", "coarse"):
        level, msg = DiagnosticStatus.WARN, phase
    elif health.issues_warn:
        level, msg = DiagnosticStatus.WARN, phase
    else:
        level, msg = DiagnosticStatus.OK, phase
    extra = [t for t in health.issues_warn if t not in msg]
    if extra:
        msg += " (" + "; ".join(extra) + ")"
    st = DiagnosticStatus(level=level, name=STATUS_NAME, message=msg,
                          hardware_id=hardware_id if hardware_id is not None else (health.imu_frame or ""))
    st.values = [KeyValue(key=k, value=v) for k, v in kv]
    return st


def status_values(status) -> dict[str, str]:
    """``{key: value}`` of a DiagnosticStatus (rclpy or rosbags message)."""
    return {kv.key: kv.value for kv in status.values}
