"""The ament layout of the installed package: what `ros2 run dov_align_ros <exe>` resolves.

After `pip install .` (non-editable, as scripts/test.sh does) the ament index in the venv's prefix knows
`dov_align_ros`, `<prefix>/lib/dov_align_ros/{imu_sim_node,alignment_node,dov-align}` are executables,
and share/dov_align_ros holds package.xml and the config files. A colcon build of a copy of the
repository as a clean clone holds it puts the same executables under install/dov_align_ros/lib/dov_align_ros
and the launch files under share/dov_align_ros/launch (skipped when colcon is not installed).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from harness import pick_domain

REPO = Path(__file__).resolve().parents[1]
EXECUTABLES = ("imu_sim_node", "alignment_node", "dov-align")


def _installed_dist():
    from importlib.metadata import PackageNotFoundError, distribution

    try:
        dist = distribution("dov_align_ros")
    except PackageNotFoundError:
        return None
    return dist


@pytest.fixture(scope="module")
def prefix() -> Path:
    dist = _installed_dist()
    if dist is None:
        pytest.skip("dov_align_ros is not pip-installed into this interpreter's prefix "
                    "(scripts/test.sh installs it: pip install --no-deps --no-build-isolation .)")
    direct = dist.read_text("direct_url.json")
    if direct and json.loads(direct).get("dir_info", {}).get("editable"):
        pytest.fail("dov_align_ros is installed editable: the ament layout needs a real install "
                    "(pip install --force-reinstall --no-deps --no-build-isolation .)")
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(
        [sys.prefix] + [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p])
    from ament_index_python.packages import get_package_prefix

    return Path(get_package_prefix("dov_align_ros"))


def _installed_env() -> dict[str, str]:
    """The environment of a user of the install: no source tree on PYTHONPATH."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(pick_domain("test_ament_layout"))
    return env


def test_ament_index_finds_package(prefix):
    from ament_index_python.packages import get_package_share_directory

    assert prefix.resolve() == Path(sys.prefix).resolve()
    share = Path(get_package_share_directory("dov_align_ros"))
    assert (share / "package.xml").is_file()
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "dov_align_ros").is_file()
    want = sorted(p.name for p in (REPO / "config").glob("*.yaml"))
    have = sorted(p.name for p in (share / "config").glob("*.yaml"))
    assert want and set(want) <= set(have), f"installed config {have}, source tree {want}"
    want = sorted(p.name for p in (REPO / "launch").glob("*.launch.py"))
    have = sorted(p.name for p in (share / "launch").glob("*.launch.py"))
    assert {"alignment.launch.py", "demo.launch.py"} <= set(want) and want == have, (want, have)


@pytest.mark.parametrize("exe", EXECUTABLES)
def test_executables_in_lib(prefix, exe):
    path = prefix / "lib" / "dov_align_ros" / exe
    assert path.is_file(), f"{path} missing"
    assert os.access(path, os.X_OK), f"{path} is not executable"


def test_dov_align_help_via_lib(prefix):
    exe = prefix / "lib" / "dov_align_ros" / "dov-align"
    r = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=60, env=_installed_env())
    assert r.returncode == 0, r.stderr
    for word in ("simulate", "replay"):
        assert word in r.stdout


@pytest.mark.ros  # the nodes start (rclpy) before they refuse the value
@pytest.mark.parametrize("exe, arg, name", [
    ("alignment_node", "coarse_s:=1.0", "coarse_s"),
    ("imu_sim_node", "speed_factor:=500.0", "speed_factor"),
])
def test_node_executables_start_and_refuse_bad_values(prefix, exe, arg, name):
    """The installed nodes import and run: a bad parameter gives one line naming it and status 2."""
    path = prefix / "lib" / "dov_align_ros" / exe
    r = subprocess.run([str(path), "--ros-args", "-p", arg], capture_output=True, text=True, timeout=60,
                       env=_installed_env())
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = [line for line in r.stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and name in lines[0], r.stderr


def _colcon() -> list[str] | None:
    exe = shutil.which("colcon", path=os.pathsep.join([str(Path(sys.executable).parent),
                                                       os.environ.get("PATH", "")]))
    if exe:
        return [exe]
    try:
        import colcon_core  # noqa: F401
    except ImportError:
        return None
    return [sys.executable, "-c", "import sys; from colcon_core.command import main; sys.exit(main())"]


def _clean_clone(dest: Path) -> None:
    """What a fresh clone holds: the files git tracks plus new ones it does not ignore, as they are in
    the working tree now (so uncommitted edits are built too); no venv, no build output, no caches.
    Without git: a copy of the tree without those."""
    r = subprocess.run(["git", "-C", str(REPO), "ls-files", "-z", "--cached", "--others",
                        "--exclude-standard"],
                       capture_output=True, timeout=60) if shutil.which("git") else None
    if r is None or r.returncode != 0:
        ignore = shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "__pycache__",
                                        "*.egg-info", ".pytest_cache", ".ruff_cache", ".mypy_cache", "out")
        shutil.copytree(REPO, dest, ignore=ignore, symlinks=True)
        return
    for rel in sorted(set(r.stdout.decode().split("\0")) - {""}):
        src = REPO / rel
        if not src.exists() and not src.is_symlink():
            continue  # deleted in the working tree
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dest / rel, follow_symlinks=False)
    assert not (dest / ".venv").exists() and (dest / "setup.py").is_file()


@pytest.mark.slow
def test_colcon_build(tmp_path):
    cmd = _colcon()
    if cmd is None:
        pytest.skip("colcon is not installed (colcon-core + colcon-ros are in the test extras; "
                    "pip install -e '.[test]' or scripts/test.sh on a fresh venv)")
    src = tmp_path / "src" / "dov_align_ros"
    _clean_clone(src)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    r = subprocess.run(cmd + ["build", "--base-paths", str(tmp_path / "src"),
                              "--build-base", str(tmp_path / "build"),
                              "--install-base", str(tmp_path / "install")],
                       cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, f"colcon build failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    lib = tmp_path / "install" / "dov_align_ros" / "lib" / "dov_align_ros"
    for exe in EXECUTABLES:
        assert (lib / exe).is_file(), f"{lib / exe} missing; lib has {sorted(p.name for p in lib.glob('*'))}"
    share = tmp_path / "install" / "dov_align_ros" / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "dov_align_ros").is_file()
    assert (share / "dov_align_ros" / "package.xml").is_file()
    launch = sorted(p.name for p in (share / "dov_align_ros" / "launch").glob("*.launch.py"))
    assert launch == ["alignment.launch.py", "demo.launch.py"], launch
    # What `source install/setup.sh; ros2 run dov_align_ros dov-align --help` does.
    pkg_prefix = tmp_path / "install" / "dov_align_ros"
    site = next(pkg_prefix.glob("lib/python3*/site-packages"))
    env.update(AMENT_PREFIX_PATH=str(pkg_prefix), PYTHONPATH=str(site))
    code = "from ament_index_python.packages import get_package_prefix as p; print(p('dov_align_ros'))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 0 and Path(r.stdout.strip()) == pkg_prefix, r.stderr
    r = subprocess.run([str(lib / "dov-align"), "--help"], capture_output=True, text=True, env=env,
                       timeout=60)
    assert r.returncode == 0 and "replay" in r.stdout, r.stderr
