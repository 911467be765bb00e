"""The package driven as a ROS user drives it: the real ``ros2`` command line and ``ros2 launch``.

The ros2 CLI and launch are not on PyPI: the ``ros2_cli`` fixture (conftest.py) has them installed into
the venv from ``../shared/ros2cli`` (scripts/env.sh normally did it) and skips where that is absent.

* ``ros2 pkg executables`` / ``ros2 pkg prefix``, ``ros2 launch --show-args`` of both launch files;
* ``ros2 run`` of both nodes (a bad value refused in one line naming it);
* ``alignment.launch.py`` in a namespace + ``ros2 run dov_align_ros imu_sim_node`` in the same one:
  ``ros2 topic echo --once`` of every output, ``ros2 topic hz`` of imu/data_raw, ``ros2 node list``,
  ``ros2 param get/set`` (a bad value refused with its reason, a good one restarting the alignment),
  ``ros2 service call alignment/restart``, then SIGINT to ``ros2 launch``: exit 0, no process left;
* ``demo.launch.py``: prints the DOV, and Ctrl-C (SIGINT to the whole process group, as a terminal
  sends it) stops every process with status 0.

Every process runs with LOCALHOST discovery on a private domain; the ros2 daemon is never used
(``--no-daemon`` where the verb has it; checked: no daemon serves the domain afterwards).
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

import harness  # noqa: E402
from harness import NodeProcess, RosSession, pick_domain, ros_env, wait_until  # noqa: E402
from support import short_sim_dict  # noqa: E402

pytestmark = pytest.mark.ros
DOMAIN = pick_domain("test_ros2_cli")
NS = "cli"
SPEED = 4.0
# long enough for a valid result (both estimators sound), so that every output carries finite numbers
SHORT = {"coarse_s": 40.0, "fine_s": 60.0, "reuse_s": 20.0}
OUTPUTS = ("alignment/attitude", "alignment/misalignment", "alignment/dov", "alignment/gyro_bias",
           "alignment/accel_bias", "imu/data")


def cli_env(domain: int = DOMAIN) -> dict[str, str]:
    return ros_env(domain, {"PATH": f"{Path(sys.prefix) / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}",
                            "RCUTILS_COLORIZED_OUTPUT": "0"})


def ros2(exe: Path, *args: str, timeout: float = 90.0, domain: int = DOMAIN) -> subprocess.CompletedProcess:
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=timeout,
                          env=cli_env(domain))


def _phase_status(diags) -> dict | None:
    """Values of the latest dov_align status (the one with a ``phase`` key) of DiagnosticArray messages."""
    for arr in reversed(diags):
        for st in arr.status:
            values = {kv.key: kv.value for kv in st.values}
            if "phase" in values:
                return values
    return None


def _write_files(tmp: Path, duration_s: float) -> tuple[Path, Path]:
    sim = tmp / "sim.yaml"
    data = short_sim_dict(duration_s=duration_s, rest_s=5.0, move_deg=15.0 * duration_s,
                          move_s=duration_s - 5.0)
    sim.write_text(yaml.safe_dump(data))
    params = tmp / "params.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": SHORT}}))
    return sim, params


# ------------------------------------------------------------------------------------------------
# no DDS traffic needed
def test_pkg_executables_and_prefix(ros2_cli):
    r = ros2(ros2_cli, "pkg", "executables", "dov_align_ros")
    assert r.returncode == 0, r.stderr
    got = sorted(line.split()[1] for line in r.stdout.splitlines() if line.startswith("dov_align_ros "))
    assert got == ["alignment_node", "dov-align", "imu_sim_node"], r.stdout
    r = ros2(ros2_cli, "pkg", "prefix", "dov_align_ros")
    assert r.returncode == 0 and Path(r.stdout.strip()).resolve() == Path(sys.prefix).resolve(), r.stdout


@pytest.mark.parametrize("launch_file, args", [
    ("alignment.launch.py", ("params_file", "namespace", "use_sim_time", "log_level")),
    ("demo.launch.py", ("speed", "config", "params_file", "monitor")),
])
def test_launch_files_show_their_arguments(ros2_cli, launch_file, args):
    r = ros2(ros2_cli, "launch", "dov_align_ros", launch_file, "--show-args")
    assert r.returncode == 0, r.stderr
    shown = re.findall(r"^\s*'(\w+)':", r.stdout, flags=re.M)
    assert sorted(shown) == sorted(args), r.stdout


@pytest.mark.parametrize("exe, arg, name", [
    ("alignment_node", "coarse_s:=1.0", "coarse_s"),
    ("imu_sim_node", "speed_factor:=500.0", "speed_factor"),
])
def test_ros2_run_refuses_a_bad_value(ros2_cli, exe, arg, name):
    r = ros2(ros2_cli, "run", "dov_align_ros", exe, "--ros-args", "-p", arg)
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and name in lines[0] and arg.split(":=")[1] in lines[0], r.stderr


# ------------------------------------------------------------------------------------------------
# a live run: alignment.launch.py in a namespace, imu_sim_node by ros2 run
class Live:
    pass


@pytest.fixture(scope="module")
def live(ros2_cli, tmp_path_factory):
    from diagnostic_msgs.msg import DiagnosticArray

    tmp = tmp_path_factory.mktemp("ros2_cli")
    sim_file, params = _write_files(tmp, duration_s=3000.0)  # longer than the tests: stopped at the end
    env = cli_env()
    lv = Live()
    lv.tmp, lv.exe = tmp, ros2_cli
    lv.session = RosSession(DOMAIN, "test_ros2_cli")
    lv.diag = lv.session.collect(DiagnosticArray, "/diagnostics")
    lv.launch = NodeProcess([str(ros2_cli), "launch", "dov_align_ros", "alignment.launch.py",
                             f"namespace:={NS}", f"params_file:={params}", "log_level:=info",
                             "use_sim_time:=false"],
                            env, tmp / "launch.log", "ros2 launch", group=True)
    lv.sim = None
    try:
        assert wait_until(lambda: _phase_status(lv.diag) is not None, 60.0), lv.launch.output()
        lv.sim = NodeProcess([str(ros2_cli), "run", "dov_align_ros", "imu_sim_node", "--ros-args",
                              "-r", f"__ns:=/{NS}", "-p", f"config_file:={sim_file}",
                              "-p", f"speed_factor:={SPEED}", "-p", "wait_for_subscribers:=1"],
                             env, tmp / "sim.log", "ros2 run imu_sim_node", group=True)
        done = wait_until(lambda: (_phase_status(lv.diag) or {}).get("phase") == "done",
                          (SHORT["coarse_s"] + SHORT["fine_s"]) / SPEED * 3 + 60.0)
        assert done, f"{_phase_status(lv.diag)}\n{lv.launch.output()[-3000:]}\n{lv.sim.output()[-2000:]}"
        yield lv
    finally:
        if lv.sim is not None:
            lv.sim.stop(timeout=20.0)
        lv.launch.stop(timeout=30.0)
        lv.session.close()


def _echo(lv: Live, topic: str, *extra: str) -> dict:
    name = topic if topic.startswith("/") else f"/{NS}/{topic}"
    for _ in range(4):  # the echo's own node may not have discovered the publisher yet: retried
        r = ros2(lv.exe, "topic", "echo", "--once", "--no-daemon", "--spin-time", "3", *extra, name,
                 timeout=90.0)
        if r.returncode == 0 or "does not appear to be published yet" not in r.stdout:
            break
        time.sleep(2.0)
    assert r.returncode == 0, (topic, r.stdout[-2000:], r.stderr[-2000:])
    # echo reports lost messages inline ("A message was lost!!!" + tab-indented counts): not the message
    text = "\n".join(line for line in r.stdout.splitlines()
                     if not line.startswith("\t") and "message was lost" not in line)
    docs = [d for d in yaml.safe_load_all(text) if d]
    assert docs, (topic, r.stdout)
    return docs[0]


@pytest.mark.parametrize("topic", OUTPUTS + ("/diagnostics",))
def test_topic_echo_once(live, topic):
    msg = _echo(live, topic)
    # (accuracy is test_node_alignment's and test_two_hosts': here the CLI path, values well-formed)
    if topic == "alignment/dov":
        assert math.isfinite(msg["vector"]["x"]) and math.isfinite(msg["vector"]["y"]), msg
        assert msg["vector"]["z"] == 0.0 and msg["header"]["frame_id"] == "enu", msg
    elif topic == "alignment/attitude":
        q = msg["quaternion"]
        assert math.isclose(math.sqrt(sum(q[k] ** 2 for k in "xyzw")), 1.0, abs_tol=1e-9)
    elif topic == "imu/data":
        assert msg["header"]["frame_id"] == "imu_link" and len(msg["orientation_covariance"]) == 9
    elif topic == "/diagnostics":
        assert any(kv["key"] == "phase" for st in msg["status"] for kv in st["values"]), msg
    else:
        assert all(math.isfinite(msg["vector"][k]) for k in "xyz"), msg


def test_topic_echo_late_transient_local_gets_final_dov(live):
    msg = _echo(live, "alignment/dov", "--qos-durability", "transient_local", "--qos-reliability", "reliable")
    assert math.isfinite(msg["vector"]["x"])


def test_topic_hz_of_imu_data_raw(live):
    """``ros2 topic hz`` (it never uses the daemon) sees the simulator's rate times the speed factor."""
    hz = NodeProcess([str(live.exe), "topic", "hz", f"/{NS}/imu/data_raw", "--window", "200"],
                     cli_env(), live.tmp / "hz.log", "hz", group=True)
    try:
        ok = wait_until(lambda: len(re.findall(r"average rate: ([0-9.]+)", hz.output())) >= 3, 60.0, 0.2)
    finally:
        hz.stop()
    rates = [float(v) for v in re.findall(r"average rate: ([0-9.]+)", hz.output())]
    assert ok and rates, hz.output()[-2000:]
    want = 100.0 * SPEED  # config rate_hz 100, speed x4, in wall-clock time
    assert 0.3 * want < rates[-1] < 2.0 * want, (rates, want)


def test_node_list(live):
    want = {f"/{NS}/alignment_node", f"/{NS}/imu_sim_node"}
    for _ in range(4):  # discovery within the spin time is not guaranteed on a loaded machine
        r = ros2(live.exe, "node", "list", "--no-daemon", "--spin-time", "3")
        assert r.returncode == 0, r.stderr
        if want <= set(r.stdout.split()):
            break
    assert want <= set(r.stdout.split()), r.stdout


def _param(lv: Live, *args: str) -> str:
    """``ros2 param ARGS`` on the live node (retried while discovery has not found the node yet)."""
    for _ in range(4):
        r = ros2(lv.exe, "param", args[0], "--no-daemon", "--spin-time", "2", f"/{NS}/alignment_node",
                 *args[1:])
        out = r.stdout + r.stderr
        if "Node not found" not in out:
            return out
    return out


def _restarts(lv: Live) -> int:
    return int((_phase_status(lv.diag) or {}).get("restarts", "0"))


def test_param_get_and_bad_set_refused_with_reason(live):
    out = _param(live, "get", "coarse_s")
    assert "Double value is: 40.0" in out, out
    # out of the declared range (the descriptor refuses it), and inconsistent with another parameter
    for name, value, why in (("coarse_s", "-5.0", "coarse_s out of range"),
                             ("reuse_s", "50.0", "reuse_s (50.0) must not exceed coarse_s (40.0)")):
        out = _param(live, "set", name, value)
        assert "Setting parameter failed" in out and why in out, out
    out = _param(live, "get", "coarse_s")
    assert "Double value is: 40.0" in out, out
    out = _param(live, "get", "reuse_s")
    assert "Double value is: 20.0" in out, out


def test_param_set_good_value_restarts_the_alignment(live):
    before = _restarts(live)
    out = _param(live, "set", "coarse_s", "41.0")
    assert "Set parameter successful" in out, out
    assert wait_until(lambda: _restarts(live) > before, 30.0), _phase_status(live.diag)
    out = _param(live, "get", "coarse_s")
    assert "Double value is: 41.0" in out, out
    # the new alignment runs its own timeline: coarse again, then done with a 41 s coarse stage
    timeout = (41.0 + SHORT["fine_s"]) / SPEED * 3 + 60.0
    assert wait_until(lambda: (_phase_status(live.diag) or {}).get("phase") == "done"
                      and _restarts(live) > before, timeout), _phase_status(live.diag)
    assert float(_phase_status(live.diag)["coarse time (s)"]) == pytest.approx(41.0, abs=0.05)


def test_service_call_restart(live):
    before = _restarts(live)
    r = ros2(live.exe, "service", "call", f"/{NS}/alignment/restart", "std_srvs/srv/Trigger")
    assert r.returncode == 0, r.stderr
    assert re.search(r"success=True", r.stdout) and "alignment restarted" in r.stdout, r.stdout
    assert wait_until(lambda: _restarts(live) > before, 30.0), _phase_status(live.diag)


def test_zz_no_ros2_daemon_started(live):
    """Every ros2 verb here ran without the daemon (``--no-daemon``, or verbs that never use it): none
    serves this module's domain, so no daemon outlives the tests."""
    assert not harness.ros2_daemon_running(DOMAIN), f"a ros2 daemon serves domain {DOMAIN}"
    r = ros2(live.exe, "daemon", "status")
    assert r.returncode == 0 and "The daemon is not running" in r.stdout, (r.stdout, r.stderr)


def test_zz_sigint_stops_launch_and_node_cleanly(live):
    """Last of the live tests: SIGINT to ``ros2 run`` (its group) and to ``ros2 launch`` alone (launch
    forwards it to the node): exit 0 each, no process of either left."""
    sim_rc = live.sim.stop(timeout=20.0)
    assert sim_rc == 0 and not live.sim.group_alive(), live.sim.output()[-2000:]
    live.launch.signal(signal.SIGINT, whole_group=False)
    rc = live.launch.wait(timeout=30.0)
    out = live.launch.output()
    assert rc == 0, out[-3000:]
    assert wait_until(lambda: not live.launch.group_alive(), 10.0), "a process of ros2 launch is left"
    assert "alignment_node-1]: process has finished cleanly" in out, out[-3000:]
    assert "Traceback" not in out + live.sim.output(), out[-3000:]


# ------------------------------------------------------------------------------------------------
def test_demo_launch_prints_dov_and_ctrl_c_stops_everything(ros2_cli, tmp_path):
    """The main job through ``ros2 launch`` (a 60 s run at speed x8 here), stopped as a terminal's Ctrl-C
    stops it: SIGINT to the whole process group."""
    sim_file, params = _write_files(tmp_path, duration_s=60.0)
    env = cli_env(pick_domain("test_ros2_cli.demo"))
    proc = NodeProcess([str(ros2_cli), "launch", "dov_align_ros", "demo.launch.py", "speed:=8",
                        f"config:={sim_file}", f"params_file:={params}"],
                       env, tmp_path / "demo.log", "ros2 launch demo", group=True)
    try:
        finished = wait_until(lambda: "imu_sim_node-3]: process has finished cleanly" in proc.output()
                              and "monitor-1]: process has finished cleanly" in proc.output(), 240.0, 0.2)
        out = proc.output()
        assert finished, out[-4000:]
        time.sleep(1.0)
        proc.signal(signal.SIGINT)  # the group: launch and every node get it, as from a terminal
        rc = proc.wait(timeout=60.0)
    finally:
        proc.stop(timeout=10.0)
    out = proc.output()
    assert rc == 0, out[-4000:]
    assert "phase fine -> done" in out and re.search(r"done: .*DOV\[lsq\] eta", out), out[-4000:]
    # the monitor's table: estimate, 1-sigma, truth (accuracy under CPU load depends on the node's
    # input pairing, tested elsewhere)
    row = re.search(r"eta\s+lsq \(published\)\s+(-?[0-9.]+)\s+([0-9.]+)\s+5\.0000", out)
    assert row and math.isfinite(float(row.group(1))), out[-3000:]
    assert "alignment_node-2]: process has finished cleanly" in out, out[-3000:]
    assert "Traceback" not in out and "process has died" not in out, out[-4000:]
    assert not proc.group_alive(), "a process of ros2 launch is left"
