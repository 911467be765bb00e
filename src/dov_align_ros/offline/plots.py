"""PNG figures of a replay (matplotlib, Agg, no pyplot state), built to be read at a glance.

Every figure shades the alignment phases in greys (coarse light, done dark; fine unshaded), names them
at the top of each column and in the legend; 1-sigma bands are the estimate's own colour, bounded by
dotted lines, so they cannot be taken for a phase. The truth is drawn (black, dashed) wherever it is
known: the reference attitude, the DOV, the DOV's share of the misalignment (paper eq. 60; phi_U for the
heading estimator in use, core.theory), the simulated sensor biases (the bag's truth sidecar).

* ``attitude.png``: pitch, roll, heading minus the reference (arcsec), the whole run and the fine
  alignment on its own scale (paper Figs. 4-5);
* ``misalignment.png``: phi_E, phi_N, phi_U (arcsec) with 1-sigma, whole run and fine alignment (Figs. 6-9);
* ``dov.png``: eta and xi of each estimator with its 1-sigma band;
* ``gyro_bias.png``, ``accel_bias.png``: the filter's sensor-error estimates with 1-sigma over the fine
  alignment (Figs. 10-13); an axis the filter does not estimate (prior 1-sigma 0, e.g.
  ``accel_bias_z_sigma_ug: 0``) is left out and named in the title;
* ``base_motion.png``: the base's rotation about the reference as the alignment measures it (RMS, sway
  and vibration RMS, peak; arcsec) and the model in use, with the bumps found (solid) and, from a
  simulator's truth, the bumps made (dashed) and the truth's RMS and peak rotation.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg", force=False)
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from ..core.result import AlignmentResult, DovEstimate  # noqa: E402
from ..core.units import ARCSEC, DPH, UG  # noqa: E402
from .replay import HistoryPoint  # noqa: E402
from .report import Truth  # noqa: E402

__all__ = ["FIGURES", "PHASE_COLORS", "figures", "write_plots"]

# greys only: no 1-sigma band (coloured) can be mistaken for a phase
PHASE_COLORS = {"waiting": "#f4f4f4", "coarse": "#e4e4e4", "fine": "#ffffff", "done": "#c8c8c8"}
PHASE_LABELS = {"waiting": "waiting", "coarse": "coarse alignment", "fine": "fine alignment", "done": "done"}
FIGURES = ("attitude.png", "misalignment.png", "dov.png", "gyro_bias.png", "accel_bias.png",
           "base_motion.png")
TRUTH_STYLE = {"color": "k", "ls": "--", "lw": 1.0}

Vector = Callable[[AlignmentResult], "np.ndarray | None"]
Quaternion = Sequence[float] | np.ndarray  # (x, y, z, w)


@dataclass(frozen=True)
class Span:
    """One phase over [t0, t1] (s)."""

    phase: str
    t0: float
    t1: float


def _spans(t: np.ndarray, phases: Sequence[str]) -> list[Span]:
    out: list[Span] = []
    start = 0
    for i in range(1, len(t) + 1):
        if i == len(t) or phases[i] != phases[start]:
            end = float(t[i]) if i < len(t) else float(t[-1])
            out.append(Span(phases[start], float(t[start]), end))
            start = i
    return out


def _fine_window(spans: Sequence[Span]) -> tuple[float, float] | None:
    """From the start of the fine alignment to the end of the data, or None without one."""
    fine = [s for s in spans if s.phase in ("fine", "done")]
    if not fine or fine[-1].t1 <= fine[0].t0:
        return None
    return fine[0].t0, fine[-1].t1


def _arr(points: Sequence[HistoryPoint], of: Vector, scale: float = 1.0, n: int = 3) -> np.ndarray:
    """``of(result) / scale`` for every point, (N, n); NaN rows where the result has no such vector."""
    out = np.full((len(points), n), np.nan)
    for i, p in enumerate(points):
        v = of(p.result)
        if v is not None:
            out[i] = np.asarray(v, dtype=float).reshape(-1)[:n] / scale
    return out


def _shade(ax: Any, spans: Sequence[Span], label_top: bool) -> None:
    """Grey spans for the phases, a thin line at each change, the phase names along the top."""
    x0, x1 = ax.get_xlim()
    width = max(x1 - x0, 1e-9)
    for k, s in enumerate(spans):
        ax.axvspan(s.t0, s.t1, color=PHASE_COLORS.get(s.phase, "#ffffff"), lw=0, zorder=0)
        if k:
            ax.axvline(s.t0, color="0.45", lw=0.7, zorder=0.5)
        lo, hi = max(s.t0, x0), min(s.t1, x1)
        if label_top and hi - lo > 0.12 * width:
            ax.text((lo + hi) / 2, 0.97, PHASE_LABELS.get(s.phase, s.phase),
                    transform=ax.get_xaxis_transform(), ha="center", va="top", fontsize=8, color="0.3")


def _phase_handles(spans: Sequence[Span]) -> list[Patch]:
    seen = [p for p in dict.fromkeys(s.phase for s in spans if s.t1 > s.t0) if p in PHASE_COLORS]
    return [Patch(facecolor=PHASE_COLORS[p], edgecolor="0.45", lw=0.6, label=PHASE_LABELS[p]) for p in seen]


def _band(ax: Any, t: np.ndarray, val: np.ndarray, sig: np.ndarray | None, color: str, label: str) -> None:
    """The estimate (solid) and, where known, its 1-sigma band: a light fill bounded by dotted lines."""
    ax.plot(t, val, color=color, lw=1.3, label=label, zorder=3)
    if sig is None:
        return
    ok = np.isfinite(val) & np.isfinite(sig)
    if not ok.any():
        return
    lo, hi = np.where(ok, val - sig, np.nan), np.where(ok, val + sig, np.nan)
    ax.fill_between(t, lo, hi, where=ok, color=color, alpha=0.22, lw=0, zorder=2)
    for edge in (lo, hi):
        ax.plot(t, edge, color=color, lw=0.6, ls=":", zorder=2)


def _zoom_y(ax: Any, t: np.ndarray, t0: float, t1: float, curves: Sequence[np.ndarray],
            levels: Sequence[float] = ()) -> None:
    """y limits from what the curves (and ``levels``) take within [t0, t1], with a margin."""
    inside = (t >= t0) & (t <= t1)
    vals = [c[inside] for c in curves] + [np.asarray(levels, dtype=float)]
    v = np.concatenate([x[np.isfinite(x)] for x in vals]) if vals else np.array([])
    if v.size == 0:
        return
    lo, hi = float(v.min()), float(v.max())
    pad = max(0.08 * (hi - lo), 1e-3 * max(abs(lo), abs(hi)), 1e-6)
    ax.set_ylim(lo - pad, hi + 2.5 * pad)  # room for the phase names along the top


def _new(rows: int, cols: int, title: str) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(6.0 * cols + 1.0, 2.3 * rows + 1.2), dpi=100, layout="constrained")
    axes = np.array([[fig.add_subplot(rows, cols, r * cols + c + 1) for c in range(cols)]
                     for r in range(rows)], dtype=object)
    fig.suptitle(title)
    for ax in axes.flat:
        ax.grid(True, alpha=0.4)
    for ax in axes[-1]:
        ax.set_xlabel("time since first IMU sample (s)")
    return fig, axes


def _legend(fig: Figure, axes: np.ndarray, spans: Sequence[Span]) -> None:
    """One legend for the figure: the lines of the first axis (de-duplicated) and the phases shown."""
    handles, labels = axes.flat[0].get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    x0, x1 = axes.flat[-1].get_xlim() if axes.shape[1] == 1 else axes.flat[0].get_xlim()
    phase = _phase_handles([s for s in spans if s.t1 > x0 and s.t0 < x1])
    fig.legend(list(uniq.values()) + phase, list(uniq) + [h.get_label() for h in phase],
               loc="outside lower center", ncol=min(8, len(uniq) + len(phase)), fontsize=8, frameon=False)


def _no_data(ax: Any, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=10)


def _message(title: str, text: str, t: np.ndarray, spans: Sequence[Span]) -> Figure:
    """A figure of nothing but why there is nothing to show (and the phases of the run)."""
    fig, axes = _new(1, 1, title)
    ax = axes[0, 0]
    if len(t):
        ax.set_xlim(float(t[0]), float(t[-1]))
    ax.set_yticks([])
    _shade(ax, spans, label_top=True)
    _no_data(ax, text)
    return fig


def _euler_of_quat(q: Quaternion) -> tuple[float, float, float]:
    """pitch, roll, heading (deg) of q_bn, in the convention of :mod:`dov_align_ros.core.rotations`."""
    from ..core.rotations import dcm_to_euler, quat_to_dcm

    p, r, h = dcm_to_euler(quat_to_dcm(np.asarray(q, dtype=float)))
    return math.degrees(p), math.degrees(r), math.degrees(h)


def _dov_share_of_phi(truth: Truth, lat_deg: float | None, reference_q_xyzw: Quaternion | None,
                      heading_estimator: str | None) -> list[float | None]:
    """What a DOV alone makes of the misalignment (arcsec): ``[-xi, eta, phi_U]`` (eq. 60); phi_U is
    ``eta tan L`` for the Kalman heading and core.theory's term for the lsq heading (None when the
    latitude, or for lsq the base attitude, is unknown)."""
    from ..core import theory

    eta, xi = truth.eta_arcsec * ARCSEC, truth.xi_arcsec * ARCSEC
    up: float | None = None
    if lat_deg is not None and math.isfinite(lat_deg):
        lat = math.radians(lat_deg)
        if heading_estimator == "lsq":
            if reference_q_xyzw is not None:
                from ..core.rotations import quat_to_dcm

                C_b_n = quat_to_dcm(np.asarray(reference_q_xyzw, dtype=float))
                up = theory.lsq_heading_misalignment_from_dov(C_b_n, eta, xi, lat) / ARCSEC
        else:
            up = theory.heading_change_from_dov(eta, lat) / ARCSEC
    return [-truth.xi_arcsec, truth.eta_arcsec, up]


def _two_column(fig_title: str, rows: Sequence[str], t: np.ndarray, spans: Sequence[Span],
                draw: Callable[[Any, int], tuple[list[np.ndarray], list[float]]]) -> Figure:
    """Rows of panels: the whole run on the left, the fine alignment on its own scale on the right
    (when there is one); ``draw(ax, row)`` plots a row and returns its curves and truth levels."""
    window = _fine_window(spans)
    cols = 2 if window is not None else 1
    fig, axes = _new(len(rows), cols, fig_title)
    for r, label in enumerate(rows):
        for c in range(cols):
            ax = axes[r, c]
            curves, levels = draw(ax, r)
            if c == 1 and window is not None:
                ax.set_xlim(*window)
                _zoom_y(ax, t, window[0], window[1], curves, levels)
            elif len(t):
                ax.set_xlim(float(t[0]), float(t[-1]))
            _shade(ax, spans, label_top=(r == 0))
            ax.set_ylabel(label)
    axes[0, 0].set_title("whole run", fontsize=9)
    if cols == 2:
        axes[0, 1].set_title("fine alignment, own scale", fontsize=9)
    _legend(fig, axes, spans)
    return fig


def _attitude(pts: Sequence[HistoryPoint], t: np.ndarray, spans: Sequence[Span],
              reference_q_xyzw: Quaternion | None, share: Sequence[float | None], suffix: str) -> Figure:
    from ..core.rotations import dcm_to_euler, quat_to_dcm, rotvec_to_dcm

    est = np.array([[p.result.pitch_deg, p.result.roll_deg, p.result.heading_deg] for p in pts], dtype=float)
    est = est.reshape(-1, 3)
    names = ("pitch", "roll", "heading")
    expected = None
    if reference_q_xyzw is not None:
        base, what = np.array(_euler_of_quat(reference_q_xyzw), dtype=float), "reference"
        if all(v is not None for v in share):  # C_b^n' = (I - [phi x]) C_b^n with phi the DOV's share
            phi = np.array([float(v) for v in share if v is not None]) * ARCSEC
            C = rotvec_to_dcm(-phi) @ quat_to_dcm(np.asarray(reference_q_xyzw, dtype=float))
            expected = np.degrees(np.array(dcm_to_euler(C)))
    else:  # no reference: against the final estimate, so that arcseconds still show
        finite = np.isfinite(est).all(axis=1)
        base = est[finite][-1] if finite.any() else np.zeros(3)
        what = "final estimate"

    def wrap_arcsec(d: np.ndarray) -> np.ndarray:
        d = np.array(d, dtype=float)
        d[..., 2] = (d[..., 2] + 180.0) % 360.0 - 180.0  # heading across north
        return d * 3600.0

    diff = wrap_arcsec(est - base)
    sig_up = _arr(pts, lambda r: r.attitude_sigma_rad, ARCSEC)[:, 2]
    want = None if expected is None else wrap_arcsec(expected - base)
    rows = [f"{n} - {what} (arcsec)" for n in names]
    values = ", ".join(f"{n} {b + 0.0:.6f}" for n, b in zip(names, base))

    def draw(ax: Any, r: int) -> tuple[list[np.ndarray], list[float]]:
        if not np.isfinite(diff[:, r]).any():
            _no_data(ax, "no attitude yet")
            return [], []
        # heading: the filter's phi_U 1-sigma (pitch and roll errors mix phi_E and phi_N: see misalignment)
        band = sig_up if r == 2 else None
        _band(ax, t, diff[:, r], band, "C0", "estimate")
        curves = [diff[:, r]] if band is None else [diff[:, r] - band, diff[:, r] + band]
        if what != "reference":
            return curves, []
        ax.axhline(0.0, color="0.3", lw=1.0, ls="-.", label="reference")
        levels = [0.0]
        if want is not None:
            ax.axhline(float(want[r]), label="truth: the reference + the DOV's share (eq. 60)", **TRUTH_STYLE)
            levels.append(float(want[r]))
        return curves, levels

    return _two_column(f"Base attitude b->n against the {what} ({values} deg)" + suffix, rows, t, spans,
                       draw)


def _misalignment(pts: Sequence[HistoryPoint], t: np.ndarray, spans: Sequence[Span],
                  share: list[float | None], suffix: str) -> Figure:
    phi = _arr(pts, lambda r: r.misalignment_rad, ARCSEC)
    sig = _arr(pts, lambda r: r.attitude_sigma_rad, ARCSEC)
    if not np.isfinite(phi).any():
        return _message("Misalignment" + suffix, "no reference attitude: misalignment not computed", t, spans)
    rows = ("phi_E (arcsec)", "phi_N (arcsec)", "phi_U (arcsec)")

    def draw(ax: Any, r: int) -> tuple[list[np.ndarray], list[float]]:
        _band(ax, t, phi[:, r], sig[:, r], "C3", "estimate, 1-sigma")
        levels: list[float] = []
        level = share[r]
        if level is not None:
            ax.axhline(level, label="truth: the DOV's share (eq. 60)", **TRUTH_STYLE)
            levels.append(level)
        return [phi[:, r] - sig[:, r], phi[:, r] + sig[:, r], phi[:, r]], levels

    return _two_column("Misalignment against the reference" + suffix, rows, t, spans, draw)


def _dov(pts: Sequence[HistoryPoint], t: np.ndarray, spans: Sequence[Span], truth: Truth | None,
         suffix: str) -> Figure:
    est_names = list(dict.fromkeys(n for p in pts for n in p.result.dov))
    if not est_names:
        return _message("Deflection of the vertical" + suffix, "no DOV estimate (no reference attitude?)", t,
                        spans)
    fig, axes = _new(2, 1, "Deflection of the vertical, 1-sigma bands" + suffix)
    components: tuple[tuple[str, Callable[[DovEstimate], tuple[float, float]], float | None], ...] = (
        ("eta (arcsec)", lambda e: (e.eta_rad, e.eta_sigma_rad), None if truth is None else truth.eta_arcsec),
        ("xi (arcsec)", lambda e: (e.xi_rad, e.xi_sigma_rad), None if truth is None else truth.xi_arcsec))
    for ax, (label, component, true_arcsec) in zip(axes[:, 0], components):
        for j, name in enumerate(est_names):
            val = np.full(len(pts), np.nan)
            sig = np.full(len(pts), np.nan)
            for i, p in enumerate(pts):
                est = p.result.dov.get(name)
                if est is not None:
                    v, s = component(est)
                    val[i], sig[i] = v / ARCSEC, s / ARCSEC
            _band(ax, t, val, sig, f"C{j}", f"{name}, 1-sigma")
        if true_arcsec is not None:
            ax.axhline(true_arcsec, label="truth", **TRUTH_STYLE)
        if len(t):
            ax.set_xlim(float(t[0]), float(t[-1]))
        _shade(ax, spans, label_top=ax is axes[0, 0])
        ax.set_ylabel(label)
    _legend(fig, axes, spans)
    return fig


def _bias(pts: Sequence[HistoryPoint], t: np.ndarray, spans: Sequence[Span], value: Vector, sigma: Vector,
          scale: float, unit: str, what: str, true_values: Sequence[float] | None, suffix: str) -> Figure:
    val, sig = _arr(pts, value, scale), _arr(pts, sigma, scale)
    val[~np.isfinite(sig)] = np.nan  # before the filter runs its states are placeholders
    # an axis with a zero prior sigma is not a state of the filter: nothing to plot
    estimated = [k for k in range(3) if np.isfinite(sig[:, k]).any() and np.nanmax(sig[:, k]) > 0.0]
    left_out = [ax for k, ax in enumerate("xyz") if k not in estimated and np.isfinite(sig[:, k]).any()]
    note = f" ({', '.join(left_out)} not estimated: prior 1-sigma 0)" if left_out else ""
    if not estimated:
        return _message(f"{what} estimate" + suffix, "not estimated (no fine alignment)", t, spans)
    fig, axes = _new(len(estimated), 1, f"{what} estimate, 1-sigma band{note}" + suffix)
    window = _fine_window(spans)
    for ax, k in zip(axes[:, 0], estimated):
        _band(ax, t, val[:, k], sig[:, k], "C2", "estimate, 1-sigma")
        if true_values is not None:
            ax.axhline(float(true_values[k]), label="truth: simulated bias", **TRUTH_STYLE)
        s_k = sig[np.isfinite(sig[:, k]), k]
        if s_k.size > 1 and s_k[-1] > 0.95 * s_k[0]:
            ax.text(0.01, 0.03, "1-sigma still at its prior: not observed in this run",
                    transform=ax.transAxes, fontsize=8, color="0.3",
                    bbox={"facecolor": "white", "alpha": 0.8, "lw": 0})
        if window is not None:
            ax.set_xlim(*window)
            levels = [float(true_values[k])] if true_values is not None else []
            _zoom_y(ax, t, window[0], window[1], [val[:, k] - sig[:, k], val[:, k] + sig[:, k]], levels)
        elif len(t):
            ax.set_xlim(float(t[0]), float(t[-1]))
        _shade(ax, spans, label_top=ax is axes[0, 0])
        ax.set_ylabel(f"{'xyz'[k]} ({unit})")
    _legend(fig, axes, spans)
    return fig


def _base_motion(pts: Sequence[HistoryPoint], t: np.ndarray, spans: Sequence[Span], truth: Truth | None,
                 suffix: str) -> Figure:
    """RMS, sway RMS, vibration RMS and peak rotation of the base (arcsec) over the run, the bumps found
    and the truth's where known."""
    keys = (("rms_arcsec", "rotation RMS"), ("sway_rms_arcsec", "sway RMS (1-s means)"),
            ("vibration_rms_arcsec", "vibration RMS (within 1 s)"), ("peak_arcsec", "peak rotation"))
    if not any(p.result.base_motion for p in pts):
        return _message("Base motion" + suffix, "no base-motion figures (the fine alignment did not run)", t,
                        spans)
    last = next(p.result for p in reversed(pts) if p.result.base_motion)
    fig, axes = _new(2, 1, f"Base motion about the reference (model at the end: {last.base_model})" + suffix)
    for row, members in enumerate((keys[:3], keys[3:])):
        ax = axes[row, 0]
        for j, (key, label) in enumerate(members):
            val = np.array([float(p.result.base_motion.get(key, math.nan)) for p in pts])
            ax.plot(t, val, color=f"C{j + 3 * row}", lw=1.2, label=label)
        # the simulator's RMS and peak are over every sample about the reference: the alignment's
        # figures only where no bump moved the base off it for good
        made = (truth.motion or {}).get("bumps", []) if truth is not None else []
        true_key = "rotation_rms_arcsec" if row == 0 else "rotation_peak_arcsec"
        if truth is not None and truth.motion and true_key in truth.motion and not made:
            ax.axhline(float(truth.motion[true_key]), label=f"truth {'RMS' if row == 0 else 'peak'}",
                       **TRUTH_STYLE)
        for b in last.base_motion.get("bumps", []):
            ax.axvline(float(b["time_s"]), color="C3", lw=1.0,
                       label=f"bump found ({float(b['size_arcsec']):.1f}\")")
        for b in made:
            ax.axvline(float(b["time_s"]), label=f"bump made ({float(b['size_arcsec']):.1f}\")",
                       **TRUTH_STYLE)
        if len(t):
            ax.set_xlim(float(t[0]), float(t[-1]))
        _shade(ax, spans, label_top=row == 0)
        ax.set_ylabel("arcsec")
        ax.legend(fontsize=7, loc="upper left")
    phase = _phase_handles(spans)
    fig.legend(phase, [str(h.get_label()) for h in phase], loc="outside lower center", ncol=len(phase),
               fontsize=8, frameon=False)
    return fig


def figures(history: Sequence[HistoryPoint], truth: Truth | None = None,
            reference_q_xyzw: Quaternion | None = None, title: str = "",
            lat_deg: float | None = None) -> dict[str, Figure]:
    """The figures by file name (see the module docstring); ``lat_deg`` (the site) gives the DOV's
    share of phi_U."""
    pts = list(history)
    t = np.array([p.t_s for p in pts], dtype=float)
    spans = _spans(t, [p.result.phase for p in pts])
    suffix = f" - {title}" if title else ""
    heading = next((p.result.heading_estimator for p in reversed(pts) if p.result.heading_estimator), None)
    share: list[float | None] = [None, None, None]
    if truth is not None:
        share = _dov_share_of_phi(truth, lat_deg, reference_q_xyzw, heading)
    return {
        "attitude.png": _attitude(pts, t, spans, reference_q_xyzw, share, suffix),
        "misalignment.png": _misalignment(pts, t, spans, share, suffix),
        "dov.png": _dov(pts, t, spans, truth, suffix),
        "gyro_bias.png": _bias(pts, t, spans, lambda r: r.gyro_bias_rps, lambda r: r.gyro_bias_sigma_rps,
                               DPH, "deg/h", "Gyro drift", truth.gyro_bias_dph if truth else None, suffix),
        "accel_bias.png": _bias(pts, t, spans, lambda r: r.accel_bias_mps2, lambda r: r.accel_bias_sigma_mps2,
                                UG, "ug", "Accelerometer bias", truth.accel_bias_ug if truth else None,
                                suffix),
        "base_motion.png": _base_motion(pts, t, spans, truth, suffix),
    }


def write_plots(history: Sequence[HistoryPoint], out_dir: str | Path, truth: Truth | None = None,
                reference_q_xyzw: Quaternion | None = None, title: str = "",
                lat_deg: float | None = None) -> list[Path]:
    """Write the figures into ``out_dir`` (created if needed); returns their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return [_save(fig, out_dir / name)
            for name, fig in figures(history, truth, reference_q_xyzw, title, lat_deg).items()]


def _save(fig: Figure, path: Path) -> Path:
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, format="png")
    tmp.replace(path)
    return path
