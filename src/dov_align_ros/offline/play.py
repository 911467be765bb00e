"""Live playback of a bag with rclpy: every message on its topic, with the recorded timing.

Messages go out as the serialized CDR bytes stored in the bag (rclpy's raw publishing), so nothing is
converted and any message type whose Python package is installed can be played. Each topic is
offered with the reliability and durability it was recorded with (``offered_qos_profiles``; as
``ros2 bag play`` does: reliable/transient-local only when every recorded publisher offered it).
Timing follows the bag timestamps scaled by ``1 / rate``; ``/clock`` carries the bag time when asked.
SIGINT (Ctrl-C) stops playback cleanly.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos, QosDurability, QosReliability

from ..core.errors import BagError
from ..core.units import NS_PER_S, sec_nanosec
from .reader import BagReader, TopicInfo, name_matches

__all__ = ["MIN_DEPTH", "message_class", "play_bag", "PlayStats", "rclpy_qos"]

MIN_DEPTH = 1000  # publisher history: deep enough that a reliable subscriber catches up at rate 10


@dataclass
class PlayStats:
    """What a playback published."""

    messages: int = 0
    loops: int = 0
    topics: int = 0
    skipped_topics: tuple[str, ...] = ()
    interrupted: bool = False
    wall_s: float = 0.0


def message_class(msgtype: str) -> Any:
    """The rclpy message class of ``pkg/msg/Name``; :class:`BagError` when its package is missing."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError) as exc:
        raise BagError(f"message type {msgtype} is not installed") from exc


def rclpy_qos(profiles: tuple[Qos, ...], depth: int = MIN_DEPTH) -> Any:
    """rclpy QoSProfile offering what the recorded publishers offered (history keep-last ``depth``)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = bool(profiles) and all(p.reliability == QosReliability.RELIABLE for p in profiles)
    latched = bool(profiles) and all(p.durability == QosDurability.TRANSIENT_LOCAL for p in profiles)
    if not profiles:
        reliable = True
    recorded_depth = max((int(p.depth) for p in profiles), default=0)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max(depth, recorded_depth, 1),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def play_bag(path: str | Path, rate: float = 1.0, loop: bool = False, clock: bool = False,
             topics: list[str] | None = None, delay_s: float = 0.0, wait_for_subscribers_s: float = 0.0,
             log: Callable[[str], None] | None = None) -> PlayStats:
    """Publish the bag's messages live until the end (or forever with ``loop``) or SIGINT."""
    if not rate > 0.0:
        raise BagError(f"--rate must be > 0, got {rate}")
    log = log or (lambda text: print(text, file=sys.stderr))
    stats = PlayStats()
    with BagReader(path) as bag:
        chosen = bag.topics()
        if topics:
            chosen = [t for t in chosen if any(name_matches(t.name, w) for w in topics)]
            if not chosen:
                raise BagError(f"none of the topics {', '.join(topics)} is in the bag")
        classes: dict[str, Any] = {}
        skipped = []
        for t in chosen:
            try:
                classes[t.name] = message_class(t.msgtype)
            except BagError as exc:
                skipped.append(t.name)
                log(f"dov-align: warning: not playing {t.name}: {exc}")
        playable = [t for t in chosen if t.name in classes]
        if not playable:
            raise BagError("no topic of the bag can be played (message types not installed)")
        stats.skipped_topics = tuple(skipped)
        stats.topics = len(playable)
        _run(bag, playable, classes, rate, loop, clock, delay_s, wait_for_subscribers_s, stats, log)
    return stats


def _run(bag: BagReader, playable: list[TopicInfo], classes: dict[str, Any], rate: float, loop: bool,
         clock: bool, delay_s: float, wait_s: float, stats: PlayStats, log: Callable[[str], None]) -> None:
    import rclpy
    from rclpy.duration import Duration
    from rclpy.signals import SignalHandlerOptions

    previous = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    context = rclpy.Context()
    node = None
    started = time.monotonic()
    try:
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node(f"dov_align_play_{os.getpid()}", context=context,
                                 start_parameter_services=False)
        pubs = {t.name: node.create_publisher(classes[t.name], t.name, rclpy_qos(t.qos)) for t in playable}
        clock_pub = None
        if clock:
            from rclpy.qos import QoSProfile
            from rosgraph_msgs.msg import Clock
            clock_pub = node.create_publisher(Clock, "/clock", QoSProfile(depth=100))
        if wait_s > 0.0:
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline and any(p.get_subscription_count() == 0 for p in pubs.values()):
                time.sleep(0.02)
            missing = [n for n, p in pubs.items() if p.get_subscription_count() == 0]
            if missing:
                log(f"dov-align: warning: no subscriber after {wait_s:g} s on {', '.join(missing)}")
        if delay_s > 0.0:
            time.sleep(delay_s)
        started = time.monotonic()
        log(f"dov-align: playing {len(playable)} topic(s) at rate {rate:g}{', looping' if loop else ''}"
            " (Ctrl-C stops)")
        while True:
            _play_once(bag, playable, pubs, clock_pub, rate, stats)
            stats.loops += 1
            if not loop:
                break
        for pub in pubs.values():
            pub.wait_for_all_acked(Duration(seconds=2.0))
    except KeyboardInterrupt:
        stats.interrupted = True
    finally:
        stats.wall_s = time.monotonic() - started
        try:
            if node is not None:
                node.destroy_node()
            if context.ok():
                rclpy.shutdown(context=context)
        except KeyboardInterrupt:
            stats.interrupted = True
        except Exception:
            pass
        signal.signal(signal.SIGINT, previous)


def _play_once(bag: BagReader, playable: list[TopicInfo], pubs: dict[str, Any], clock_pub: Any,
               rate: float, stats: PlayStats) -> None:
    if clock_pub is not None:  # (Clock and Time are used only then)
        from builtin_interfaces.msg import Time
        from rosgraph_msgs.msg import Clock
    t0_bag: int | None = None
    t0_wall = time.monotonic()
    last_clock = None
    for topic, stamp, data in bag.messages(playable):
        if t0_bag is None:
            t0_bag, t0_wall = stamp, time.monotonic()
        due = t0_wall + (stamp - t0_bag) / NS_PER_S / rate
        wait = due - time.monotonic()
        if wait > 0.0:
            time.sleep(wait)
        if clock_pub is not None and stamp != last_clock:
            sec, nsec = sec_nanosec(stamp)
            clock_pub.publish(Clock(clock=Time(sec=sec, nanosec=nsec)))
            last_clock = stamp
        pubs[topic.name].publish(bytes(data))
        stats.messages += 1
