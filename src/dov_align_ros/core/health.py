"""Validity of a result: every integrity check, with its threshold and why.

:func:`judge` is a pure function: it reads a result and the evidence and returns a :class:`Verdict`;
:func:`assess` writes that verdict into the result (the one that changes its argument).

A number the project reports is right within its 1-sigma or marked invalid. The checks:

========================  ==========================================================  =====================
check                     fails when                                                  spoils
========================  ==========================================================  =====================
coverage: lost            IMU samples missing from the stamp period or without a      everything
                          turntable angle > 50 %
coverage: rejected        rejected samples (outliers, non-finite, ...) > 5 %         everything
IMU frame                 ``frame_id`` changed during the alignment (two sensors?)    everything
gyro vs encoder           a turning window fails :mod:`.checks` (held, stale, absent  lsq (any window);
                          or wrong encoder, a turning table reported static)          kalman (last 60 s)
lsq residuals             low-frequency variance > 9x the configured white noise      lsq
                          (10-s Hann batch means, core.tapered_sums; chi-square per
                          dof on runs too short for 8 batches)
Kalman innovations        mean NIS per dof > :data:`NIS_LIMIT`                         kalman
agreement                 kalman differs from a sound lsq by > 4 combined sigma       kalman
gap bridging              the base's motion across bridged gaps (:mod:`.gap_bridge`)  kalman
                          turns the attitude by more than the Kalman DOV's 1-sigma
                          and twice the gyro noise's share, or the velocity by more
                          than twice the accelerometer noise's share
finite                    a non-finite attitude or DOV                                that estimate
========================  ==========================================================  =====================

The agreement check blames the Kalman estimate: the lsq estimate's model is tested sample by sample by
its residuals and the gyro/encoder check, the Kalman filter's only through its innovations. Measured:
after 20 s of fine alignment over less than a revolution the filter reported xi 31.6" +- 1.1" for a
truth of 18" (the x/y accelerometer biases not yet modulated out, the covariance over-confident), lsq
18.6" +- 0.4".

Residuals between 1 and 9 times the configured variance at low frequency do not invalidate the lsq
DOV; they widen its 1-sigma by the square root of the ratio (done in the pipeline). Vibration is
hundreds of times the white noise per sample and averages out: it raises the chi-square, not the
low-frequency ratio, and spoils nothing. The attitude (and misalignment) comes from the
Kalman filter (or the coarse alignment before it): it is valid when the Kalman estimator is sound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .checks import GyroEncoderSummary
from .enums import Phase
from .gap_bridge import BridgeSummary
from .ingest import Counts
from .result import AlignmentResult

__all__ = [
    "ERROR", "OK", "WARN", "AGREE_SIGMAS", "Evidence", "KALMAN_ENCODER_SPAN_S", "LOST_LIMIT",
    "LSQ_CHI2_LIMIT", "NIS_LIMIT", "PREFERENCE", "REJECTED_LIMIT", "Verdict", "assess", "judge",
    "status_level",
]

LOST_LIMIT = 0.5
REJECTED_LIMIT = 0.05
LSQ_CHI2_LIMIT = 9.0
NIS_LIMIT = 25.0
AGREE_SIGMAS = 4.0
KALMAN_ENCODER_SPAN_S = 60.0
BRIDGE_NOISE_FACTOR = 2.0
"""A bridging error from the base's motion counts only beyond this many times what the gyro noise gives
(the empirical RMS of a few seconds of windows scatters by tens of percent about the noise)."""
PREFERENCE = {"best": ("lsq", "kalman"), "kalman": ("kalman", "lsq"), "lsq": ("lsq", "kalman")}


@dataclass
class Evidence:
    """What the checks saw, beside the result itself: the counts of the alignment and the gyro/encoder
    windows."""

    counts: Counts
    gyro_encoder: GyroEncoderSummary
    window_end_s: float  # end of the last gyro/encoder window, s
    global_extra: list[str] = field(default_factory=list)
    bridging: BridgeSummary = field(default_factory=BridgeSummary)  # the gaps the strapdown bridged


@dataclass(frozen=True)
class Verdict:
    """What the checks decide for a result: its validity, the reasons, the spoiled estimators and the
    published DOV estimator (the sound one first in the preference order, None when none is)."""

    valid: bool
    attitude_valid: bool
    invalid_reasons: list[str]
    estimator_reasons: dict[str, list[str]]
    dov_primary: str | None

    def apply_to(self, res: AlignmentResult) -> None:
        """Write the verdict into ``res`` (``valid``, ``attitude_valid``, ``invalid_reasons``,
        ``estimator_reasons``, ``dov_primary``)."""
        res.valid = self.valid
        res.attitude_valid = self.attitude_valid
        res.invalid_reasons = list(self.invalid_reasons)
        res.estimator_reasons = {k: list(v) for k, v in self.estimator_reasons.items()}
        res.dov_primary = self.dov_primary


def assess(res: AlignmentResult, ev: Evidence, dov_estimator: str = "best") -> None:
    """Judge ``res`` (:func:`judge`) and write the verdict into it, in place: ``res.valid``,
    ``res.attitude_valid``, ``res.invalid_reasons``, ``res.estimator_reasons`` and ``res.dov_primary``
    (chosen among the sound estimators)."""
    judge(res, ev, dov_estimator).apply_to(res)


def judge(res: AlignmentResult, ev: Evidence, dov_estimator: str = "best") -> Verdict:
    """The verdict of every check on ``res`` and ``ev``; reads them, changes neither."""
    glob: list[str] = list(ev.global_extra)
    c = ev.counts
    missing = c.lost + c.uncovered
    total = c.used + missing
    if total and missing / total > LOST_LIMIT:
        what = f"{c.lost} lost" + (f", {c.uncovered} without a turntable angle" if c.uncovered else "")
        glob.append(f"{missing} of {total} samples missing ({what}; limit {LOST_LIMIT:.0%})")
    seen = c.used + c.rejected
    if seen and c.rejected / seen > REJECTED_LIMIT:
        glob.append(f"{c.rejected} of {seen} samples rejected (limit {REJECTED_LIMIT:.0%})")
    if c.frame_changes:
        glob.append(f"IMU frame_id changed {c.frame_changes} time(s): samples of more than one sensor?")

    spoiled: dict[str, list[str]] = {}

    def spoil(name: str, why: str) -> None:
        spoiled.setdefault(name, []).append(why)

    ge = ev.gyro_encoder
    if ge.bad_turning:
        why = (f"gyro and encoder disagree in {ge.bad_turning} turning window(s) (worst "
               f"{math.degrees(ge.worst_residual_rps):.4g} deg/s): encoder angle missing, held, stale "
               "or wrong")
        spoil("lsq", why)
        if ge.last_bad_s is not None and ge.last_bad_s >= ev.window_end_s - KALMAN_ENCODER_SPAN_S:
            spoil("kalman", why + " in the last minute")
    if math.isfinite(res.lsq_lf_ratio):
        if res.lsq_lf_ratio > LSQ_CHI2_LIMIT:
            spoil("lsq", f"lsq residuals {math.sqrt(res.lsq_lf_ratio):.1f}x the accelerometer noise at "
                         f"low frequency (10-s batch means; limit {math.sqrt(LSQ_CHI2_LIMIT):.0f}x): a model "
                         "error or motion of the base that does not average out")
    elif math.isfinite(res.lsq_chi2_dof) and res.lsq_chi2_dof > LSQ_CHI2_LIMIT:
        spoil("lsq", f"lsq residuals {math.sqrt(res.lsq_chi2_dof):.1f}x the accelerometer noise "
                     f"(limit {math.sqrt(LSQ_CHI2_LIMIT):.0f}x)")
    if math.isfinite(res.kalman_nis) and res.kalman_nis > NIS_LIMIT:
        spoil("kalman", f"Kalman innovations inconsistent (NIS per dof {res.kalman_nis:.1f}, "
                        f"limit {NIS_LIMIT:g})")
    br = ev.bridging
    k = res.dov.get("kalman")
    if br.gaps and k is not None:
        lim = max(min(k.eta_sigma_rad, k.xi_sigma_rad), BRIDGE_NOISE_FACTOR * br.noise_rad)
        if br.motion_rad > lim:
            spoil("kalman", f"{br.gaps} gap(s) bridged while the base moved: the strapdown's attitude across "
                            f"them is uncertain by {math.degrees(br.motion_rad) * 3600:.2f}\" (limit "
                            f"{math.degrees(lim) * 3600:.2f}\", the 1-sigma or twice the gyro noise's share)")
        if br.velocity_mps > BRIDGE_NOISE_FACTOR * br.velocity_noise_mps:
            spoil("kalman", f"{br.gaps} gap(s) bridged while the base accelerated: the velocity across "
                            f"them is uncertain by {br.velocity_mps * 1e3:.3g} mm/s (limit "
                            f"{BRIDGE_NOISE_FACTOR * br.velocity_noise_mps * 1e3:.3g} mm/s, twice the "
                            "accelerometer noise's share)")
    for name, est in res.dov.items():
        if not all(map(math.isfinite, (est.eta_rad, est.xi_rad, est.eta_sigma_rad, est.xi_sigma_rad))):
            spoil(name, "non-finite estimate")
    k, q = res.dov.get("kalman"), res.dov.get("lsq")
    if k is not None and q is not None and "kalman" not in spoiled and "lsq" not in spoiled:
        for comp, a, b, sa, sb in (("eta", k.eta_rad, q.eta_rad, k.eta_sigma_rad, q.eta_sigma_rad),
                                   ("xi", k.xi_rad, q.xi_rad, k.xi_sigma_rad, q.xi_sigma_rad)):
            lim = AGREE_SIGMAS * math.hypot(sa, sb)
            if abs(a - b) > lim:
                spoil("kalman", f"{comp} differs from the lsq estimate by "
                                f"{math.degrees(abs(a - b)) * 3600:.2f}\" (> {AGREE_SIGMAS:g} combined "
                                f"sigma, {math.degrees(lim) * 3600:.2f}\")")

    dov_primary = next((n for n in PREFERENCE[dov_estimator] if n in res.dov and n not in spoiled), None)
    attitude_ok = res.q_bn_xyzw is not None and all(map(math.isfinite, res.q_bn_xyzw)) \
        and "kalman" not in spoiled
    if res.heading_estimator == "lsq":  # the heading from the x/y gyros over the encoder angle
        attitude_ok = attitude_ok and not ge.bad_turning and not (
            math.isfinite(res.heading_lsq_chi2_dof) and res.heading_lsq_chi2_dof > LSQ_CHI2_LIMIT)
    reasons = list(glob)
    if res.q_bn_xyzw is None:
        reasons.append("no attitude yet")
    blamed = PREFERENCE[dov_estimator] if res.dov else ("kalman",)
    if (res.dov and dov_primary is None) or (not res.dov and "kalman" in spoiled):
        for name in blamed:
            for why in spoiled.get(name, []):
                text = f"{name}: {why}"
                if text not in reasons:
                    reasons.append(text)
    return Verdict(valid=not reasons, attitude_valid=attitude_ok and not glob, invalid_reasons=reasons,
                   estimator_reasons=spoiled, dov_primary=dov_primary)


OK = 0
WARN = 1
ERROR = 2


def status_level(res: AlignmentResult) -> tuple[int, str]:
    """The diagnostics policy: (level, message) for a result.

    ERROR whenever the result from the fine alignment on is invalid (and for as long as the latched
    result stays invalid); WARN while waiting or in the coarse alignment, and when one estimator is
    spoiled while the published one is sound (the message names both); OK otherwise.
    """
    phase = str(res.phase)
    if not res.valid and phase in (Phase.FINE, Phase.DONE):
        return ERROR, f"{phase}: INVALID: " + "; ".join(res.invalid_reasons)
    spoiled = "; ".join(f"{n} spoiled: {'; '.join(w)}" for n, w in res.estimator_reasons.items())
    if phase in (Phase.WAITING, Phase.COARSE):
        return WARN, phase + (f" ({spoiled})" if spoiled else "")
    if spoiled:
        return WARN, f"{phase}: published {res.dov_primary}; {spoiled}"
    return OK, phase
