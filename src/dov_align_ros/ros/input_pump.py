"""The input path of ``alignment_node``: the IMU and turntable subscriptions, waited on in their own thread.

rclpy's Python executor rebuilds its wait set from every entity of the node (parameter services,
timers, publishers' event handlers...) on every cycle: about 0.2-0.4 ms per cycle here, i.e. most of a
core at 1 kHz with one cycle per message. :class:`InputPump` instead waits on a wait set holding only
the input subscriptions (and a guard condition to stop it), takes everything that is waiting, and hands
it to the node in one call, so a 1 kHz stream costs one short wake-up per message and a burst costs one
wake-up in all. The subscriptions live on a companion node ``<name>_input`` that is never added to an
executor (so nothing else takes their messages); it has the node's namespace and the global remappings.

It uses the same calls as ``rclpy.executors.Executor`` (``_rclpy.WaitSet``, ``take_message``). Where
they are not available :func:`make_pump` returns None and the node falls back to one executor callback
per message.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from contextlib import ExitStack

__all__ = ["TAKE_LIMIT", "WAIT_TIMEOUT_NS", "InputPump", "make_pump", "take_all"]

WAIT_TIMEOUT_NS = 100_000_000  # wake up at least every 100 ms to notice shutdown
TAKE_LIMIT = 10_000


def take_all(sub, limit: int = TAKE_LIMIT) -> list:
    """Messages waiting in ``sub`` (up to ``limit``), taken as the executor takes them."""
    out: list = []
    handle = sub.handle
    take = handle.take_message
    msg_type, raw = sub.msg_type, sub.raw
    try:
        with handle:
            while len(out) < limit:
                got = take(msg_type, raw)
                if got is None:
                    break
                out.append(got[0])
    except Exception:  # destroyed during shutdown
        pass
    return out


class InputPump:
    """A thread waiting on ``subs`` that calls ``handler(list_of_message_lists)`` under ``lock``."""

    def __init__(self, context, subs: list, handler: Callable[[list[list]], None], lock,
                 on_error: Callable[[BaseException], None] | None = None):
        from rclpy.guard_condition import GuardCondition
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        self._rclpy = _rclpy
        self.context = context
        self.subs = list(subs)
        self.handler = handler
        self.lock = lock
        self.on_error = on_error
        self._stop = threading.Event()
        self._gc = GuardCondition(None, None, context=context)
        self._thread = threading.Thread(target=self._run, name="alignment_input", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        try:
            self._gc.trigger()
        except Exception:
            pass
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=timeout)
        try:
            self._gc.destroy()
        except Exception:
            pass

    def _run(self) -> None:
        _rclpy = self._rclpy
        try:
            ws = _rclpy.WaitSet(len(self.subs), 1, 0, 0, 0, 0, self.context.handle)
        except Exception as exc:  # pragma: no cover - depends on the rclpy build
            if self.on_error:
                self.on_error(exc)
            return
        while not self._stop.is_set() and self.context.ok():
            try:
                with ExitStack() as stack:
                    for s in self.subs:
                        stack.enter_context(s.handle)
                    stack.enter_context(self._gc.handle)
                    ws.clear_entities()
                    for s in self.subs:
                        ws.add_subscription(s.handle)
                    ws.add_guard_condition(self._gc.handle)
                    ws.wait(WAIT_TIMEOUT_NS)
            except Exception:
                if self._stop.is_set() or not self.context.ok():
                    return
                raise
            if self._stop.is_set():
                return
            batches = [take_all(s) for s in self.subs]
            if any(batches):
                try:
                    with self.lock:
                        self.handler(batches)
                except Exception as exc:  # a bug must not silently stop the input path
                    if self.on_error:
                        self.on_error(exc)
                    else:
                        raise


def make_pump(context, subs: list, handler, lock, on_error=None) -> InputPump | None:
    """An :class:`InputPump`, or None when this rclpy lacks the calls it needs."""
    try:
        return InputPump(context, subs, handler, lock, on_error)
    except Exception:
        return None
