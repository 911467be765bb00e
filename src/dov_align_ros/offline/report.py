"""The human summary and the JSON document of a replay, and the truth it may be compared with."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import UsageError
from ..core.result import AlignmentResult
from ..core.units import ARCSEC, DPH, UG
from .msgtypes import truth_path_of
from .replay import ReplayOutcome

__all__ = ["dov_errors", "json_document", "load_truth", "resolve_truth", "summary_text", "Truth"]


@dataclass
class Truth:
    """Known DOV (arcsec) and optionally base attitude and simulated sensor biases (in p: deg/h, ug),
    for comparison and plots."""

    eta_arcsec: float
    xi_arcsec: float
    q_bn_xyzw: list[float] | None = None
    source: str = ""
    gyro_bias_dph: list[float] | None = None
    accel_bias_ug: list[float] | None = None
    motion: dict[str, Any] | None = None  # the simulator's motion summary (sidecar ``motion``), if any


def _floats(value: Any, n: int) -> list[float] | None:
    """``value`` as ``n`` floats when it is a list of ``n`` numbers, else None."""
    if not isinstance(value, list) or len(value) != n:
        return None
    try:
        return [float(v) for v in value]
    except (TypeError, ValueError):
        return None


def load_truth(path: str | Path) -> Truth:
    """A truth json (``eta_arcsec``, ``xi_arcsec``, optional ``q_bn_xyzw``, ``gyro_drift_dph``,
    ``accel_bias_ug``), as simulate writes it."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        eta, xi = float(data["eta_arcsec"]), float(data["xi_arcsec"])
    except OSError as exc:
        raise UsageError(f"cannot read truth file {path}: {exc.strerror or exc}") from exc
    except (ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"truth file {path} has no valid eta_arcsec/xi_arcsec ({exc})") from exc
    motion = data.get("motion")
    return Truth(eta, xi, _floats(data.get("q_bn_xyzw"), 4), str(path),
                 _floats(data.get("gyro_drift_dph"), 3), _floats(data.get("accel_bias_ug"), 3),
                 motion if isinstance(motion, dict) and motion.get("active") else None)


def resolve_truth(bag: str | Path, truth_file: str | None, eta: float | None,
                  xi: float | None) -> Truth | None:
    """--eta/--xi, else --truth FILE, else the bag's sidecar ``<BAG>.truth.json`` when it exists."""
    if (eta is None) != (xi is None):
        raise UsageError("--eta and --xi go together")
    if eta is not None and xi is not None:
        return Truth(float(eta), float(xi), None, "command line")
    if truth_file:
        return load_truth(truth_file)
    sidecar = truth_path_of(Path(bag).resolve()) if Path(bag).exists() else None
    if sidecar is not None and sidecar.is_file():
        try:
            return load_truth(sidecar)
        except UsageError:
            return None
    return None


# ------------------------------------------------------------------------------------------------
def _vec(v: np.ndarray | None) -> np.ndarray | None:
    if v is None:
        return None
    return np.asarray(v, dtype=float).reshape(-1)


def _fmt(v: float, nd: int = 3, width: int = 9) -> str:
    return f"{v:{width}.{nd}f}" if v is not None and math.isfinite(v) else f"{'n/a':>{width}}"


def dov_errors(result: AlignmentResult, truth: Truth | None) -> dict[str, dict[str, float]]:
    """Estimate minus truth (arcsec) of each DOV estimator."""
    if truth is None or not result.dov:
        return {}
    out = {}
    for name, est in result.dov.items():
        out[name] = {"eta": est.eta_rad / ARCSEC - truth.eta_arcsec,
                     "xi": est.xi_rad / ARCSEC - truth.xi_arcsec}
    return out


def summary_text(out: ReplayOutcome, truth: Truth | None = None) -> str:
    """Multi-line human summary: degrees and arcseconds, biases in deg/h and ug, counts."""
    r = out.result
    lines: list[str] = []
    ver = f"v{out.version}" if out.version is not None else "no metadata"
    lines.append(f"bag       {out.bag}  ({out.storage}, {ver}, {out.message_count} messages, "
                 f"{out.duration_s:.1f} s)")
    table = out.topics["turntable"]
    if table:
        joint = f", joint {out.turntable_joint!r}" if out.turntable_joint else ""
        table_txt = f"{table} ({r.stats.joint_messages}{joint})"
    else:
        table_txt = "none (static)"
    lines.append(f"topics    imu {out.topics['imu']} ({r.stats.imu_messages}), turntable {table_txt}, "
                 f"reference {out.topics['reference'] or 'none'}")
    lat, lon, h = out.site
    lines.append(f"site      lat {lat:.6f} deg, lon {lon:.6f} deg, h {h:.1f} m  (from {out.site_source})")
    lines.append(f"phase     {r.phase}")
    sig = _vec(r.attitude_sigma_rad)
    sig_txt = "" if sig is None or sig.size < 3 else (
        f"   1-sigma {sig[0] / ARCSEC:.2f}\" {sig[1] / ARCSEC:.2f}\" {sig[2] / ARCSEC:.2f}\"")
    lines.append(f"attitude  pitch {r.pitch_deg:.6f} deg, roll {r.roll_deg:.6f} deg, heading "
                 f"{r.heading_deg:.6f} deg{sig_txt}")
    q = _vec(r.q_bn_xyzw)
    if q is not None:
        lines.append(f"          q_bn (x y z w) {' '.join(f'{v:.9f}' for v in q)}")
    phi = _vec(r.misalignment_rad)
    if phi is not None:
        lines.append(f"misalign  east {_fmt(phi[0] / ARCSEC)}\"  north {_fmt(phi[1] / ARCSEC)}\"  "
                     f"up {_fmt(phi[2] / ARCSEC)}\"")
    else:
        lines.append("misalign  n/a (no reference attitude)")
    if r.dov:
        lines.append("DOV                  eta (\")      1-sigma    xi (\")       1-sigma"
                     + ("    err eta   err xi" if truth else ""))
        errs = dov_errors(r, truth)
        for name, est in r.dov.items():
            star = "*" if name == r.dov_primary else " "
            row = (f"  {star}{name:<17} {_fmt(est.eta_rad / ARCSEC)}  {_fmt(est.eta_sigma_rad / ARCSEC)}  "
                   f"{_fmt(est.xi_rad / ARCSEC)}  {_fmt(est.xi_sigma_rad / ARCSEC)}")
            if truth:
                row += f"  {_fmt(errs[name]['eta'], width=8)} {_fmt(errs[name]['xi'], width=8)}"
            lines.append(row)
        if truth:
            pad = " " * 15
            lines.append(f"  truth               {_fmt(truth.eta_arcsec)}{pad}{_fmt(truth.xi_arcsec)}"
                         f"   ({truth.source})")
    else:
        lines.append("DOV       n/a" + (" (no reference attitude)" if out.reference_q_xyzw is None else ""))
    gb, gs = _vec(r.gyro_bias_rps), _vec(r.gyro_bias_sigma_rps)
    ab, as_ = _vec(r.accel_bias_mps2), _vec(r.accel_bias_sigma_mps2)
    if gb is not None:
        lines.append("gyro bias " + "  ".join(
            f"{ax} {_fmt(gb[i] / DPH, 4, 8)} +- {_fmt(gs[i] / DPH, 4, 6) if gs is not None else 'n/a'}"
            for i, ax in enumerate("xyz")) + "  deg/h")
    if ab is not None:
        lines.append("acc bias  " + "  ".join(
            f"{ax} {_fmt(ab[i] / UG, 2, 8)} +- {_fmt(as_[i] / UG, 2, 6) if as_ is not None else 'n/a'}"
            for i, ax in enumerate("xyz")) + "  ug")
    st = r.stats
    reasons = st.rejected_by_reason
    why = f" ({', '.join(f'{k}: {v}' for k, v in reasons.items())})" if reasons else ""
    lines.append(f"samples   used {st.used}, rejected {st.rejected}{why}, gaps {st.gaps}, lost {st.lost}, "
                 f"without turntable angle {st.uncovered}, restarts {st.restarts}")
    if r.valid:
        lines.append("valid     yes (every integrity check passed)")
    else:
        lines.append("valid     NO: " + "; ".join(r.invalid_reasons))
    for name, reasons_of in r.estimator_reasons.items():
        lines.append(f"          {name} spoiled: " + "; ".join(reasons_of))
    return "\n".join(lines)


def json_document(out: ReplayOutcome, truth: Truth | None = None) -> dict[str, Any]:
    """The result's spec keys (``to_json_dict``) plus bag, topics, site, config, truth and warnings."""
    r = out.result
    doc: dict[str, Any] = dict(r.to_json_dict())
    doc["bag"] = {"path": str(out.bag), "storage": out.storage, "metadata_version": out.version,
                  "message_count": out.message_count, "duration_s": out.duration_s}
    doc["topics"] = dict(out.topics, turntable_joint=out.turntable_joint)
    doc["site"] = {"latitude_deg": out.site[0], "longitude_deg": out.site[1], "height_m": out.site[2],
                   "source": out.site_source}
    q_ref = out.reference_q_xyzw
    doc["reference_q_xyzw"] = None if q_ref is None else [float(v) for v in q_ref]
    doc["config"] = out.config.to_params()
    if truth is not None:
        doc["truth"] = {"eta_arcsec": truth.eta_arcsec, "xi_arcsec": truth.xi_arcsec, "source": truth.source}
        doc["dov_error_arcsec"] = dov_errors(r, truth)
    doc["warnings"] = list(out.warnings)
    return doc
