"""The pipeline's seams (issue 16): phases and stamp actions are enums that read as the words the outside
has always seen, result() and health.judge() change nothing, and every error is under one root.

The numbers themselves are tested elsewhere (test_core_pipeline.py); here a run is the 30 s rotating
Table 1 simulation with a short coarse/fine alignment."""

from __future__ import annotations

import copy
import json
import pickle

import numpy as np
import pytest

from dov_align_ros.core import cdr
from dov_align_ros.core.checks import GyroEncoderSummary
from dov_align_ros.core.enums import Phase, StampAction
from dov_align_ros.core.errors import DovAlignError
from dov_align_ros.core.health import Evidence, Verdict, assess, judge
from dov_align_ros.core.ingest import StampSequence
from dov_align_ros.core.pipeline import AlignmentPipeline
from test_core_pipeline import SHORT_ROTATION, align_cfg, simulate


@pytest.fixture(scope="module")
def short_run():
    sim, blk = simulate(SHORT_ROTATION)
    cfg = align_cfg(sim, coarse_s=10.0, reuse_s=5.0, fine_s=15.0, encoder_calibration=True)
    return sim, blk, cfg


def _pipeline(sim, cfg):
    p = AlignmentPipeline(cfg)
    p.set_reference(sim.truth.q_bn_xyzw)
    return p


# Caches of pure functions, filled on first use by whoever asks first (the result included): the motion
# memo here, and the base tracker's per-second rotation vectors and bump list (core.base_reference).
REFERENCE_CACHES = ("_bumps", "_bumps_at", "_bump_limit", "_rv_cache", "_steps")


def _state_bytes(p: AlignmentPipeline) -> bytes:
    """Everything the alignment holds but its caches."""
    st = copy.deepcopy(p.state)
    st.motion_memo = None
    for name in REFERENCE_CACHES:
        assert hasattr(st.moving.reference_sums, name), name
        setattr(st.moving.reference_sums, name, None)
    return pickle.dumps(st)


def test_phase_and_action_enums_read_as_their_words():
    assert [str(p) for p in Phase] == ["waiting", "coarse", "fine", "done"]
    assert Phase.FINE == "fine" and f"{Phase.DONE:>5s}" == " done" and Phase("coarse") is Phase.COARSE
    assert json.dumps({"phase": Phase.DONE}) == '{"phase": "done"}'
    assert [p.aligning for p in Phase] == [False, True, True, False]
    assert [str(a) for a in StampAction] == ["accept", "reject", "gap", "epoch", "pending"]
    seq = StampSequence(max_gap_ns=20_000_000)
    action, items, _ = seq.offer(100, "a")
    assert action is StampAction.ACCEPT and action == "accept" and items == ["a"]
    assert seq.offer(100, "b")[0] is StampAction.REJECT


def test_pipeline_phases_are_enum_members(short_run):
    sim, blk, cfg = short_run
    p = _pipeline(sim, cfg)
    seen = [p.phase]
    for a in range(0, len(blk), 250):
        p.push(blk.stamp_ns[a:a + 250], blk.omega_p[a:a + 250], blk.f_p[a:a + 250], blk.theta[a:a + 250])
        if p.phase is not seen[-1]:
            seen.append(p.phase)
    assert seen == [Phase.WAITING, Phase.COARSE, Phase.FINE, Phase.DONE] or seen == [
        Phase.COARSE, Phase.FINE, Phase.DONE]
    res = p.result()
    assert res.phase is Phase.DONE and res.to_json_dict()["phase"] == "done"
    assert json.loads(json.dumps(res.to_json_dict()))["phase"] == "done"


def test_result_reads_the_state_and_changes_nothing(short_run):
    """result() at any moment leaves every part of the alignment's state as it was, and a run read after
    every block ends with the same numbers, bit for bit, as one never read."""
    sim, blk, cfg = short_run
    quiet, read = _pipeline(sim, cfg), _pipeline(sim, cfg)
    phases = set()
    for a in range(0, len(blk), 137):
        sl = slice(a, a + 137)
        for p in (quiet, read):
            p.push(blk.stamp_ns[sl], blk.omega_p[sl], blk.f_p[sl], blk.theta[sl])
        before = _state_bytes(read)
        res = read.result()
        phases.add(res.phase)
        assert _state_bytes(read) == before, f"result() changed the state in phase {res.phase}"
    assert phases >= {Phase.COARSE, Phase.FINE, Phase.DONE}
    a, b = quiet.finish(), read.finish()
    assert json.dumps(a.to_json_dict(), sort_keys=True) == json.dumps(b.to_json_dict(), sort_keys=True)
    np.testing.assert_array_equal(a.covariance, b.covariance)
    # Once done, result() is the frozen final result with the pipeline's counts, not a rebuilt one.
    assert read.result() is b and b.stats is read.stats


def test_judge_is_pure_and_assess_writes_its_verdict(short_run):
    sim, blk, cfg = short_run
    p = _pipeline(sim, cfg)
    n = len(blk) // 2  # mid-run: in the fine alignment, both estimators present
    p.push(blk.stamp_ns[:n], blk.omega_p[:n], blk.f_p[:n], blk.theta[:n])
    res = p.result()
    assert res.phase is Phase.FINE and set(res.dov) == {"kalman", "lsq"}
    # Evidence of a bad turntable in the last minute: spoils both estimators, the result is invalid.
    ge = GyroEncoderSummary()
    ge.windows, ge.bad, ge.bad_turning, ge.worst_residual_rps, ge.last_bad_s = 10, 3, 3, 0.01, 10.0
    ev = Evidence(copy.deepcopy(res.stats), ge, window_end_s=12.0, global_extra=["extra reason"])
    before = pickle.dumps((res, ev))
    verdict = judge(res, ev, "best")
    assert pickle.dumps((res, ev)) == before, "judge changed its arguments"
    assert isinstance(verdict, Verdict) and not verdict.valid and not verdict.attitude_valid
    assert set(verdict.estimator_reasons) == {"lsq", "kalman"} and verdict.dov_primary is None
    assert verdict.invalid_reasons[0] == "extra reason"
    assess(res, ev, "best")
    assert (res.valid, res.attitude_valid, res.invalid_reasons, res.estimator_reasons, res.dov_primary) == (
        verdict.valid, verdict.attitude_valid, verdict.invalid_reasons, verdict.estimator_reasons,
        verdict.dov_primary)
    # The verdict's lists are its own: changing the result's does not change it.
    res.invalid_reasons.append("x")
    assert "x" not in verdict.invalid_reasons
    # Sound turntable evidence: lsq is not spoiled and is published (the preference of "best").
    ok = judge(res, Evidence(copy.deepcopy(res.stats), GyroEncoderSummary(), window_end_s=12.0), "best")
    sound = [n for n in ("lsq", "kalman") if n not in ok.estimator_reasons]
    assert "lsq" in sound and ok.dov_primary == sound[0]


def test_cdr_error_is_under_the_one_root():
    assert issubclass(cdr.CdrError, DovAlignError) and issubclass(cdr.CdrError, ValueError)
    with pytest.raises(DovAlignError):
        cdr.decode_imu(b"\x00\x01\x00\x00" + b"\x00" * 8)
