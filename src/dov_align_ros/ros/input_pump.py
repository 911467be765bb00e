"""The input path of ``alignment_node``: ``imu/data_raw`` and ``turntable/joint_states`` as serialized
bytes, read by a thread of their own and handed over in batches.

The subscriptions (``raw=True``: no deserialization in rclpy, the node decodes with :mod:`..core.cdr`)
live on a companion node ``<name>_input`` (the node's namespace, the global remappings) that the node's
executor never sees. The thread takes everything waiting and calls ``on_batch(imu_raws, joint_raws,
imu_received_ns)`` (the last: when the middleware received each IMU message, ns of the system clock, 0
where unknown: what a wall-clock wait is measured from, not from when a busy node got to it)
under the node's lock. In ``waitset`` mode deliveries are at least :data:`BATCH_PERIOD_S` apart (the
messages wait in the subscription's history meanwhile): at 1 kHz that is ~5 samples per call instead of
one, which cuts the node's per-sample Python cost by about 3 (measured: 141 -> 42 us), for at most 5 ms
more latency on ``imu/data``; a burst is one call.
About once a second it also matches the subscriptions' reliability to the publishers (:mod:`.qos_match`)
and counts the publishers (:meth:`InputPump.publishers`: the streams' presence, for end of data).

Three ways to wait, the same deliveries:

* ``waitset`` (the fast path, rclpy 7.1.x only: :data:`WAITSET_RCLPY`): rclpy's private wait-set calls
  (``_rclpy.WaitSet``, ``take_message``) on the two subscriptions and a guard condition, as
  ``rclpy.executors.Executor`` uses them; the Python executor instead rebuilds its wait set from every
  entity on each cycle (0.2-0.4 ms here, most of a core at 1 kHz);
* ``events`` (public API, opt-in: ``auto`` never takes it): ``rclpy.experimental.EventsExecutor``
  spinning only the companion node, its one-argument callbacks collecting the bytes (it passes no
  message info in rclpy 7.1, so the receive times are 0, unknown); measured against ``waitset`` at
  1 kHz under load by ``bench/input_executor.py`` (docs/input-path.md): 1.9-8x the node's CPU per
  message, so not the default;
* ``executor`` (public API only, any rclpy): a ``SingleThreadedExecutor`` spinning only the companion
  node in the thread, its callbacks collecting the bytes.

``DOV_ALIGN_INPUT`` (``auto`` by default, ``waitset``, ``events``, ``executor``, or ``callbacks``, which
makes :func:`make_pump` give None: the node's own executor callbacks) chooses; ``auto`` takes ``waitset``
where the version check passes (``waitset`` too: the private calls are never used on another rclpy).
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from contextlib import ExitStack
from importlib import metadata

from .qos_match import RELIABLE, QosMatcher, sensor_profile

__all__ = [
    "IMU_TOPIC", "JOINT_TOPIC", "MODES", "InputPump", "make_pump", "requested_mode", "waitset_supported",
]

MODE_ENV = "DOV_ALIGN_INPUT"
MODES = ("auto", "waitset", "events", "executor", "callbacks")
WAITSET_RCLPY = ("7.1.",)  # rclpy versions whose private wait-set calls the fast path was written for
WAIT_TIMEOUT_S = 0.1  # the thread looks at its stop flag at least this often
BATCH_PERIOD_S = 0.005  # shortest time between two deliveries
QOS_CHECK_S = 1.0
TAKE_LIMIT = 10_000  # messages taken from one subscription per wake-up
IMU_TOPIC = "imu/data_raw"
JOINT_TOPIC = "turntable/joint_states"


def rclpy_version() -> str | None:
    """The installed rclpy's version (its distribution has several names), or None."""
    for dist in ("rclpy", "ros-jazzy-rclpy", "ros-rclpy"):
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue
    return None


def waitset_supported() -> tuple[bool, str]:
    """(usable, why) for the fast path: a known rclpy version that has the calls it uses."""
    version = rclpy_version()
    if version is None or not version.startswith(WAITSET_RCLPY):
        return False, f"rclpy {version} is not one of {', '.join(v + 'x' for v in WAITSET_RCLPY)}"
    try:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    except ImportError as exc:
        return False, str(exc)
    if not hasattr(_rclpy, "WaitSet"):
        return False, "rclpy has no _rclpy.WaitSet"
    return True, f"rclpy {version}"


def requested_mode(mode: str | None = None) -> str:
    """``mode``, else ``$DOV_ALIGN_INPUT``, else ``auto``; ValueError for an unknown one."""
    mode = (mode or os.environ.get(MODE_ENV) or "auto").strip().lower()
    if mode not in MODES:
        raise ValueError(f"{MODE_ENV}={mode!r}: expected one of {', '.join(MODES)}")
    return mode


class _Stream:
    """One input topic: its subscription on the companion node and the matcher of its QoS."""

    def __init__(self, pump: InputPump, msg_type, topic: str):
        self.pump, self.msg_type, self.topic = pump, msg_type, topic
        self.pending: list[bytes] = []  # executor mode: what the callback got
        self.pending_rx: list[int] = []  # and when the middleware received each (ns, system clock)
        self.sub = None
        self.matcher: QosMatcher | None = None
        self.subscribe(RELIABLE)

    def subscribe(self, reliability: str) -> None:
        node, old = self.pump.node, self.sub
        # EventsExecutor (rclpy 7.1) calls only one-argument callbacks: no message info there
        callback = self._on_bytes if self.pump.mode == "events" else self._on_message
        self.sub = node.create_subscription(self.msg_type, self.topic, callback,
                                            sensor_profile(reliability, self.pump.depth),
                                            raw=True, event_callbacks=self.pump.events)
        if old is not None:
            if self.pump.mode == "waitset":  # what the old one still holds goes out with the next take
                raws, rx = self._take_from(old)
                self.pending.extend(raws)
                self.pending_rx.extend(rx)
            node.destroy_subscription(old)
        if self.matcher is None:
            self.matcher = QosMatcher(node, self.sub.topic_name, reliability)

    def _on_message(self, raw: bytes, info) -> None:
        self.pending.append(raw)
        self.pending_rx.append(int(info.get("received_timestamp", 0)))

    def _on_bytes(self, raw: bytes) -> None:
        self.pending.append(raw)
        self.pending_rx.append(0)

    def take(self) -> tuple[list[bytes], list[int]]:
        """Waitset mode: the messages waiting (up to :data:`TAKE_LIMIT`), as the executor takes them,
        and when the middleware received each (ns, system clock; 0 unknown)."""
        raws, rx = self._take_from(self.sub)
        if self.pending:
            old, old_rx = self.collected()
            return old + raws, old_rx + rx
        return raws, rx

    def _take_from(self, sub) -> tuple[list[bytes], list[int]]:
        out: list[bytes] = []
        rx: list[int] = []
        handle = sub.handle
        take = handle.take_message
        with handle:
            while len(out) < TAKE_LIMIT:
                got = take(sub.msg_type, True)
                if got is None:
                    break
                out.append(got[0])
                rx.append(int(got[1].get("received_timestamp", 0)))
        return out, rx

    def collected(self) -> tuple[list[bytes], list[int]]:
        out, self.pending[:] = list(self.pending), []
        rx, self.pending_rx[:] = list(self.pending_rx), []
        return out, rx


class InputPump:
    """The thread that reads both streams and calls ``on_batch(imu_raws, joint_raws, imu_received_ns)``
    under ``lock``."""

    def __init__(self, parent, imu_type, joint_type, depth: int,
                 on_batch: Callable[[list[bytes], list[bytes], list[int]], None], lock, mode: str = "waitset",
                 on_error: Callable[[BaseException], None] | None = None,
                 on_info: Callable[[str], None] | None = None, batch_period_s: float = BATCH_PERIOD_S):
        import rclpy
        from rclpy.event_handler import SubscriptionEventCallbacks

        self.mode, self.depth, self.lock = mode, int(depth), lock
        self.batch_period_s = float(batch_period_s)
        self.on_batch, self.on_error, self.on_info = on_batch, on_error, on_info
        self.context = parent.context
        self.events = SubscriptionEventCallbacks(use_default_callbacks=False)
        name = f"{parent.get_name()}_input"
        self.node = rclpy.create_node(name, namespace=parent.get_namespace(), context=self.context,
                                      cli_args=["--ros-args", "-r", f"__node:={name}"],
                                      start_parameter_services=False, enable_rosout=False)
        self.imu = _Stream(self, imu_type, IMU_TOPIC)
        self.joint = _Stream(self, joint_type, JOINT_TOPIC)
        self._stop = threading.Event()
        # EventsExecutor takes no guard conditions: there stop() wakes the executor itself
        self._wake = None if mode == "events" else self.node.create_guard_condition(lambda: None)
        self._executor = None
        self._thread = threading.Thread(target=self._run, name="alignment_input", daemon=True)
        self.wakeups = 0
        self.qos_changes = 0
        self.turntable_drained = -math.inf
        """When (time.monotonic) the turntable queue was last found empty: every turntable message the
        middleware had received by then has been delivered (what the node's wall-clock margin counts to)."""
        self.error: BaseException | None = None

    # ------------------------------------------------------------------ control
    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the thread (before the context shuts down, so it never reads a dead context)."""
        self._stop.set()
        try:
            if self._wake is not None:
                self._wake.trigger()
            elif self._executor is not None:
                self._executor.wake()
        except Exception:  # the context is already gone: the thread notices by itself
            pass
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=timeout)

    def destroy(self) -> None:
        self.stop()
        try:
            self.node.destroy_node()
        except Exception:  # already destroyed with the context
            pass

    def publishers(self, topic: str) -> int:
        """Publishers of ``imu/data_raw`` or ``turntable/joint_states`` at the last check (about 1 s old)."""
        return (self.imu if topic == IMU_TOPIC else self.joint).matcher.publishers

    def reliability(self, topic: str) -> str:
        return (self.imu if topic == IMU_TOPIC else self.joint).matcher.reliability

    @property
    def stopping(self) -> bool:
        return self._stop.is_set() or not self.context.ok()

    # ------------------------------------------------------------------ the thread
    def _run(self) -> None:
        try:
            if self.mode == "waitset":
                self._run_waitset()
            elif self.mode == "events":
                self._run_events()
            else:
                self._run_executor()
        except BaseException as exc:
            if not self.stopping:  # a real failure, not the context shutting down under us
                self.error = exc
                self._report(exc)

    def _report(self, exc: BaseException) -> None:
        if self.on_error is not None:
            self.on_error(exc)
        else:
            raise exc

    def _deliver(self, imus: tuple[list[bytes], list[int]], joints: tuple[list[bytes], list[int]],
                 pause: bool = True) -> None:
        if not (imus[0] or joints[0]):
            return
        t0 = time.monotonic()
        try:
            with self.lock:
                self.on_batch(imus[0], joints[0], imus[1])
        except Exception as exc:  # a bug must not silently stop the input path
            if self.stopping:
                return
            self._report(exc)
        rest = self.batch_period_s - (time.monotonic() - t0)
        if pause and rest > 0.0:
            self._stop.wait(rest)  # let the next messages gather (stop still wakes it at once)

    def _check_qos(self, now: float) -> None:
        if now < self._next_check:
            return
        self._next_check = now + QOS_CHECK_S
        for s in (self.imu, self.joint):
            if s.matcher.check():
                self.qos_changes += 1
                s.subscribe(s.matcher.reliability)
                if self.on_info is not None:
                    self.on_info(f"{s.matcher.topic}: publishers offer {', '.join(s.matcher.offered)}; "
                                 f"subscription re-created {s.matcher.reliability}")

    def _run_waitset(self) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        ws = _rclpy.WaitSet(2, 1, 0, 0, 0, 0, self.context.handle)
        streams = (self.imu, self.joint)
        self._next_check = 0.0
        timeout_ns = int(WAIT_TIMEOUT_S * 1e9)
        while not self.stopping:
            self._check_qos(time.monotonic())
            with ExitStack() as stack:
                for s in streams:
                    stack.enter_context(s.sub.handle)
                stack.enter_context(self._wake.handle)
                ws.clear_entities()
                for s in streams:
                    ws.add_subscription(s.sub.handle)
                ws.add_guard_condition(self._wake.handle)
                ws.wait(timeout_ns)
            if self.stopping:
                return
            self.wakeups += 1
            # The IMU queue first: every turntable message that arrived before the last IMU message
            # taken is in this delivery (pairing decides on stamps, but a turntable message left for the
            # next delivery could let an IMU sample look uncovered to a loaded node).
            imus = self.imu.take()
            t_joint = time.monotonic()
            joints = self.joint.take()
            if len(joints[0]) < TAKE_LIMIT:
                self.turntable_drained = t_joint
            self._deliver(imus, joints)

    def _run_executor(self) -> None:
        from rclpy.executors import SingleThreadedExecutor

        # No pause between deliveries: each spin takes one message, so waiting would only slow the reading.
        self._spin(SingleThreadedExecutor(context=self.context), pause=False)

    def _run_events(self) -> None:
        """As :meth:`_run_executor`, with rclpy's EventsExecutor; a pause between deliveries (the
        messages wait in the subscriptions meanwhile), as in ``waitset`` mode."""
        from rclpy.experimental import EventsExecutor

        self._executor = EventsExecutor(context=self.context)
        self._spin(self._executor, pause=True)

    def _spin(self, executor, pause: bool) -> None:
        """Spin ``executor`` on the input node: wait for a message, then take the backlog one callback
        per spin, without waiting, for one batch period at most (at 1 kHz a spin may take as long as
        the next message takes to come), and deliver it."""
        executor.add_node(self.node)
        self._next_check = 0.0
        try:
            while not self.stopping:
                self._check_qos(time.monotonic())
                executor.spin_once(timeout_sec=WAIT_TIMEOUT_S)
                self.wakeups += 1
                until = time.monotonic() + self.batch_period_s
                for _ in range(TAKE_LIMIT):
                    n = len(self.imu.pending) + len(self.joint.pending)
                    t_spin = time.monotonic()
                    executor.spin_once(timeout_sec=0.0)
                    if len(self.imu.pending) + len(self.joint.pending) == n:
                        self.turntable_drained = t_spin  # nothing left to take at t_spin
                        break
                    if time.monotonic() > until:
                        break
                if self.stopping:
                    return
                imus = self.imu.collected()
                self._deliver(imus, self.joint.collected(), pause=pause)
        finally:
            executor.remove_node(self.node)
            executor.shutdown(timeout_sec=0.0)


def make_pump(parent, imu_type, joint_type, depth: int, on_batch, lock, mode: str | None = None,
              on_error=None, on_info=None, batch_period_s: float = BATCH_PERIOD_S) -> InputPump | None:
    """The :class:`InputPump` of ``parent`` in the requested mode (:func:`requested_mode`): ``auto`` and
    ``waitset`` give ``waitset`` only where :func:`waitset_supported`, else ``executor``; None for
    ``callbacks``."""
    mode = requested_mode(mode)
    if mode == "callbacks":
        return None
    if mode in ("auto", "waitset"):
        ok, why = waitset_supported()
        if not ok and on_info is not None:
            on_info(f"input thread: public executor, not the wait-set fast path ({why})")
        mode = "waitset" if ok else "executor"
    return InputPump(parent, imu_type, joint_type, depth, on_batch, lock, mode, on_error, on_info,
                     batch_period_s)
