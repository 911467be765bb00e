"""Process and topic helpers for the node tests and the latency benchmark (test scaffolding, not shipped).

* :func:`ros_env` / :func:`pick_domain`: the environment every ROS process here runs with (NETWORK RULE:
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, a private ``ROS_DOMAIN_ID``).
* :class:`NodeProcess`: one node in its own process (SIGINT to stop, by its pid).
* :class:`RosSession`: an rclpy context + node + executor thread inside the calling process.
* :class:`FastStampCollector`: stamps of a high-rate topic, taken raw without the executor (10 kHz is
  beyond one rclpy callback per message).
"""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

SRC_DIR = Path(__file__).resolve().parents[1] / "src"
REPO_DIR = SRC_DIR.parent
LOCALHOST = "LOCALHOST"


def pick_domain(offset: int) -> int:
    """A domain id for one test module: base (``DOV_ALIGN_TEST_DOMAIN_BASE``, else ``ROS_DOMAIN_ID``, else
    from the pid) + ``offset`` + 20 per pytest-xdist worker, folded into 1..230."""
    base_txt = os.environ.get("DOV_ALIGN_TEST_DOMAIN_BASE") or os.environ.get("ROS_DOMAIN_ID") or ""
    try:
        base = int(base_txt)
    except ValueError:
        base = 100 + os.getpid() % 100
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    try:
        w = int(worker.lstrip("gw") or 0)
    except ValueError:
        w = 0
    return 1 + (base + offset + 20 * w) % 230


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
