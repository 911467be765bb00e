"""ROS process plumbing shared by both nodes (no physics): start-up refusals, QoS profiles, the main loop.

It lives beside the simulator's node because the simulator imports nothing of the alignment; the
alignment's ``dov_align_ros.ros.runtime`` builds on it (its ``run_node`` refuses with the alignment's
own ``StartupError``). Nothing here knows either model.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

__all__ = [
    "StartupError", "latched_qos", "param_error_text", "reliable_qos", "run_node", "widen_int_overrides",
]


class StartupError(Exception):
    """A configuration the simulator node refuses at start-up: one line on stderr, exit status 2."""


def param_error_text(exc: Exception) -> str:
    """One line naming the parameter and the refused value (rclpy puts ``: <name>`` at the end)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    msg, sep, name = text.rpartition(": ")
    if sep and name and " " not in name:
        return f"parameter {name}: {msg}"
    return text


def reliable_qos(depth: int = 1000):
    """Reliable, volatile, keep-last ``depth``: live streams (REP-2003 publishers)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def latched_qos():
    """Reliable, transient-local, depth 1: values a late subscriber must still get."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def widen_int_overrides(node: Any, names: list[str]) -> None:
    """``coarse_s:=60`` (an integer) for a double parameter: take it as 60.0 instead of refusing it.

    Works on the node's parameter overrides before the parameters are declared.
    """
    from rclpy.parameter import Parameter

    overrides = getattr(node, "_parameter_overrides", None)
    if not isinstance(overrides, dict):
        return
    for name in names:
        p = overrides.get(name)
        if p is not None and p.type_ == Parameter.Type.INTEGER:
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(p.value))
        elif p is not None and p.type_ == Parameter.Type.INTEGER_ARRAY:
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in p.value])


def run_node(name: str, make_node: Callable[[], Any], args: list[str] | None = None,
             spin: Callable[[Any, Any], None] | None = None,
             refusals: tuple[type[Exception], ...] = (StartupError,)) -> int:
    """``rclpy.init``, build the node, spin until SIGINT or shutdown, clean up; the exit status.

    ``spin(executor, node)`` replaces ``executor.spin()`` when the node ends by itself. An exception of
    ``refusals`` raised while building the node is a refused configuration: its message on one line
    (``<name>: error: ...``) and status 2.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    _interrupt_once()
    try:
        rclpy.init(args=args)  # keyword-only in Jazzy
    except Exception as exc:  # rclpy's RCLError: a bad --ros-args (e.g. a missing or malformed params file)
        text = str(exc).split(", at /")[0]
        print(f"{name}: error: cannot start: {text}", file=sys.stderr)
        return 2
    node = None
    try:
        try:
            node = make_node()
        except refusals as exc:
            print(f"{name}: error: {exc}", file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        if spin is None:
            executor.spin()
        else:
            spin(executor, node)
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if node is not None:
            try:
                node.destroy_node()
            except Exception:
                pass
        rclpy.try_shutdown()


def _interrupt_once() -> None:
    """SIGINT raises KeyboardInterrupt the first time only.

    Ctrl-C under ``ros2 launch`` signals each node twice within milliseconds (the terminal's process
    group, then launch forwarding it); the second must not interrupt the clean-up. rclpy's own handler
    (installed by ``rclpy.init``) shuts the context down and chains to this one.
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return
    seen: list[int] = []

    def handler(signum, frame):
        if not seen:
            seen.append(signum)
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
