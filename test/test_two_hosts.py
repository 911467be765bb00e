"""Across hosts: ``imu_sim_node`` in one network namespace, ``alignment_node`` and a consumer in another,
joined by a veth pair (10.203.0.1/24 <-> 10.203.0.2/24), DDS discovery ``SUBNET`` inside the namespaces.

* the DOV over the link equals what the same run gives on one host (the pipeline fed directly with the
  same samples, which test_node_alignment shows equals the node on one host) to 1e-6 arcsec;
* a 3 s link cut (``ip link set ... down``/``up``) mid-run is detected and reported on ``/diagnostics``,
  and the result is either right (within 3 sigma of the truth) or flagged invalid, never silently wrong;
* the namespaces (and so the veth pair) are removed at the end, whatever happens (``finally`` and
  ``atexit``); their names are unique per run.

Network rule: ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` is set only in the environment of the processes
started inside the namespaces, which hold nothing but ``lo`` and their veth end and no default route,
so no packet of theirs can leave through the machine's own interfaces; the test asserts both. Fast DDS
runs with UDPv4 only there (``FASTDDS_BUILTIN_TRANSPORTS``): its shared-memory transport would carry
the data around the veth. Needs root and ``ip netns``; skipped with the reason otherwise.
"""

from __future__ import annotations

import atexit
import json
import math
import os
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from dov_align_ros.core.units import ARCSEC  # noqa: E402
from harness import (  # noqa: E402
    NodeProcess,
    module_command,
    pick_domain,
    ros_env,
    wait_until,
)
from support import direct_result, short_sim_dict  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]
HERE = Path(__file__).resolve().parent
DOMAIN = pick_domain("test_two_hosts")
ADDR = {"sim": "10.203.0.1/24", "align": "10.203.0.2/24"}
SEED = 5
# the run: 10 s at rest, then continuous rotation; coarse 30 s, fine 40 s (reuse 15 s): on shorter
# timelines the Kalman estimate is off its own sigma by 5-17 sigma even on one host (measured for seeds
# 5 and 6 with coarse 20-40 s), so no cut could be judged; gaps up to 10 s of stamps are bridged (a 3 s
# cut at speed x2 is 6 s of data)
ALIGN = {"coarse_s": 30.0, "fine_s": 40.0, "reuse_s": 15.0, "max_gap_s": 10.0, "finish_timeout_s": 3.0}
SPEED = 2.0
CUT_S = 3.0


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if check and r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip()}")
    return r


class TwoHosts:
    """Two network namespaces joined by a veth pair; :meth:`remove` deletes them (and so the veth)."""

    def __init__(self) -> None:
        tag = uuid.uuid4().hex[:6]
        self.ns = {"sim": f"dov_sim_{tag}", "align": f"dov_aln_{tag}"}
        self.dev = {"sim": f"dvs{tag}", "align": f"dva{tag}"}  # <= 15 characters
        self.removed = False
        atexit.register(self.remove)
        try:
            for ns in self.ns.values():
                _ip("netns", "add", ns)
            _ip("link", "add", self.dev["sim"], "type", "veth", "peer", "name", self.dev["align"])
            for role, ns in self.ns.items():
                dev = self.dev[role]
                _ip("link", "set", dev, "netns", ns)
                _ip("-n", ns, "addr", "add", ADDR[role], "dev", dev)
                _ip("-n", ns, "link", "set", "lo", "up")
                _ip("-n", ns, "link", "set", dev, "up")
                _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)  # DDS discovery multicast
        except Exception:
            self.remove()
            raise

    def exec_cmd(self, role: str, cmd: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.ns[role], *cmd]

    def link(self, up: bool) -> None:
        _ip("-n", self.ns["sim"], "link", "set", self.dev["sim"], "up" if up else "down")

    def remove(self) -> None:
        if self.removed:
            return
        self.removed = True
        for ns in self.ns.values():
            _ip("netns", "del", ns, check=False)
        _ip("link", "del", self.dev["sim"], check=False)  # only if the move into a namespace failed

    def leftovers(self) -> list[str]:
        names = _ip("netns", "list", check=False).stdout + _ip("-o", "link", check=False).stdout
        return [n for n in list(self.ns.values()) + list(self.dev.values()) if n in names]


def _namespaces_possible() -> str | None:
    if os.geteuid() != 0:
        return "network namespaces need root (CI runs as root)"
    if shutil.which("ip") is None:
        return "the ip command (iproute2) is not installed"
    probe = f"dov_probe_{uuid.uuid4().hex[:6]}"
    r = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True, timeout=30)
    if r.returncode != 0:
        return f"cannot create a network namespace here: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True, timeout=30)
    return None


@pytest.fixture(scope="module")
def hosts():
    why = _namespaces_possible()
    if why:
        pytest.skip(why)
    h = TwoHosts()
    try:
        yield h
    finally:
        h.remove()
        assert not h.leftovers(), f"left behind: {h.leftovers()}"


def _netns_env() -> dict[str, str]:
    """The environment of a process inside a namespace: SUBNET discovery (only here), UDPv4 only."""
    env = ros_env(DOMAIN)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
    return env


def _net_ns_of(pid: int | str) -> str:
    return os.readlink(f"/proc/{pid}/ns/net")


def _environ_of(pid: int) -> dict[str, str]:
    raw = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    return dict(item.decode(errors="replace").split("=", 1) for item in raw if b"=" in item)


class Run:
    """One run across the link: the processes, the consumer's log, what it saw."""

    def __init__(self, hosts: TwoHosts, tmp: Path, name: str) -> None:
        self.hosts, self.tmp, self.name = hosts, tmp, name
        self.sim_file, self.params = tmp / "sim.yaml", tmp / "params.yaml"
        sim = short_sim_dict(duration_s=70.0, rest_s=10.0, move_deg=720.0, move_s=60.0)
        self.sim_file.write_text(yaml.safe_dump(sim))
        self.params.write_text(yaml.safe_dump({"/**": {"ros__parameters": ALIGN}}))
        self.log = tmp / f"{name}_consumer.jsonl"
        env = _netns_env()
        consumer = [sys.executable, str(HERE / "two_host_consumer.py"), str(self.log)]
        self.consumer = NodeProcess(hosts.exec_cmd("align", consumer), env, tmp / f"{name}_consumer.log",
                                    "consumer")
        self.node = NodeProcess(hosts.exec_cmd("align", module_command(
            "dov_align_ros.ros.alignment_node:main", ["--params-file", str(self.params)])),
            env, tmp / f"{name}_alignment_node.log", "alignment_node")
        self.sim: NodeProcess | None = None
        self.env = env

    def start_sim(self) -> None:
        cmd = module_command("imu_sim_ros.ros.sim_node:main", [
            "-p", f"config_file:={self.sim_file}", "-p", f"speed_factor:={SPEED}", "-p", f"seed:={SEED}",
            "-p", "exit_when_done:=true", "-p", "wait_for_subscribers:=1"])
        self.sim = NodeProcess(self.hosts.exec_cmd("sim", cmd), self.env,
                               self.tmp / f"{self.name}_imu_sim_node.log", "imu_sim_node")

    def records(self) -> list[dict]:
        try:
            lines = self.log.read_text(encoding="utf-8").splitlines()
        except OSError:
            return []
        out = []
        for line in lines:
            try:
                out.append(json.loads(line))
            except ValueError:
                pass  # a line being written
        return out

    def diags(self) -> list[dict]:
        return [r for r in self.records() if r["topic"] == "diagnostics"]

    def phase(self) -> str | None:
        d = self.diags()
        return d[-1]["values"]["phase"] if d else None

    def processes(self) -> list[NodeProcess]:
        return [p for p in (self.sim, self.node, self.consumer) if p is not None]

    def stop(self) -> None:
        for p in self.processes():
            p.stop(timeout=15.0)

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.output()[-2500:]}" for p in self.processes())


def _run(hosts: TwoHosts, tmp: Path, name: str, cut_at_phase: str | None = None) -> Run:
    run = Run(hosts, tmp, name)
    try:
        assert wait_until(lambda: run.phase() is not None, 90.0), run.logs()
        run.start_sim()
        # The network rule: SUBNET only in the processes inside the namespaces, each in its namespace.
        own = _net_ns_of("self")
        for p in run.processes():  # `ip netns exec` enters the namespace, then execs the node (same pid)
            assert wait_until(lambda p=p: not p.alive() or _net_ns_of(p.pid) != own, 20.0), p.name
            assert p.alive(), f"{p.name} ended early\n{run.logs()}"
            assert _environ_of(p.pid).get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "SUBNET", p.name
        assert os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST") != "SUBNET"
        if cut_at_phase:
            assert wait_until(lambda: run.phase() == cut_at_phase, 120.0), run.logs()
            time.sleep(1.0)
            run.cut_from = len(run.diags())
            hosts.link(up=False)
            try:
                time.sleep(CUT_S)
            finally:
                hosts.link(up=True)
        rc = run.sim.wait(timeout=70.0 / SPEED * 3 + 60.0)
        assert rc == 0, f"imu_sim_node exit {rc}\n{run.logs()}"
        assert wait_until(lambda: run.phase() == "done", 60.0), run.logs()
        assert wait_until(lambda: [r for r in run.records() if r["topic"] == "dov"], 30.0), run.logs()
        time.sleep(1.5)  # the last re-publications
    finally:
        run.stop()
    return run


def test_namespaces_hold_only_lo_and_the_veth(hosts):
    for role, ns in hosts.ns.items():
        links = sorted(line.split(":")[1].strip().split("@")[0] for line in
                       _ip("-n", ns, "-o", "link").stdout.splitlines())
        assert links == sorted(["lo", hosts.dev[role]]), links
        routes = _ip("-n", ns, "route").stdout
        assert "default" not in routes and "10.203.0.0/24" in routes, routes


def test_same_dov_across_the_link_as_on_one_host(hosts, tmp_path):
    run = _run(hosts, tmp_path, "plain")
    _, want = direct_result(run.sim_file, run.params, seed=SEED)
    dov = [r for r in run.records() if r["topic"] == "dov"][-1]
    att = [r for r in run.records() if r["topic"] == "attitude"][-1]
    prim = want.primary_dov
    d_eta = (dov["xyz"][0] - prim.eta_rad) / ARCSEC
    d_xi = (dov["xyz"][1] - prim.xi_rad) / ARCSEC
    final = run.diags()[-1]["values"]
    assert abs(d_eta) < 1e-6 and abs(d_xi) < 1e-6, (
        f"across the link {dov['xyz']} vs one host ({prim.eta_rad}, {prim.xi_rad}): "
        f"{d_eta:.3g}\", {d_xi:.3g}\"; samples used {final.get('samples used')} vs {want.stats.used}")
    assert att["xyzw"] == pytest.approx(list(want.q_bn_xyzw), abs=1e-12)
    assert int(final["samples used"]) == want.stats.used and int(final["gaps"]) == 0


@pytest.fixture(scope="module")
def cut_run(hosts, tmp_path_factory):
    run = _run(hosts, tmp_path_factory.mktemp("cut"), "cut", cut_at_phase="fine")
    run.sim_model, run.want = direct_result(run.sim_file, run.params, seed=SEED)
    run.during = run.diags()[run.cut_from:]
    run.final = run.during[-1]["values"]
    return run


def test_link_cut_is_detected_on_diagnostics(cut_run):
    """Detected: the stream reported lost while the link is down and the gap counted, at WARN or above;
    the published DOV (the encoder estimator here) stays within 3 sigma of the truth."""
    during, final = cut_run.during, cut_run.final
    lost = [d for d in during if d["level"] >= 1 and "no IMU data" in d["message"]]
    gaps = [d for d in during if d["level"] >= 1 and "gap" in d["message"]]
    assert (lost or gaps) and (int(final["gaps"]) >= 1 or int(final.get("imu stream lost", "0")) >= 1), \
        [(d["level"], d["message"]) for d in during]
    if final.get("valid") == "false":
        return
    dov = [r for r in cut_run.records() if r["topic"] == "dov"][-1]
    tr = cut_run.sim_model.truth
    est = final["DOV estimator"]
    for k, (true, key) in enumerate(((tr.eta_rad, "eta"), (tr.xi_rad, "xi"))):
        sigma = float(final[f"DOV {est} {key} 1-sigma (arcsec)"])
        assert abs(dov["xyz"][k] - true) / ARCSEC < 3 * sigma, (est, key, dov, sigma)


def test_link_cut_never_silently_wrong(cut_run):
    """Never silently wrong: the result is flagged invalid, or every sample was re-sent and it equals the
    one-host result, or every estimate (both estimators, as /diagnostics reports them) is within 3 sigma
    of the truth."""
    final, want = cut_run.final, cut_run.want
    if final.get("valid") == "false":
        dov = [r for r in cut_run.records() if r["topic"] == "dov"][-1]
        assert all(math.isnan(v) for v in dov["xyz"][:2]), dov
        return
    if int(final["samples used"]) == want.stats.used:
        dov = [r for r in cut_run.records() if r["topic"] == "dov"][-1]
        prim = want.primary_dov
        assert abs(dov["xyz"][0] - prim.eta_rad) / ARCSEC < 1e-6, dov
        assert abs(dov["xyz"][1] - prim.xi_rad) / ARCSEC < 1e-6, dov
        return
    tr = cut_run.sim_model.truth
    for est in ("kalman", "lsq"):
        for true, key in ((tr.eta_rad, "eta"), (tr.xi_rad, "xi")):
            value = float(final[f"DOV {est} {key} (arcsec)"])
            sigma = float(final[f"DOV {est} {key} 1-sigma (arcsec)"])
            assert abs(value - true / ARCSEC) < 3 * sigma + 0.01, (est, key, value, sigma)
