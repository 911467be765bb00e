"""Every user error of ``dov-align replay``/``simulate``: exit status 2, exactly one line on stderr
(``dov-align: error: ...``, no traceback), and no JSON file left behind.

The real process is what is tested here (its exit status, everything it writes on stderr, logging and
warnings at import included): every case runs with ``dov-align`` in a process of its own (marked slow:
about 1 s each for the interpreter and the imports), and in this process (``main()``, for
``scripts/test.sh --quick``)."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from dov_align_ros.offline import messages as m
from dov_align_ros.offline.writer import LATCHED, BagWriter, write_simulation
from support import damage_storage, run_cli, run_cli_process, short_sim

_RUN = {"cli": run_cli_process}


@pytest.fixture(autouse=True, params=["in_process", pytest.param("process", marks=pytest.mark.slow)])
def runner(request, monkeypatch):
    """Each test twice: ``dov-align`` called in this process, and as a process of its own."""
    monkeypatch.setitem(_RUN, "cli", run_cli if request.param == "in_process" else run_cli_process)


def cli(*args: object) -> subprocess.CompletedProcess:
    return _RUN["cli"](*args)


def tiny_sim():
    """12 s: 2 s still, then 90 deg in 10 s."""
    return short_sim(duration_s=12.0, rest_s=2.0, move_deg=90.0, move_s=10.0)


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("good")
    for storage in ("sqlite3", "mcap"):
        write_simulation(tiny_sim(), tmp / storage, storage, progress=False)
    return tmp


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _storage_file(bag: Path) -> Path:
    return next(p for p in bag.iterdir() if p.suffix in (".db3", ".mcap"))


def assert_one_line_error(proc: subprocess.CompletedProcess, *needles: str) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("dov-align: error: "), lines[0]
    assert "Traceback" not in proc.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def replay_fails(bag: Path, tmp: Path, *extra: str, needles: tuple[str, ...] = ()) -> str:
    js = tmp / "out.json"
    plots = tmp / "plots"
    site = ("--latitude", "34", "--longitude", "108")
    proc = cli("replay", bag, "--json", js, "--plot", plots, *site, *extra)
    line = assert_one_line_error(proc, *needles)
    assert not js.exists(), "no JSON may be left behind"
    assert not [p for p in tmp.iterdir() if p.name.startswith(".out.json")], "no temporary file either"
    assert not plots.exists() or not any(plots.iterdir())
    return line


# ------------------------------------------------------------------------------------------------
def test_missing_path(tmp_path):
    replay_fails(tmp_path / "nope", tmp_path, needles=("does not exist",))


def test_folder_that_is_not_a_bag(tmp_path):
    (tmp_path / "empty").mkdir()
    replay_fails(tmp_path / "empty", tmp_path, needles=("not a rosbag2",))


def test_broken_metadata(good, tmp_path):
    bag = _copy(good / "mcap", tmp_path / "bag")
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    replay_fails(bag, tmp_path, needles=("metadata",))


def test_missing_storage_file(good, tmp_path):
    bag = _copy(good / "sqlite3", tmp_path / "bag")
    _storage_file(bag).unlink()
    replay_fails(bag, tmp_path, needles=("missing",))


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
@pytest.mark.parametrize("damage", ["truncate_half", "truncate_tail", "garble_middle", "garble_head",
                                    "empty"])
def test_corrupt_and_truncated_storage(good, tmp_path, storage, damage):
    bag = _copy(good / storage, tmp_path / "bag")
    damage_storage(_storage_file(bag), damage)
    replay_fails(bag, tmp_path, needles=("bag",))


def test_no_imu_topic(tmp_path):
    bag_path = tmp_path / "noimu"
    with BagWriter(bag_path, "mcap") as bag:
        bag.add_topic("/fix", m.NAVSATFIX, LATCHED)
        bag.write("/fix", 1, m.navsatfix_msg(1, 34.0, 108.0, 0.0))
    replay_fails(bag_path, tmp_path, needles=("no IMU topic", "sensor_msgs/msg/Imu"))


def test_named_topic_of_the_wrong_type(good, tmp_path):
    replay_fails(good / "sqlite3", tmp_path, "--imu-topic", "/fix",
                 needles=("/fix", "sensor_msgs/msg/NavSatFix", "expected sensor_msgs/msg/Imu"))


def test_named_topic_missing(good, tmp_path):
    replay_fails(good / "mcap", tmp_path, "--turntable-topic", "/robot9/joint_states",
                 needles=("/robot9/joint_states", "not in the bag"))


def test_wrong_joint_name(good, tmp_path):
    # the simulator's JointState has one joint (used whatever its name); with two joints and neither
    # named 'turntable' the table turns without an encoder angle: exit 3, JSON written with the reasons
    from synth import RecorderLayout, write_recorder_bag
    sim = tiny_sim()
    write_recorder_bag(sim.blocks(), tmp_path / "two", sim.truth, "mcap",
                       RecorderLayout(joint_names=("a", "b"), extra_topics=False))
    js = tmp_path / "two.json"
    proc = cli("replay", tmp_path / "two", "--json", js, "--latitude", "34", "--longitude", "108")
    assert proc.returncode == 3, proc.stderr
    assert "joint 'turntable'" in proc.stderr
    doc = json.loads(js.read_text())
    assert doc["valid"] is False and any("gyro and encoder" in r for r in doc["invalid_reasons"])


@pytest.mark.parametrize("content,needle", [
    (None, "does not exist"),
    ("/**:\n  ros__parameters: [1, 2\n", "not valid YAML"),
    ("just a string\n", "ros__parameters"),
    ("/**:\n  ros__parameters:\n    coarse_s: -3.0\n", "coarse_s"),
    ("/**:\n  ros__parameters:\n    gravity_model: flat\n", "gravity_model"),
    ("/**:\n  ros__parameters:\n    fine_s: abc\n", "fine_s"),
])
def test_bad_params_file(good, tmp_path, content, needle):
    params = tmp_path / "params.yaml"
    if content is not None:
        params.write_text(content)
    replay_fails(good / "sqlite3", tmp_path, "--params-file", params, needles=(needle,))


def test_unreadable_params_file(good, tmp_path):
    """An OSError on open (here ENOTDIR: the path runs through a regular file, which fails for root
    too, unlike a chmod 0 file) is one line, not a traceback."""
    (tmp_path / "plain").write_text("not a folder\n")
    params = tmp_path / "plain" / "params.yaml"
    replay_fails(good / "sqlite3", tmp_path, "--params-file", params, needles=("parameters file",))


def test_params_file_is_a_folder(good, tmp_path):
    (tmp_path / "dir.yaml").mkdir()
    replay_fails(good / "sqlite3", tmp_path, "--params-file", tmp_path / "dir.yaml",
                 needles=("parameters file",))


def test_no_site_anywhere(tmp_path):
    sim = tiny_sim()
    from synth import RecorderLayout, write_recorder_bag
    write_recorder_bag(sim.blocks(), tmp_path / "nofix", sim.truth, "sqlite3",
                       RecorderLayout(with_fix=False, extra_topics=False))
    js = tmp_path / "out.json"
    proc = cli("replay", tmp_path / "nofix", "--json", js)
    assert_one_line_error(proc, "no site")
    assert not js.exists()


def test_latitude_without_longitude(good, tmp_path):
    js = tmp_path / "out.json"
    proc = cli("replay", good / "sqlite3", "--latitude", "34", "--json", js)
    assert_one_line_error(proc, "--latitude and --longitude")
    assert not js.exists()


def test_latitude_out_of_range(good, tmp_path):
    js = tmp_path / "out.json"
    proc = cli("replay", good / "sqlite3", "--latitude", "95", "--longitude", "10", "--json", js)
    assert_one_line_error(proc, "latitude_deg")
    assert not js.exists()


def test_json_into_a_missing_folder(good, tmp_path):
    proc = cli("replay", good / "sqlite3", "--json", tmp_path / "no" / "out.json")
    assert_one_line_error(proc, "does not exist")


def test_simulate_missing_config(tmp_path):
    proc = cli("simulate", "--config", tmp_path / "none.yaml", "--out", tmp_path / "bag")
    assert_one_line_error(proc, "none.yaml")
    assert not (tmp_path / "bag").exists()


def test_extension_placeholders_do_not_crash():
    proc = cli("--help")
    assert proc.returncode == 0
    for name in ("simulate", "replay", "play", "experiment", "bench"):
        assert name in proc.stdout
