"""Subscription QoS of the sensor streams, matched to what their publishers offer (as ``ros2 bag record``).

A best-effort reader loses whatever the network or a busy reader cannot keep up with, even from a
reliable writer; a reliable reader gets nothing from a best-effort writer (incompatible QoS). So, like
the recorder, the subscription asks for RELIABLE when every known publisher of the topic offers it and
for BEST_EFFORT as soon as one offers best effort only. With no publisher known yet it asks for
RELIABLE (drivers and the simulator publish reliable, REP-2003), and it is re-created when the
publishers' offer changes (:meth:`QosMatcher.check`, called about once a second by the input thread).

History depth: :data:`DEPTH_S` seconds at the highest supported rate, :data:`MAX_RATE_HZ` (the
``imu_qos_depth`` parameter overrides it): the reader keeps that much when the node falls behind
(a CPU stall, a burst) before the oldest samples are overwritten: 10 s, so a node stalled for 5 s at
1 kHz loses nothing (with a publisher that keeps as much; ``imu_sim_node`` keeps 10 s of its rate).
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = [
    "DEFAULT_DEPTH", "DEPTH_S", "MAX_RATE_HZ", "QosMatcher", "matched_reliability", "sensor_profile"
]

MAX_RATE_HZ = 1000.0
DEPTH_S = 10.0
DEFAULT_DEPTH = int(MAX_RATE_HZ * DEPTH_S)  # 10000 (core.node_params: imu_qos_depth)
RELIABLE, BEST_EFFORT = "reliable", "best_effort"


def matched_reliability(offered: Iterable[str], current: str) -> str:
    """The reliability to subscribe with for publishers offering ``offered`` (``"reliable"`` or
    ``"best_effort"`` each): reliable when all are, best effort when one is not, ``current`` when none."""
    offered = list(offered)
    if not offered:
        return current
    return RELIABLE if all(o == RELIABLE for o in offered) else BEST_EFFORT


def sensor_profile(reliability: str, depth: int):
    """Keep-last ``depth``, volatile, with ``reliability``: the profile of an input subscription."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    rel = ReliabilityPolicy.RELIABLE if reliability == RELIABLE else ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth), reliability=rel,
                      durability=DurabilityPolicy.VOLATILE)


def _name(policy) -> str:
    from rclpy.qos import ReliabilityPolicy

    return RELIABLE if policy == ReliabilityPolicy.RELIABLE else BEST_EFFORT


class QosMatcher:
    """Tracks the publishers of one topic for one subscription: their count and the reliability to use."""

    def __init__(self, node, topic: str, reliability: str = RELIABLE):
        self.node = node
        self.topic = topic  # fully resolved (the subscription's topic_name)
        self.reliability = reliability
        self.publishers = 0
        self.offered: list[str] = []

    def check(self) -> bool:
        """Look at the topic's publishers; True when the subscription must be re-created with
        :attr:`reliability` (it has changed)."""
        infos = self.node.get_publishers_info_by_topic(self.topic)
        self.offered = [_name(i.qos_profile.reliability) for i in infos]
        self.publishers = len(infos)
        want = matched_reliability(self.offered, self.reliability)
        if want == self.reliability:
            return False
        self.reliability = want
        return True
