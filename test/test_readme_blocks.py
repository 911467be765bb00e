"""Every ROS 2 command block of the README and of docs/user-guide.md, run as written (issue 17): each
reaches ``done`` with the right DOV and finishes by itself; the blocks that start the aligner before the
simulator lose no sample.

A block runs as one terminal would run it, line after line (``bash`` with job control, as an interactive
shell has it: a trailing ``&`` puts a node in the background, ``kill -INT %1`` is its Ctrl-C), in the
folder the page says (the repository; for the real-install block a workspace whose
``src/dov_align_ros`` is this repository), with the venv's ``ros2`` CLI (../shared/ros2cli) and
executables on PATH, LOCALHOST discovery and a domain of its own. The install block itself (rosdep,
colcon, /opt/ros) is the one block not run here.
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from harness import REPO_DIR, RosSession, pick_domain, ros_env  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]
README = REPO_DIR / "README.md"
USER_GUIDE = REPO_DIR / "docs" / "user-guide.md"
PAGES = (README, USER_GUIDE)
NODE_COMMANDS = ("ros2 ", "alignment_node ", "imu_sim_node ")
TRUTH = (5.0, 18.0)  # config/sim_table1.yaml
SAMPLES = 36000  # its 360 s at 100 Hz
_CONSUMER = re.compile(r'DOV eta (-?[\d.]+)" \+- ([\d.]+)", xi (-?[\d.]+)" \+- ([\d.]+)"')


def readme_blocks(page: Path) -> tuple[list[str], list[str]]:
    """(ROS 2 blocks to run, install blocks) of one page, in order."""
    run, install = [], []
    for block in re.findall(r"```sh\n(.*?)```", page.read_text(encoding="utf-8"), re.S):
        lines = [ln.strip() for ln in block.splitlines()]
        if any("colcon build" in ln for ln in lines):
            install.append(block)
        elif any(ln.startswith(NODE_COMMANDS) for ln in lines):
            run.append(block)
    return run, install


BLOCKS = {page.name: readme_blocks(page) for page in PAGES}
RUN = [b for run, _ in BLOCKS.values() for b in run]
INSTALL = [b for _, install in BLOCKS.values() for b in install]


def _starts(blocks: list[str], prefix: str) -> int:
    return sum(b.lstrip().startswith(prefix) for b in blocks)


def test_the_readme_has_the_blocks_this_test_runs():
    """Every ROS 2 block of both pages is one that a test below runs (none is left unrun)."""
    assert len(RUN) == 4 and len(INSTALL) == 1, (len(RUN), len(INSTALL))
    readme_run, readme_install = BLOCKS["README.md"]
    guide_run, guide_install = BLOCKS["user-guide.md"]
    assert len(readme_run) == 2 and not readme_install, (len(readme_run), len(readme_install))
    assert _starts(readme_run, "alignment_node ") == 1, readme_run
    assert _starts(readme_run, "ros2 launch dov_align_ros demo.launch.py") == 1, readme_run
    assert len(guide_run) == 2 and len(guide_install) == 1, (len(guide_run), len(guide_install))
    assert _starts(guide_run, "ros2 launch dov_align_ros alignment.launch.py") == 1, guide_run
    assert sum("src/dov_align_ros/config/alignment.yaml" in b for b in guide_run) == 1, guide_run


def _run_block(block: str, cwd: Path, domain: int, log: Path, timeout: float = 600.0):
    env = ros_env(domain, {"PATH": f"{Path(sys.prefix) / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}",
                           "RCUTILS_COLORIZED_OUTPUT": "0"})
    with open(log, "w", encoding="utf-8") as fh:
        proc = subprocess.Popen(["bash", "-c", "set -m\n" + block], cwd=cwd, env=env, stdout=fh,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
        try:
            rc = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
            pytest.fail(f"the block did not finish in {timeout:g} s:\n{block}\n{log.read_text()[-4000:]}")
        finally:  # `ros2 topic hz` has no --no-daemon: stop the daemon it started on this domain
            subprocess.run([str(Path(sys.prefix) / "bin" / "ros2"), "daemon", "stop"], env=env,
                           capture_output=True, timeout=60)
    return rc, log.read_text(encoding="utf-8", errors="replace")


def _consumer_dov(out: str) -> tuple[float, float, float, float]:
    m = _CONSUMER.search(out)
    assert m, out[-4000:]
    return tuple(float(v) for v in m.groups())


def _right_dov(eta, s_eta, xi, s_xi) -> None:
    assert abs(eta - TRUTH[0]) < 4 * s_eta + 0.05 and abs(xi - TRUTH[1]) < 4 * s_xi + 0.05, (eta, xi)


def _first_done(session, diags):
    """The values of the first ``done`` status of an alignment_node (any namespace)."""
    with session.lock:
        msgs = list(diags)
    for arr in msgs:
        for st in arr.status:
            values = {kv.key: kv.value for kv in st.values}
            if st.name.endswith("/alignment_node") and values.get("phase") == "done":
                return values
    return None


@pytest.fixture
def watch():
    """A /diagnostics listener on the block's domain (for the sample counts of the first alignment)."""
    from diagnostic_msgs.msg import DiagnosticArray

    sessions = []

    def start(domain: int):
        s = RosSession(domain, "readme_watch")
        sessions.append(s)
        return s, s.collect(DiagnosticArray, "/diagnostics")
    yield start
    for s in sessions:
        s.close()


def test_block_the_nodes(ros2_cli, tmp_path, watch):
    block = next(b for b in RUN if b.lstrip().startswith("alignment_node "))
    domain = pick_domain("test_readme_blocks")
    session, diags = watch(domain)
    rc, out = _run_block(block, REPO_DIR, domain, tmp_path / "nodes.log")
    assert rc == 0 and "Traceback" not in out, out[-4000:]
    _right_dov(*_consumer_dov(out))
    done = _first_done(session, diags)
    assert done is not None and int(done["samples used"]) == SAMPLES, done  # nothing lost
    assert int(done["samples lost"]) == 0 and int(done["imu messages"]) == SAMPLES


def test_block_demo_launch(ros2_cli, tmp_path):
    block = next(b for b in RUN if b.lstrip().startswith("ros2 launch dov_align_ros demo.launch.py"))
    rc, out = _run_block(block, REPO_DIR, pick_domain("test_readme_blocks"), tmp_path / "demo.log")
    assert rc == 0 and "Traceback" not in out and "process has died" not in out, out[-4000:]
    row = re.search(r"eta\s+lsq \(published\)\s+(-?[0-9.]+)\s+([0-9.]+)\s+5\.0000", out)
    assert row, out[-4000:]
    assert abs(float(row.group(1)) - TRUTH[0]) < 4 * float(row.group(2)) + 0.05, row.group(0)
    assert "the monitor printed the result" in out or "monitor-1]: process has finished cleanly" in out


def test_block_aligner_alone_in_a_namespace(ros2_cli, tmp_path):
    block = next(b for b in RUN if b.lstrip().startswith("ros2 launch dov_align_ros alignment.launch.py"))
    rc, out = _run_block(block, REPO_DIR, pick_domain("test_readme_blocks"), tmp_path / "namespace.log")
    assert rc == 0 and "Traceback" not in out, out[-4000:]
    _right_dov(*_consumer_dov(out))
    assert "Double value is: 180.0" in out, out[-4000:]  # ros2 param get
    assert "average rate" in out, out[-4000:]  # ros2 topic hz
    assert "Set parameter successful" in out and "success=True" in out, out[-4000:]
    echoed = re.findall(r"vector:\n\s+x: (\S+)\n\s+y: (\S+)", out)  # the two topic echoes, rad
    assert len(echoed) == 2, out[-4000:]
    for x, y in echoed:
        assert math.isfinite(float(x)) and abs(float(y) / (math.pi / 648000) - TRUTH[1]) < 1.0


def test_block_real_install_loses_no_sample(ros2_cli, tmp_path, watch):
    block = next(b for b in RUN if "src/dov_align_ros/config/alignment.yaml" in b)
    ws = tmp_path / "ws"
    (ws / "src").mkdir(parents=True)
    (ws / "src" / "dov_align_ros").symlink_to(REPO_DIR)
    domain = pick_domain("test_readme_blocks")
    session, diags = watch(domain)
    rc, out = _run_block(block, ws, domain, tmp_path / "install.log", timeout=900.0)
    assert rc == 0 and "Traceback" not in out and "process has died" not in out, out[-4000:]
    _right_dov(*_consumer_dov(out))
    done = _first_done(session, diags)  # the ros2 run aligner's (the demo.launch after it aligns again)
    assert done is not None and int(done["samples used"]) == SAMPLES, done
    assert int(done["samples lost"]) == 0 and int(done["imu messages"]) == SAMPLES
    assert re.search(r"eta\s+lsq \(published\)", out), out[-3000:]  # and the demo at its end ran
