"""``dov-align play`` into a subscriber in another process: every message, in order, at rate 1 and 10,
with the recorded QoS (transient-local reference and fix), ``/clock`` when asked, and a clean exit
on SIGINT. Both processes run with LOCALHOST discovery on a private ROS domain."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest

from dov_align_ros.core.units import stamp_ns
from dov_align_ros.offline import messages as m
from dov_align_ros.offline.reader import BagReader
from dov_align_ros.offline.writer import write_simulation
from harness import pick_domain, ros_env
from support import SRC, short_sim

pytestmark = pytest.mark.ros

try:
    import rclpy  # noqa: F401
    HAVE_RCLPY = True
except Exception:  # pragma: no cover
    HAVE_RCLPY = False

SUBSCRIBER = r'''
import json, sys, time
import rclpy
from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy, DurabilityPolicy
from sensor_msgs.msg import Imu, JointState, NavSatFix
from geometry_msgs.msg import QuaternionStamped
from rosgraph_msgs.msg import Clock

expect = json.loads(sys.argv[1])
timeout = float(sys.argv[2])
rclpy.init()
node = rclpy.create_node("play_test_subscriber")
deep = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                  durability=DurabilityPolicy.VOLATILE)
latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
topics = ("/imu/data_raw", "/turntable/joint_states", "/reference/attitude", "/fix", "/clock")
got = {t: [] for t in topics}
first_wall = {}
last_wall = {}

def cb(topic):
    def f(msg):
        now = time.monotonic()
        first_wall.setdefault(topic, now)
        last_wall[topic] = now
        if topic == "/clock":
            got[topic].append(msg.clock.sec * 10**9 + msg.clock.nanosec)
        else:
            got[topic].append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    return f

node.create_subscription(Imu, "/imu/data_raw", cb("/imu/data_raw"), deep)
node.create_subscription(JointState, "/turntable/joint_states", cb("/turntable/joint_states"), deep)
node.create_subscription(QuaternionStamped, "/reference/attitude", cb("/reference/attitude"), latched)
node.create_subscription(NavSatFix, "/fix", cb("/fix"), latched)
node.create_subscription(Clock, "/clock", cb("/clock"), deep)
print("ready", flush=True)
deadline = time.monotonic() + timeout
while time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
    if all(len(got[k]) >= n for k, n in expect.items()):
        break
end = time.monotonic() + 0.3  # catch duplicates, if any
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
span = {k: last_wall[k] - first_wall[k] for k in first_wall}
print(json.dumps({"got": got, "span": span}), flush=True)
node.destroy_node()
rclpy.shutdown()
'''


def play_env() -> dict[str, str]:
    return ros_env(pick_domain("test_bag_play"), {"PYTHONPATH": str(SRC)})


@pytest.fixture(scope="module")
def short_bag(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("play")
    bag = tmp / "bag"
    sim = short_sim(duration_s=3.0, rest_s=1.0, move_deg=10.0, move_s=2.0)
    write_simulation(sim, bag, "sqlite3", progress=False)
    stamps: dict[str, list[int]] = {}
    with BagReader(bag) as reader:
        for topic, _, raw in reader.messages(reader.topics()):
            stamps.setdefault(topic.name, []).append(stamp_ns(m.deserialize(raw, topic.msgtype).header.stamp))
    script = tmp / "subscriber.py"
    script.write_text(SUBSCRIBER)
    return bag, stamps, script


def _play_into_subscriber(short_bag, rate: float, clock: bool):
    bag, stamps, script = short_bag
    env = play_env()
    expect = {k: len(v) for k, v in stamps.items()}
    sub = subprocess.Popen([sys.executable, str(script), json.dumps(expect), "60"], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert sub.stdout.readline().strip() == "ready"
        args = ["play", str(bag), "--rate", str(rate), "--wait-for-subscribers", "20"]
        if clock:
            args.append("--clock")
        t0 = time.monotonic()
        play = subprocess.run([sys.executable, "-m", "dov_align_ros.offline.cli", *args], capture_output=True,
                              text=True, env=env, timeout=120)
        wall = time.monotonic() - t0
        assert play.returncode == 0, play.stderr
        out, err = sub.communicate(timeout=90)
    finally:
        if sub.poll() is None:
            sub.kill()
    assert sub.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1]), stamps, play, wall


@pytest.mark.skipif(not HAVE_RCLPY, reason="rclpy is not importable")
@pytest.mark.parametrize("rate", [1.0, 10.0])
def test_play_delivers_every_message_in_order(short_bag, rate):
    res, stamps, play, wall = _play_into_subscriber(short_bag, rate, clock=(rate == 10.0))
    got = res["got"]
    for topic, want in stamps.items():
        assert got[topic] == want, f"{topic}: {len(got[topic])} of {len(want)} messages, or out of order"
    assert len(stamps["/imu/data_raw"]) == 300
    # timing: 3 s of data take at least about 3 s / rate (no upper bound: a loaded or slow machine may
    # deliver later, seen 3.1 s at rate 10 with two busy loops beside the test suite)
    span = res["span"]["/imu/data_raw"]
    assert span > 3.0 / rate * 0.7, span
    assert f"played {sum(len(v) for v in stamps.values())} messages" in play.stdout
    if rate == 10.0:
        clk = got["/clock"]
        assert clk and clk == sorted(clk) and clk[0] >= stamps["/imu/data_raw"][0]


@pytest.mark.skipif(not HAVE_RCLPY, reason="rclpy is not importable")
def test_sigint_stops_a_looping_play_cleanly(short_bag):
    bag, _, _ = short_bag
    cmd = [sys.executable, "-m", "dov_align_ros.offline.cli", "play", str(bag), "--loop", "--rate", "2"]
    play = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=play_env())
    # Ctrl-C once it plays (before, during its start-up, it is an interrupted command: exit 130); a loaded
    # machine took more than 4 s to get there
    first = play.stderr.readline()
    assert first.startswith("dov-align: playing 4 topic(s) at rate 2, looping"), first
    time.sleep(2.0)
    assert play.poll() is None, play.communicate()
    play.send_signal(signal.SIGINT)
    out, err = play.communicate(timeout=20)
    assert play.returncode == 0, first + err
    assert "Traceback" not in err
    assert "interrupted" in out


def test_play_missing_bag_is_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "dov_align_ros.offline.cli", "play", str(tmp_path / "none")],
                          capture_output=True, text=True, env=play_env(), timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("dov-align: error:")
