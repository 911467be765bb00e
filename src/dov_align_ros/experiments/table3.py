"""Paper Table 3 / Figs. 14-15: dual-position alignment, five DOV and gravity-anomaly cases.

Table 4 IMU, Section 6.4 timeline (140 s at 0 deg, 180 deg in 10 s, 140 s at 180 deg, back in 10 s,
30 s more). Every case uses the same noise draw, so the differences between cases are the DOV's
effect alone. Printed per case: final pitch, roll and heading errors beside eq. 60's prediction
(DOV plus the turntable-averaged sensor errors), and the change from case 5 (no DOV) beside the DOV
term of eq. 60. The gravity anomaly (case 4) should change nothing.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .prediction import attitude_errors_from_phi, predicted_misalignment
from .runner import load_scenario, run_alignment

NAME = "table3"
SCENARIO = "sim_dual_position.yaml"
CASES = {  # eta ("), xi ("), dg (mGal): paper Table 3
    "case1": (5.0, -10.0, 0.0),
    "case2": (10.0, -10.0, 0.0),
    "case3": (5.0, -20.0, 0.0),
    "case4": (5.0, -10.0, 50.0),
    "case5": (0.0, 0.0, 0.0),
}
COARSE_S = 120.0
"""Dual-position timeline: coarse alignment over the first position, fine over the whole run."""


def run(runs: int, seed: int, progress) -> dict[str, Any]:
    del runs  # one noise draw, shared by the cases
    out: dict[str, Any] = {"seed": seed, "cases": {}}
    for name, (eta, xi, dg) in CASES.items():
        sc = load_scenario(SCENARIO, {"dov.eta_arcsec": eta, "dov.xi_arcsec": xi,
                                      "gravity.anomaly_mgal": dg})
        duration = sc.time.duration_s
        r = run_alignment(sc, seed, coarse_s=COARSE_S, reuse_s=COARSE_S, fine_s=duration)
        t_fine0 = 0.0
        measured = r.attitude_errors_arcsec()
        C = r.sim.truth.C_b_n
        full = attitude_errors_from_phi(C, predicted_misalignment(r.sim, t_fine0, duration))
        dov_only = attitude_errors_from_phi(C, predicted_misalignment(r.sim, t_fine0, duration,
                                                                      with_sensors=False))
        out["cases"][name] = {
            "eta_arcsec": eta, "xi_arcsec": xi, "dg_mgal": dg,
            "measured_arcsec": dict(zip(("pitch", "roll", "heading"), measured.tolist())),
            "predicted_arcsec": dict(zip(("pitch", "roll", "heading"), full.tolist())),
            "predicted_dov_term_arcsec": dict(zip(("pitch", "roll", "heading"), dov_only.tolist())),
        }
        progress()
    base = np.array(list(out["cases"]["case5"]["measured_arcsec"].values()))
    for c in out["cases"].values():
        m = np.array(list(c["measured_arcsec"].values()))
        c["change_from_case5_arcsec"] = dict(zip(("pitch", "roll", "heading"), (m - base).tolist()))
    return out


def steps(runs: int) -> int:
    return len(CASES)


def report(res: dict[str, Any]) -> str:
    lines = ["Table 3: dual-position alignment, attitude errors (arcsec), Table 4 IMU, one noise draw "
             f"(seed {res['seed']})", "",
             "  case  eta   xi    dg  |  measured pitch  roll  heading |  eq.60 pitch  roll  heading "
             "| change vs case 5: measured (eq.60 DOV term)"]
    for name, c in res["cases"].items():
        m, p, d, ch = (c[k] for k in ("measured_arcsec", "predicted_arcsec", "predicted_dov_term_arcsec",
                                        "change_from_case5_arcsec"))
        lines.append(
            f"  {name[-1]:>4} {c['eta_arcsec']:4g} {c['xi_arcsec']:4g} {c['dg_mgal']:4g}  | "
            f"{m['pitch']:14.2f} {m['roll']:5.2f} {m['heading']:8.2f} | {p['pitch']:11.2f} {p['roll']:5.2f} "
            f"{p['heading']:8.2f} | pitch {ch['pitch']:6.2f} ({d['pitch']:6.2f}) roll {ch['roll']:6.2f} "
            f"({d['roll']:6.2f}) heading {ch['heading']:6.2f} ({d['heading']:6.2f})")
    lines += ["", "  Paper: pitch and roll errors follow xi and eta; heading follows both; the gravity "
              "anomaly (case 4) has no effect."]
    return "\n".join(lines)
