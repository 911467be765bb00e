"""PNG figures of a replay in the style of the paper (matplotlib, Agg, no pyplot state).

* ``attitude.png``: pitch, roll, heading vs time (paper Figs. 4-5), reference dashed;
* ``misalignment.png``: phi_E, phi_N, phi_U in arcsec through coarse and fine alignment (Figs. 6-9);
* ``dov.png``: eta and xi of each estimator with its 1-sigma band, the truth when known;
* ``gyro_bias.png``, ``accel_bias.png``: the filter's sensor-error estimates with 1-sigma (Figs. 10-13).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg", force=False)
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from ..core.result import AlignmentResult, DovEstimate  # noqa: E402
from ..core.units import ARCSEC, DPH, UG  # noqa: E402
from .replay import HistoryPoint  # noqa: E402
from .report import Truth  # noqa: E402

__all__ = ["FIGURES", "PHASE_COLORS", "write_plots"]

PHASE_COLORS = {"waiting": "#eeeeee", "coarse": "#fdf1d6", "fine": "#dcecf8", "done": "#e4f4e0"}
FIGURES = ("attitude.png", "misalignment.png", "dov.png", "gyro_bias.png", "accel_bias.png")


Vector = Callable[[AlignmentResult], "np.ndarray | None"]


def _arr(points: Sequence[HistoryPoint], of: Vector, scale: float = 1.0, n: int = 3) -> np.ndarray:
    """``of(result) / scale`` for every point, (N, n); NaN rows where the result has no such vector."""
    out = np.full((len(points), n), np.nan)
    for i, p in enumerate(points):
        v = of(p.result)
        if v is not None:
            out[i] = np.asarray(v, dtype=float).reshape(-1)[:n] / scale
    return out


def _shade_phases(ax: Any, t: np.ndarray, phases: list[str]) -> None:
    if len(t) == 0:
        return
    start = 0
    for i in range(1, len(t) + 1):
        if i == len(t) or phases[i] != phases[start]:
            end = t[i] if i < len(t) else t[-1]
            ax.axvspan(t[start], end, color=PHASE_COLORS.get(phases[start], "#ffffff"), lw=0, zorder=0)
            start = i


def _phase_legend(ax: Any, phases: list[str]) -> None:
    from matplotlib.patches import Patch
    seen = [p for p in dict.fromkeys(phases) if p in PHASE_COLORS]
    if seen:
        ax.legend(handles=[Patch(color=PHASE_COLORS[p], label=p) for p in seen], loc="upper right",
                  fontsize=7, title="phase", title_fontsize=7)


def _new(rows: int, title: str) -> tuple[Figure, list[Any]]:
    fig = Figure(figsize=(8.0, 2.3 * rows + 0.6), dpi=100, layout="constrained")
    axes = [fig.add_subplot(rows, 1, i + 1) for i in range(rows)]
    fig.suptitle(title)
    for ax in axes:
        ax.grid(True, alpha=0.4)
    axes[-1].set_xlabel("time since first IMU sample (s)")
    return fig, axes


def _no_data(ax: Any, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=11)


def _euler_of_quat(q: Sequence[float]) -> tuple[float, float, float]:
    """pitch, roll, heading (deg) of q_bn, in the convention of :mod:`dov_align_ros.core.rotations`."""
    from ..core.rotations import dcm_to_euler, quat_to_dcm

    return tuple(math.degrees(v) for v in dcm_to_euler(quat_to_dcm(np.asarray(q, dtype=float))))  # type: ignore[return-value]


def write_plots(history: Sequence[HistoryPoint], out_dir: str | Path, truth: Truth | None = None,
                reference_q_xyzw: Sequence[float] | None = None, title: str = "") -> list[Path]:
    """Write the five figures into ``out_dir`` (created if needed); returns their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    pts = list(history)
    t = np.array([p.t_s for p in pts], dtype=float)
    phases = [p.result.phase for p in pts]
    suffix = f" - {title}" if title else ""
    paths: list[Path] = []

    # attitude
    fig, axes = _new(3, "Base attitude b->n" + suffix)
    euler: tuple[tuple[Callable[[AlignmentResult], float], str], ...] = (
        (lambda r: r.pitch_deg, "pitch (deg)"), (lambda r: r.roll_deg, "roll (deg)"),
        (lambda r: r.heading_deg, "heading (deg)"))
    ref = _euler_of_quat(reference_q_xyzw) if reference_q_xyzw is not None else None
    for k, (ax, (angle, label)) in enumerate(zip(axes, euler)):
        _shade_phases(ax, t, phases)
        y = np.array([float(angle(p.result)) for p in pts])
        ax.plot(t, y, color="C0", lw=1.2, label="estimate")
        ax.ticklabel_format(axis="y", useOffset=False, style="plain")
        if ref is not None:
            ax.axhline(ref[k], color="k", ls="--", lw=1.0, label="reference")
        ax.set_ylabel(label)
    axes[0].legend(loc="lower right", fontsize=7)
    _phase_legend(axes[-1], phases)
    paths.append(_save(fig, out_dir / "attitude.png"))

    # misalignment
    fig, axes = _new(3, "Misalignment, coarse and fine alignment" + suffix)
    phi = _arr(pts, lambda r: r.misalignment_rad, ARCSEC)
    for ax, k, label in zip(axes, range(3), ("phi_E (arcsec)", "phi_N (arcsec)", "phi_U (arcsec)")):
        _shade_phases(ax, t, phases)
        if np.isfinite(phi[:, k]).any():
            ax.plot(t, phi[:, k], color="C3", lw=1.2)
            ax.axhline(0.0, color="k", lw=0.6)
        else:
            _no_data(ax, "no reference attitude: misalignment not computed")
        ax.set_ylabel(label)
    _phase_legend(axes[0], phases)
    paths.append(_save(fig, out_dir / "misalignment.png"))

    # DOV
    fig, axes = _new(2, "Deflection of the vertical, 1-sigma bands" + suffix)
    est_names = list(dict.fromkeys(n for p in pts for n in p.result.dov))
    components: tuple[tuple[str, Callable[[DovEstimate], tuple[float, float]], float | None], ...] = (
        ("eta (arcsec)", lambda e: (e.eta_rad, e.eta_sigma_rad), None if truth is None else truth.eta_arcsec),
        ("xi (arcsec)", lambda e: (e.xi_rad, e.xi_sigma_rad), None if truth is None else truth.xi_arcsec))
    for ax, (label, component, true_arcsec) in zip(axes, components):
        _shade_phases(ax, t, phases)
        for j, name in enumerate(est_names):
            val = np.full(len(pts), np.nan)
            sig = np.full(len(pts), np.nan)
            for i, p in enumerate(pts):
                est = p.result.dov.get(name)
                if est is not None:
                    v, s = component(est)
                    val[i], sig[i] = v / ARCSEC, s / ARCSEC
            color = f"C{j}"
            ax.plot(t, val, color=color, lw=1.2, label=name)
            ok = np.isfinite(val) & np.isfinite(sig)
            if ok.any():
                ax.fill_between(t, val - sig, val + sig, where=ok, color=color, alpha=0.2, lw=0)
        if true_arcsec is not None:
            ax.axhline(true_arcsec, color="k", ls="--", lw=1.0, label="truth")
        if not est_names:
            _no_data(ax, "no DOV estimate (no reference attitude?)")
        ax.set_ylabel(label)
        if est_names or truth is not None:
            ax.legend(loc="upper right", fontsize=7)
    paths.append(_save(fig, out_dir / "dov.png"))

    # biases
    biases: tuple[tuple[str, Vector, Vector, float, str, str], ...] = (
        ("gyro_bias.png", lambda r: r.gyro_bias_rps, lambda r: r.gyro_bias_sigma_rps, DPH, "deg/h",
         "Gyro drift"),
        ("accel_bias.png", lambda r: r.accel_bias_mps2, lambda r: r.accel_bias_sigma_mps2, UG, "ug",
         "Accelerometer bias"))
    for fname, value, sigma, scale, unit, what in biases:
        fig, axes = _new(3, f"{what} estimate, 1-sigma band" + suffix)
        val, sig = _arr(pts, value, scale), _arr(pts, sigma, scale)
        val[~np.isfinite(sig)] = np.nan  # before the filter runs its states are placeholders
        for ax, k, axis in zip(axes, range(3), "xyz"):
            _shade_phases(ax, t, phases)
            if np.isfinite(val[:, k]).any():
                ax.plot(t, val[:, k], color="C2", lw=1.2)
                ok = np.isfinite(val[:, k]) & np.isfinite(sig[:, k])
                ax.fill_between(t, val[:, k] - sig[:, k], val[:, k] + sig[:, k], where=ok,
                                color="C2", alpha=0.2, lw=0)
            else:
                _no_data(ax, "not estimated (no fine alignment)")
            ax.set_ylabel(f"{axis} ({unit})")
        _phase_legend(axes[0], phases)
        paths.append(_save(fig, out_dir / fname))
    return paths


def _save(fig: Figure, path: Path) -> Path:
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, format="png")
    tmp.replace(path)
    return path
