"""The ``/diagnostics`` status of an alignment as plain data: level, message and the key/value pairs, the
same for ``alignment_node`` and ``dov-align replay --out-bag`` (ROS-free; ``docs/diagnostics.md`` is
the contract, ``test/test_diagnostics_contract.py`` holds both to it).

Every key of :data:`FIXED_KEYS` is in every status, in that order (``n/a`` where there is no value),
followed by the families of :data:`KEY_FAMILIES` (``rejected <reason>``: one per reason counted;
``check <name>``: one per integrity check the stream reports). Values are text; numbers carry their
unit in the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .health import WARN, status_level
from .ingest import COUNT_LABELS, Counts
from .result import ESTIMATOR_NAMES, AlignmentResult
from .units import ARCSEC

__all__ = [
    "BASE_MOTION_KEYS", "FIXED_KEYS", "KEY_FAMILIES", "PHASES", "StatusFacts", "base_motion_values",
    "count_values", "estimator_keys", "status_report",
]

PHASES = ("waiting", "coarse", "fine", "done")
BASE_MOTION_KEYS: tuple[str, ...] = (
    "base model", "base rotation RMS (arcsec)", "base sway RMS (arcsec)", "base vibration RMS (arcsec)",
    "base rotation peak (arcsec)", "bumps", "last bump", "bump detection limit (arcsec)",
)
"""The base's motion about the reference (:class:`~.base_reference.MotionFigures`, the JSON's
``base_motion``)."""


def estimator_keys(name: str) -> tuple[str, ...]:
    return (f"DOV {name} eta (arcsec)", f"DOV {name} xi (arcsec)", f"DOV {name} eta 1-sigma (arcsec)",
            f"DOV {name} xi 1-sigma (arcsec)", f"DOV {name} eta-xi correlation", f"DOV {name} valid")


FIXED_KEYS: tuple[str, ...] = (
    "phase", "valid", "final", "attitude valid",
    *COUNT_LABELS.values(),
    "DOV estimator", "heading estimator", "DOV eta (arcsec)", "DOV xi (arcsec)",
    "DOV eta 1-sigma (arcsec)", "DOV xi 1-sigma (arcsec)", "DOV eta-xi correlation",
    *(k for name in ESTIMATOR_NAMES for k in estimator_keys(name)),
    "heading 1-sigma (arcsec)", "level E 1-sigma (arcsec)", "level N 1-sigma (arcsec)",
    "misalignment E (arcsec)", "misalignment N (arcsec)", "misalignment U (arcsec)",
    "heading (deg)", "pitch (deg)", "roll (deg)", "coarse time (s)", "fine time (s)",
    *BASE_MOTION_KEYS,
    "imu frame", "site", "reference", "reference rejected", "imu publishers", "input", "imu stream lost",
)
KEY_FAMILIES: tuple[str, ...] = ("rejected ", "turntable rejected ", "check ")


@dataclass
class StatusFacts:
    """What the producer knows beyond the stream: its name, the site, the reference, the publishers.

    ``None`` where the producer has no such fact (a replay has no publishers): the value is ``n/a``.
    """

    name: str = "/alignment_node"
    imu_frame: str = ""
    site: str = "none"
    reference: str = "none"  # none | topic | parameter
    reference_rejected: int = 0
    imu_publishers: int | None = 0
    dov_publishers: int = 0
    input_mode: str = ""
    imu_stalls: int = 0  # times the IMU stream stopped for a while during the alignment
    imu_idle_s: float = 0.0  # wall seconds since the last IMU message while stalled, else 0


def _fmt(v: object, digits: int = 4) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return "n/a" if not math.isfinite(v) else f"{v:.{digits}f}"
    return str(v)


def _arcsec(v: float | None, digits: int = 3) -> str:
    return _fmt(None if v is None else float(v) / ARCSEC, digits)


def _bool(v: bool) -> str:
    return "true" if v else "false"


def base_motion_values(result: AlignmentResult) -> list[tuple[str, str]]:
    """The base's motion figures (:data:`BASE_MOTION_KEYS`): RMS, sway and vibration RMS and peak rotation
    about the reference, the bumps detected and the last one (when, how large, over how long)."""
    fig = result.base_motion
    bumps = list(fig.get("bumps", []))
    last = "n/a"
    if bumps:
        b = bumps[-1]
        last = (f"at {float(b.get('time_s', math.nan)):.1f} s: {float(b.get('size_arcsec', math.nan)):.1f} "
                f"arcsec over {float(b.get('duration_s', math.nan)):.2f} s")

    def arcsec(key: str) -> str:
        return _fmt(None if key not in fig else float(fig[key]), 2)
    return [("base model", result.base_model), ("base rotation RMS (arcsec)", arcsec("rms_arcsec")),
            ("base sway RMS (arcsec)", arcsec("sway_rms_arcsec")),
            ("base vibration RMS (arcsec)", arcsec("vibration_rms_arcsec")),
            ("base rotation peak (arcsec)", arcsec("peak_arcsec")),
            ("bumps", str(len(bumps)) if fig else "n/a"), ("last bump", last),
            ("bump detection limit (arcsec)", arcsec("bump_detection_limit_arcsec"))]


def count_values(counts: Counts) -> list[tuple[str, str]]:
    """Every count (:class:`~.ingest.Counts`) under its key (:data:`~.ingest.COUNT_LABELS`), in that
    order."""
    return [(label, str(getattr(counts, name))) for name, label in COUNT_LABELS.items()]


def status_report(result: AlignmentResult, facts: StatusFacts
                  ) -> tuple[int, str, list[tuple[str, str]]]:
    """(level 0-2, message, [(key, value)]) of one status: level and message from
    :func:`~dov_align_ros.core.health.status_level` plus the producer's facts."""
    stats = result.stats
    final = result.phase == "done"
    kv: list[tuple[str, str]] = [
        ("phase", result.phase), ("valid", _bool(result.valid)), ("final", _bool(final)),
        ("attitude valid", _bool(result.attitude_valid)),
        *count_values(stats),
        ("DOV estimator", str(result.dov_primary or "n/a")),
        ("heading estimator", str(result.heading_estimator or "n/a")),
    ]
    prim = result.primary_dov if result.valid else None
    kv += [("DOV eta (arcsec)", _arcsec(prim.eta_rad if prim else None)),
           ("DOV xi (arcsec)", _arcsec(prim.xi_rad if prim else None)),
           ("DOV eta 1-sigma (arcsec)", _arcsec(prim.eta_sigma_rad if prim else None)),
           ("DOV xi 1-sigma (arcsec)", _arcsec(prim.xi_sigma_rad if prim else None)),
           ("DOV eta-xi correlation", _fmt(prim.eta_xi_corr if prim else None, 4))]
    for name in ESTIMATOR_NAMES:
        est = result.dov.get(name)
        vals = (None,) * 5 if est is None else (est.eta_rad, est.xi_rad, est.eta_sigma_rad, est.xi_sigma_rad,
                                                 est.eta_xi_corr)
        keys = estimator_keys(name)
        kv += [(k, _arcsec(v)) for k, v in zip(keys[:4], vals[:4])]
        kv.append((keys[4], _fmt(None if vals[4] is None else float(vals[4]), 4)))
        kv.append((keys[5], "n/a" if est is None else _bool(name not in result.estimator_reasons)))
    sig = result.attitude_sigma_rad
    kv += [("heading 1-sigma (arcsec)", _arcsec(float(sig[2]), 2)),
           ("level E 1-sigma (arcsec)", _arcsec(float(sig[0]))),
           ("level N 1-sigma (arcsec)", _arcsec(float(sig[1])))]
    mis = result.misalignment_rad
    for i, axis in enumerate("ENU"):
        kv.append((f"misalignment {axis} (arcsec)", _arcsec(None if mis is None else float(mis[i]))))
    kv += [("heading (deg)", _fmt(result.heading_deg, 6)), ("pitch (deg)", _fmt(result.pitch_deg, 6)),
           ("roll (deg)", _fmt(result.roll_deg, 6)), ("coarse time (s)", _fmt(result.coarse_time_s, 1)),
           ("fine time (s)", _fmt(result.fine_time_s, 1))]
    kv += base_motion_values(result)
    kv += [("imu frame", facts.imu_frame or "n/a"), ("site", facts.site), ("reference", facts.reference),
           ("reference rejected", str(facts.reference_rejected)),
           ("imu publishers", _fmt(facts.imu_publishers)),
           ("input", facts.input_mode or "n/a"), ("imu stream lost", str(facts.imu_stalls))]
    for reason, n in sorted(stats.rejected_by_reason.items()):
        kv.append((f"rejected {reason}", str(n)))
    for reason, n in sorted(stats.joint_rejected_by_reason.items()):
        kv.append((f"turntable rejected {reason}", str(n)))
    for k, v in result.checks.items():
        kv.append((f"check {k}", _fmt(v, 4)))
    level, msg = status_level(result)
    if result.stamp_ns is None and not facts.imu_publishers:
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
    return level, msg, kv
