"""One front end for real: each case of issue 15 through alignment_node (live topics, fed from this process)
and through ``dov-align replay`` (a bag of the very same bytes), compared on every number, count and
validity reason (test/parity.py). Each case's replay must also be what the case calls for: a valid, right
result where the rest of the data suffices, the lost seconds counted.

The default run takes one feed per case (rates of 400 to 2,000 messages per stream and second, busy loops
in one case); ``bench/parity_sweep.py`` runs every case under every feed, several times.
"""

from __future__ import annotations

import shutil

import pytest

rclpy = pytest.importorskip("rclpy")

import parity  # noqa: E402
from harness import RosSession, pick_domain  # noqa: E402

pytestmark = pytest.mark.ros
DOMAIN = pick_domain("test_node_parity")
CI_CASES = ["clean under load", "frame_id change", "malformed", "100 zero stamps",
            "turntable sent 2.3 s late", "turntable sent 10 s late", "IMU pause 10 s", "node stopped 5 s",
            "bag loop"]
"""The cases the node's own input path can get wrong (the others are stamp patterns core.ingest decides
alike for any arrival: test_core_ingest.py; all of them in bench/parity_sweep.py)."""


@pytest.fixture(scope="module")
def session():
    s = RosSession(DOMAIN, "test_node_parity")
    yield s
    s.close()


@pytest.fixture(scope="module")
def sim():
    return parity.scenario_sim()


@pytest.mark.parametrize("name", CI_CASES)
def test_node_equals_replay(session, sim, tmp_path, name):
    case = parity.CASES[name]
    msgs = case.messages(sim)
    want = parity.replay_of(msgs, sim.truth, tmp_path / "bag").result
    case.check(want, msgs, sim)
    out = parity.run_node(session, DOMAIN, msgs, sim.truth, case.feed, tmp_path / "node.log",
                          with_imu_data=case.imu_data)
    diffs = parity.compare(out, want)
    assert not diffs, f"{name} ({case.feed.describe()}): node != replay\n" + "\n".join(diffs[:20])
    if case.imu_data:  # every input sample back on imu/data, each with its own bytes
        n_in = sum(1 for m in msgs if m.kind == parity.IMU)
        assert len(out.imu_data) == n_in, (len(out.imu_data), n_in)
        assert parity.imu_data_errors(out.imu_data, msgs) == []
    shutil.rmtree(tmp_path / "bag", ignore_errors=True)


def test_compare_sees_every_kind_of_difference(sim, tmp_path):
    """The harness itself: what the node would publish for one result, compared with another result (a
    count, a reason, a number apart), is reported; compared with itself, nothing is."""
    from dov_align_ros.ros.diagnostics import NodeFacts, build_status, level_value, status_values
    from dov_align_ros.ros.outputs import output_messages

    clean = parity.replay_of(parity.scenario_messages(sim), sim.truth, tmp_path / "a").result
    other = parity.replay_of(parity.CASES["malformed"].messages(sim), sim.truth, tmp_path / "b").result
    framed = parity.replay_of(parity.CASES["frame_id change"].messages(sim), sim.truth, tmp_path / "c").result

    def published(res):
        st = build_status(res, NodeFacts(name="/alignment_node", site="x", reference="topic"))
        msgs = output_messages(res, None, "enu", "imu_link")
        topics = {t: msgs[t] for t in parity.OUTPUT_TOPICS if t in msgs}
        return parity.NodeOutcome(level_value(st.level), st.message, status_values(st), topics)

    assert parity.compare(published(clean), clean) == []
    diffs = parity.compare(published(other), clean)
    assert any("'rejected malformed'" in d for d in diffs) and any("alignment/dov.x" in d for d in diffs)
    diffs = parity.compare(published(framed), clean)
    assert any(d.startswith("message:") for d in diffs) and any(d.startswith("level:") for d in diffs)
