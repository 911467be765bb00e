"""Test session set-up: the source tree is imported (``src/`` first on ``sys.path``), ``support``
(shared helpers) is importable from every test module, this run's block of ROS domain ids is taken
(``harness.domain_base``: ``DOV_ALIGN_TEST_DOMAIN_BASE`` or the first free block) and shown, and the
``ros2_cli`` fixture."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent

# A session started as a background job of a non-interactive shell (``cmd &`` in a script, nohup) runs
# with SIGINT ignored, and every process it starts inherits that: ``ros2 launch`` then never sees the
# SIGINT a test sends it (launch relies on Python's handler; seen as test_ros2_cli's SIGINT test
# timing out in such a run). The tests model processes started from a terminal: default disposition.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
for p in (HERE.parent / "src", HERE):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

ROS2CLI_INSTALLER = HERE.parent.parent / "shared" / "ros2cli" / "install.sh"


def pytest_sessionstart(session) -> None:
    """Take the block of ROS domains before any test module starts a process, and say which it is
    (also under ``-q``)."""
    import harness

    try:
        base = harness.domain_base()
    except RuntimeError as exc:  # a base out of range or held by another run: say so, run nothing
        pytest.exit(str(exc), returncode=4)
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line(f"ROS domains {base}-{base + harness.DOMAIN_BLOCK - 1} "
                            f"({harness.BASE_ENV}={base}; bases safe side by side: "
                            f"{' '.join(map(str, harness.SAFE_BASES))})")


def _ros2_cli_ready(prefix: Path) -> bool:
    if not (prefix / "bin" / "ros2").is_file():
        return False
    r = subprocess.run([sys.executable, "-c", "import launch_ros, ros2cli, ros2launch"], capture_output=True,
                       timeout=120)
    return r.returncode == 0


@pytest.fixture(scope="session")
def ros2_cli() -> Path:
    """The ``ros2`` executable of this venv, installed from ``../shared/ros2cli`` when missing
    (scripts/env.sh normally did it already); skips where neither exists."""
    pytest.importorskip("rclpy")
    prefix = Path(sys.prefix)
    if sys.prefix == sys.base_prefix:
        pytest.skip("not running in a venv: the ros2 CLI is only installed into the project's .venv")
    if not _ros2_cli_ready(prefix):
        if not ROS2CLI_INSTALLER.is_file():
            pytest.skip(f"the ros2 CLI and launch are not in this venv and {ROS2CLI_INSTALLER} is absent "
                        "(clone the repository beside shared/, or install ros2cli/launch_ros yourself)")
        r = subprocess.run(["bash", str(ROS2CLI_INSTALLER), str(prefix)], capture_output=True, text=True,
                           timeout=1200)
        assert r.returncode == 0, f"{ROS2CLI_INSTALLER} failed:\n{r.stderr[-3000:]}"
        assert _ros2_cli_ready(prefix), "ros2 CLI installed but launch_ros/ros2cli do not import"
    return prefix / "bin" / "ros2"
