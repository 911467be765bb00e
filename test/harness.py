"""Process and topic helpers for the node tests and the latency benchmark (test scaffolding, not shipped).

* :func:`ros_env` / :func:`pick_domain`: the environment every ROS process here runs with (NETWORK RULE:
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, a private ``ROS_DOMAIN_ID`` from this run's block of
  domain ids, see DOMAIN_SLOTS); :func:`ros2_daemon_running`.
* :class:`NodeProcess`: one node in its own process (SIGINT to stop, by its pid).
* :class:`RosSession`: an rclpy context + node + executor thread inside the calling process.
* :class:`Feeder`: the one way the tests (and benches) publish sensor messages to a node: a driver's
  imu/data_raw + turntable/joint_states, the latched fix and reference, events paced in wall time.
* :class:`FastStampCollector`: stamps of a high-rate topic, taken raw without the executor (10 kHz is
  beyond one rclpy callback per message).
"""

from __future__ import annotations

import fcntl
import os
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

SRC_DIR = Path(__file__).resolve().parents[1] / "src"
REPO_DIR = SRC_DIR.parent
LOCALHOST = "LOCALHOST"


# -- ROS domains ----------------------------------------------------------------------------------
# Every ROS process of the test suite runs in a block of DOMAIN_BLOCK consecutive domain ids, one id per
# slot below (one per test module or bench that starts ROS, plus the session's own ROS_DOMAIN_ID for
# whatever runs without a slot). The block starts at DOV_ALIGN_TEST_DOMAIN_BASE when the caller sets it;
# otherwise at the first base of SAFE_BASES no other run on this machine holds (a lock on the range of
# DOMAIN_LOCK_FILE, released when the test process ends). Runs on different bases of SAFE_BASES never
# share a domain; everything stays in TEST_DOMAIN_MAX (0-95: Linux allows 0-101, and scripts/demo.sh
# takes 96-101). A module that starts ROS adds its slot at the end of the tuple.
DOMAIN_SLOTS = (
    "session",  # ROS_DOMAIN_ID of the test process itself (dov-align subprocesses, anything unslotted)
    "test_node_sim",
    "test_node_alignment",
    "test_node_faults",
    "test_node_demo",
    "test_node_input",
    "test_node_instances",
    "test_node_load",
    "test_ros2_cli",
    "test_ros2_cli.demo",
    "test_launch_testing",
    "test_two_hosts",
    "test_bag_play",
    "test_ament_layout",
    "bench.node_latency",
    "bench.cdr_cost",
    "bench.parity_sweep",
    "test_node_results",
    "test_node_parity",
    "test_readme_blocks",  # its blocks run one after the other, each ending every process it started
    "bench.input_executor",
)
DOMAIN_BLOCK = len(DOMAIN_SLOTS)
TEST_DOMAIN_MAX = 95
SAFE_BASES = tuple(range(0, TEST_DOMAIN_MAX + 2 - DOMAIN_BLOCK, DOMAIN_BLOCK))
BASE_ENV = "DOV_ALIGN_TEST_DOMAIN_BASE"
_HELD_ENV = "DOV_ALIGN_TEST_DOMAIN_HELD"  # set for children: an ancestor holds the block's lock
DOMAIN_LOCK_FILE = Path(tempfile.gettempdir()) / "dov_align_ros-test-domains.lock"
_lock: dict[str, int] = {}  # "fd": the lock file, open for the life of this process; "base": the block held


def _lock_block(base: int) -> bool:
    """Take the record lock on bytes ``base .. base + DOMAIN_BLOCK - 1`` of DOMAIN_LOCK_FILE (no wait).

    The file stays open until the process ends (closing any descriptor of it would drop every lock this
    process holds on it), and the lock with it."""
    if "fd" not in _lock:
        try:
            _lock["fd"] = os.open(DOMAIN_LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError:
            return True  # no shared lock file here: nothing to coordinate with
    try:
        fcntl.lockf(_lock["fd"], fcntl.LOCK_EX | fcntl.LOCK_NB, DOMAIN_BLOCK, base, os.SEEK_SET)
    except OSError:
        return False
    _lock["base"] = base
    return True


def domain_base() -> int:
    """The first domain id of this run's block (see DOMAIN_SLOTS); chosen and locked on first use, then
    exported (``DOV_ALIGN_TEST_DOMAIN_BASE``, and ``ROS_DOMAIN_ID`` = the session slot) to children."""
    text = os.environ.get(BASE_ENV, "").strip()
    if text:
        try:
            base = int(text)
        except ValueError:
            raise RuntimeError(f"{BASE_ENV}={text!r} is not an integer") from None
        if not 0 <= base <= TEST_DOMAIN_MAX + 1 - DOMAIN_BLOCK:
            raise RuntimeError(f"{BASE_ENV}={base}: the block {base}-{base + DOMAIN_BLOCK - 1} leaves the "
                               f"test domains 0-{TEST_DOMAIN_MAX}; bases safe side by side: "
                               f"{list(SAFE_BASES)}")
        held_by_ancestor = os.environ.get(_HELD_ENV, "").strip() == str(base)
        if _lock.get("base") != base and not held_by_ancestor and not _lock_block(base):
            raise RuntimeError(f"ROS domains {base}-{base + DOMAIN_BLOCK - 1} ({BASE_ENV}={base}) are held "
                               f"by another test run on this machine; choose another of {list(SAFE_BASES)} "
                               f"or leave {BASE_ENV} unset (the first free block is taken)")
    else:
        found = next((b for b in SAFE_BASES if _lock_block(b)), None)  # locks the first free one only
        if found is None:
            raise RuntimeError(f"every block of ROS domains {list(SAFE_BASES)} (x{DOMAIN_BLOCK}) is held by "
                               "another test run on this machine")
        base = found
    os.environ[BASE_ENV] = os.environ[_HELD_ENV] = str(base)
    os.environ["ROS_DOMAIN_ID"] = str(base)
    return base


def pick_domain(slot: str) -> int:
    """The domain id of ``slot`` (a name of DOMAIN_SLOTS, e.g. the test module's name) in this run's block."""
    if slot not in DOMAIN_SLOTS:
        raise KeyError(f"pick_domain({slot!r}): add the slot to harness.DOMAIN_SLOTS (one per module)")
    return domain_base() + DOMAIN_SLOTS.index(slot)


def ros2_daemon_running(domain_id: int) -> bool:
    """Whether a ros2 CLI daemon serves ``domain_id`` (it listens on TCP 127.0.0.1:11511 + domain id)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(1.0)
        return s.connect_ex(("127.0.0.1", 11511 + int(domain_id))) == 0


def ros_env(domain_id: int, extra: dict[str, str] | None = None, source_tree: bool = True) -> dict[str, str]:
    """The environment of a ROS child process: LOCALHOST discovery, the given domain, the venv's
    ament prefix, and (``source_tree``) this source tree first on PYTHONPATH."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = LOCALHOST
    env["ROS_DOMAIN_ID"] = str(int(domain_id))
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    prefix = sys.prefix
    ament = env.get("AMENT_PREFIX_PATH", "")
    if prefix not in ament.split(os.pathsep):
        env["AMENT_PREFIX_PATH"] = prefix + (os.pathsep + ament if ament else "")
    if source_tree:
        pp = env.get("PYTHONPATH", "")
        env["PYTHONPATH"] = str(SRC_DIR) + (os.pathsep + pp if pp else "")
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    if extra:
        env.update(extra)
    return env


def module_command(module_main: str, ros_args: Sequence[str] = ()) -> list[str]:
    """``python -c 'from <module> import main; ...' --ros-args ...`` for ``module:main`` strings."""
    mod, _, func = module_main.partition(":")
    code = f"import sys; from {mod} import {func or 'main'} as m; sys.exit(m())"
    cmd = [sys.executable, "-c", code]
    if ros_args:
        cmd += ["--ros-args", *ros_args]
    return cmd


class NodeProcess:
    """A child process with its output in a log file; :meth:`stop` sends SIGINT to its pid.

    ``group=True`` starts it in a process group of its own and :meth:`stop` signals that group, as a
    terminal's Ctrl-C does (``ros2 run`` and ``ros2 launch`` start the nodes as their children);
    :meth:`group_alive` tells whether any process of the group is left.
    """

    def __init__(self, cmd: Sequence[str], env: dict[str, str], log_path: str | Path, name: str = "",
                 group: bool = False):
        self.name = name or Path(cmd[0]).name
        self.log_path = Path(log_path)
        self.group = group
        self._log = open(self.log_path, "w", encoding="utf-8")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(list(cmd), env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=group)
        self.pid = self.proc.pid

    def signal(self, sig: int, whole_group: bool | None = None) -> None:
        """Send ``sig`` to the process (or to its group: default when started with ``group=True``)."""
        try:
            if self.group if whole_group is None else whole_group:
                os.killpg(self.pid, sig)
            else:
                self.proc.send_signal(sig)
        except ProcessLookupError:
            pass

    def group_alive(self) -> bool:
        """Whether a process of this one's group (its own pid as group id) still exists."""
        try:
            os.killpg(self.pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait(self, timeout: float) -> int | None:
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, wait; SIGKILL (this pid, or its group) if it does not exit. Returns the exit status."""
        if self.proc.poll() is None:
            self.signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.signal(signal.SIGKILL)
                self.proc.wait(timeout=5.0)
        if self.group and self.group_alive():  # children left behind: wait, then kill the group
            deadline = time.monotonic() + timeout
            while self.group_alive() and time.monotonic() < deadline:
                time.sleep(0.1)
            if self.group_alive():
                self.signal(signal.SIGKILL, whole_group=True)
        if not self._log.closed:
            self._log.close()
        return self.proc.returncode

    def output(self) -> str:
        try:
            self._log.flush()
        except ValueError:
            pass
        try:
            return self.log_path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""


class RosSession:
    """rclpy in the calling process on its own context and domain, with an executor thread."""

    def __init__(self, domain_id: int, name: str = "dov_align_probe"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = LOCALHOST  # read by the rmw when the node starts
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(domain_id),
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # shutdown races
                if self._stop:
                    return

    def close(self) -> None:
        import rclpy

        _stop_worker(self)
        rclpy.try_shutdown(context=self.context)

    # -- helpers -------------------------------------------------------------------------------
    def collect(self, msg_type, topic: str, qos=None) -> list:
        """Subscribe and return the list the messages are appended to (under ``self.lock``)."""
        from rclpy.qos import QoSProfile

        box: list = []

        def cb(msg) -> None:
            with self.lock:
                box.append(msg)

        self.node.create_subscription(msg_type, topic, cb, qos if qos is not None else QoSProfile(depth=100))
        return box

    def call(self, srv_type, name: str, request, timeout: float = 10.0):
        """Call a service, waiting for it; returns the response or raises TimeoutError."""
        cli = self.node.create_client(srv_type, name)
        try:
            if not cli.wait_for_service(timeout_sec=timeout):
                raise TimeoutError(f"service {name} not available")
            fut = cli.call_async(request)
            end = time.monotonic() + timeout
            while not fut.done() and time.monotonic() < end:
                time.sleep(0.01)
            if not fut.done():
                raise TimeoutError(f"service {name} did not answer")
            return fut.result()
        finally:
            self.node.destroy_client(cli)

    def set_parameters(self, node_name: str, values: dict[str, Any], timeout: float = 10.0) -> list:
        """``SetParameters`` on a remote node; returns the list of SetParametersResult."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return list(self.call(SetParameters, f"{node_name}/set_parameters", req, timeout).results)

    def get_parameters(self, node_name: str, names: list[str], timeout: float = 10.0) -> dict[str, Any]:
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        req = GetParameters.Request()
        req.names = list(names)
        res = self.call(GetParameters, f"{node_name}/get_parameters", req, timeout)
        return {n: parameter_value_to_python(v) for n, v in zip(names, res.values)}


class Feeder:
    """A driver's publishers on a node of its own in ``session``'s context: ``imu/data_raw`` and
    ``turntable/joint_states`` (reliable, or best effort; ``depth``), and, when given, the latched
    (transient-local) ``fix`` and ``reference/attitude``, published at once.

    :meth:`send` publishes a list of events (``support.sample_events``: ``("j", stamp_ns, names,
    positions)`` / ``("i", stamp_ns, omega, force, frame_id)``) at ``rate`` messages per second of wall
    time; :meth:`imu` / :meth:`joint` publish one message. ``imu_msg`` is the IMU message template
    (``orientation_covariance[0] = -1``, as a raw IMU driver sends it, REP-145).
    """

    def __init__(self, session: RosSession, name: str, site: Sequence[float] | None = None,
                 reference_q_xyzw: Sequence[float] | None = None, depth: int = 5000,
                 best_effort: bool = False):
        import rclpy
        from geometry_msgs.msg import QuaternionStamped
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Imu, JointState, NavSatFix, NavSatStatus

        self.node = rclpy.create_node(f"feeder_{name}", context=session.context)
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                         else ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_imu = self.node.create_publisher(Imu, "imu/data_raw", qos)
        self.pub_joint = self.node.create_publisher(JointState, "turntable/joint_states", qos)
        self._latched = []
        if site is not None:
            pub = self.node.create_publisher(NavSatFix, "fix", latched)
            fix = NavSatFix()
            fix.status.status = NavSatStatus.STATUS_FIX
            fix.latitude, fix.longitude, fix.altitude = (float(v) for v in site)
            pub.publish(fix)
            self._latched.append(pub)
        if reference_q_xyzw is not None:
            pub = self.node.create_publisher(QuaternionStamped, "reference/attitude", latched)
            ref = QuaternionStamped()
            q = ref.quaternion
            q.x, q.y, q.z, q.w = (float(v) for v in reference_q_xyzw)
            pub.publish(ref)
            self._latched.append(pub)
        self.imu_msg, self.joint_msg = Imu(), JointState()
        self.imu_msg.orientation_covariance[0] = -1.0

    def imu(self, stamp_ns: int, omega: Sequence[float], force: Sequence[float],
            frame_id: str = "imu_link") -> None:
        m = self.imu_msg
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), 10**9)
        m.header.frame_id = frame_id
        w, f = m.angular_velocity, m.linear_acceleration
        w.x, w.y, w.z = (float(v) for v in omega)
        f.x, f.y, f.z = (float(v) for v in force)
        self.pub_imu.publish(m)

    def joint(self, stamp_ns: int, names: Sequence[str], positions: Sequence[float],
              velocities: Sequence[float] = ()) -> None:
        m = self.joint_msg
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), 10**9)
        m.name, m.position, m.velocity = list(names), [float(v) for v in positions], \
            [float(v) for v in velocities]
        self.pub_joint.publish(m)

    def matched(self) -> bool:
        """Whether both sensor publishers have a subscriber."""
        return self.pub_imu.get_subscription_count() >= 1 and self.pub_joint.get_subscription_count() >= 1

    def wait_matched(self, timeout: float = 30.0, detail: Callable[[], str] = lambda: "") -> None:
        """Wait until a subscriber (the node) listens to both sensor topics, then 0.5 s more."""
        ok = wait_until(self.matched, timeout)
        assert ok, "no subscriber to both imu/data_raw and turntable/joint_states\n" + detail()
        time.sleep(0.5)

    def send(self, events: Sequence[tuple], rate: float | None = None, pause_at: int | None = None,
             pause_s: float = 0.0) -> None:
        """Publish ``events`` in order, at most ``rate`` messages per second of wall time (checked every
        40 messages; None: as fast as this process publishes), pausing ``pause_s`` after event
        ``pause_at``."""
        t0 = time.monotonic()
        for i, e in enumerate(events):
            if e[0] == "j":
                self.joint(e[1], e[2], e[3])
            else:
                self.imu(e[1], e[2], e[3], e[4])
            if i == pause_at:
                time.sleep(pause_s)
                t0 += pause_s
            if rate and i % 40 == 0:
                time.sleep(max(0.0, t0 + i / rate - time.monotonic()))

    def close(self, wait_acked: bool = True) -> None:
        """Destroy the node (its publishers leave: end of data for a node listening); first, with
        ``wait_acked``, wait until every reliable message was acknowledged."""
        from rclpy.duration import Duration

        # A reliable message still unacknowledged when its writer is deleted may never arrive: seen as
        # the node missing the last IMU sample (its DOV 0.0014" off the replay's) in a CI run.
        if wait_acked:
            for pub in (self.pub_imu, self.pub_joint):
                assert pub.wait_for_all_acked(Duration(seconds=30.0)), "the feed was not acknowledged"
        self.node.destroy_node()


def wait_until(pred: Callable[[], bool], timeout: float, period: float = 0.05) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period)
    return bool(pred())


_STAMP = struct.Struct("<iI")


def raw_stamp_ns(data: bytes) -> int:
    """header.stamp of a serialized message whose first field is a std_msgs/Header (CDR little endian:
    4 bytes encapsulation, then sec int32, nanosec uint32)."""
    sec, nsec = _STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


class FastStampCollector:
    """Stamps (and receive times) of every message on a topic, taken raw in a polling thread.

    Runs on its own node of ``session``'s context, never through the executor: 10 kHz of Imu messages
    costs ~10 us each this way (deserialising and one callback per message would not keep up).
    """

    def __init__(self, session: RosSession, msg_type, topic: str, qos=None, poll_s: float = 0.001,
                 keep_data: bool = False):
        """``keep_data``: also keep every message's bytes (:attr:`data`)."""
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self.node = rclpy.create_node(f"stamp_probe_{abs(hash(topic)) % 10000}", context=session.context)
        qos = qos or QoSProfile(depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.sub = self.node.create_subscription(msg_type, topic, lambda m: None, qos, raw=True)
        self.msg_type = msg_type
        self.stamps: list[int] = []
        self.recv_ns: list[int] = []
        self.data: list[bytes] | None = [] if keep_data else None
        self._poll = poll_s
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def publisher_count(self) -> int:
        return self.sub.get_publisher_count()

    def _run(self) -> None:
        h = self.sub.handle
        stamps, recv = self.stamps, self.recv_ns
        clock = time.time_ns
        while not self._stop:
            got = 0
            try:
                with h:
                    while True:
                        r = h.take_message(self.msg_type, True)
                        if r is None:
                            break
                        stamps.append(raw_stamp_ns(r[0]))
                        recv.append(clock())
                        if self.data is not None:
                            self.data.append(bytes(r[0]))
                        got += 1
            except Exception:
                if self._stop:
                    return
            if not got:
                time.sleep(self._poll)

    def close(self) -> None:
        _stop_worker(self)


def _stop_worker(obj) -> None:
    """Stop ``obj``'s polling thread (``_stop``, ``_thread``), then destroy its ``node``."""
    obj._stop = True
    obj._thread.join(timeout=5.0)
    try:
        obj.node.destroy_node()
    except Exception:  # already gone with its context
        pass


def alignment_status(diags):
    """The latest alignment_node status (``/alignment_node``) of a list of DiagnosticArray messages, as
    (level int, message, {key: value}), or None."""
    from dov_align_ros.ros.diagnostics import STATUS_NAME, level_value, status_values

    for arr in reversed(diags):
        for st in arr.status:
            if st.name == STATUS_NAME:
                return level_value(st.level), st.message, status_values(st)
    return None
