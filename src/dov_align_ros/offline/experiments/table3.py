"""Paper Table 3 / Figs. 14-15: dual-position alignment, five DOV and gravity-anomaly cases.

Table 4 IMU, Section 6.4 timeline (140 s at 0 deg, 180 deg in 10 s, 140 s at 180 deg, back in 10 s,
30 s more), the full 15-state filter of eq. 75 (gravity-disturbance states on: this experiment is about
the gravity disturbance). Every case uses the same noise draw, so the differences between cases are the DOV's
effect alone. Printed per case: final pitch, roll and heading errors beside eq. 60's DOV term (the
horizontal sensor errors taken as modulated out, as the filter estimates them), and the change from
case 5 (no DOV), which isolates the DOV's effect. The gravity anomaly (case 4) should change nothing.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .prediction import attitude_errors_from_phi, dov_misalignment
from .runner import FULL_MODEL_DG_UGAL, PAPER_SETTINGS, load_scenario, run_alignment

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
        r = run_alignment(sc, seed, coarse_s=COARSE_S, reuse_s=COARSE_S, fine_s=sc.time.duration_s,
                          gravity_disturbance_sigma_ugal=FULL_MODEL_DG_UGAL,
                          heading_estimator="kalman", **PAPER_SETTINGS)  # eq. 60 is the paper's filter's
        measured = r.attitude_errors_arcsec()
        # eq. 60 with the horizontal sensor errors modulated out (the filter estimates them): the DOV term
        predicted = attitude_errors_from_phi(r.sim.truth.C_b_n, dov_misalignment(r.sim))
        out["cases"][name] = {
            "eta_arcsec": eta, "xi_arcsec": xi, "dg_mgal": dg,
            "measured_arcsec": dict(zip(("pitch", "roll", "heading"), measured.tolist())),
            "predicted_dov_term_arcsec": dict(zip(("pitch", "roll", "heading"), predicted.tolist())),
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
             "  case  eta   xi    dg  |  measured pitch   roll  heading | eq. 60 DOV term: pitch   roll  "
             "heading | change from case 5: pitch   roll  heading"]
    for name, c in res["cases"].items():
        m, d, ch = (c[k] for k in ("measured_arcsec", "predicted_dov_term_arcsec",
                                    "change_from_case5_arcsec"))
        lines.append(
            f"  {name[-1]:>4} {c['eta_arcsec']:4g} {c['xi_arcsec']:4g} {c['dg_mgal']:4g}  | "
            f"{m['pitch']:14.2f} {m['roll']:6.2f} {m['heading']:8.2f} | {d['pitch']:21.2f} {d['roll']:6.2f} "
            f"{d['heading']:8.2f} | {ch['pitch']:25.2f} {ch['roll']:6.2f} {ch['heading']:8.2f}")
    lines += ["", "  eq. 60's DOV term assumes the horizontal sensor errors modulated out; the change from",
              "  case 5 (same IMU, same noise draw) isolates the DOV's effect, which the heading's noise",
              "  (~30\") hides in the absolute values. Paper: pitch and roll errors follow xi and eta;",
              "  heading follows both; the gravity anomaly (case 4) has no effect."]
    return "\n".join(lines)
