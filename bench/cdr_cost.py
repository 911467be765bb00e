"""Benchmark (not a test): per-message cost of the node's input decode and imu/data publish, old way
(rclpy message objects) against the serialized path (core/cdr.py).

    PYTHONPATH=src .venv/bin/python bench/cdr_cost.py [--n 20000]

Prints microseconds per message for: rclpy deserialize of an Imu (what a non-raw subscription costs
before the node sees the message) and the reads the node makes, against cdr.decode_imu (and the same
for a JointState); and for publishing imu/data (no subscriber, a private domain): orientation set on
the message + publish, against imu_with_orientation + publish of the bytes.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))
sys.path.insert(0, str(REPO / "test"))  # the node-test harness (test scaffolding, not shipped)


def per_call_us(fn, n: int) -> float:
    """Best of 3 runs of ``n`` calls, microseconds per call."""
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=20000, help="calls per figure (default 20000)")
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    import rclpy
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Imu, JointState

    from dov_align_ros.core import cdr
    from harness import pick_domain

    msg = Imu()
    msg.header.frame_id = "imu_link"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_700_000_000, 123
    msg.angular_velocity.x, msg.linear_acceleration.z = 1e-5, 9.8
    raw = serialize_message(msg)
    js = JointState()
    js.name, js.position, js.velocity = ["turntable"], [0.5], [0.1]
    raw_js = serialize_message(js)

    def old_decode():
        m = deserialize_message(raw, Imu)
        w, f = m.angular_velocity, m.linear_acceleration
        return m.header.stamp.sec, m.header.frame_id, (w.x, w.y, w.z), (f.x, f.y, f.z)

    q, cov = [0.1, 0.2, 0.3, 0.927], [1e-10, 0, 0, 0, 1e-10, 0, 0, 0, 1e-8]
    rows = [("Imu: rclpy deserialize + reads", per_call_us(old_decode, args.n)),
            ("Imu: cdr.decode_imu", per_call_us(lambda: cdr.decode_imu(raw), args.n)),
            ("JointState: rclpy deserialize", per_call_us(lambda: deserialize_message(raw_js, JointState),
                                                          args.n)),
            ("JointState: cdr.decode_joint_state", per_call_us(lambda: cdr.decode_joint_state(raw_js),
                                                               args.n)),
            ("Imu: cdr.imu_with_orientation", per_call_us(lambda: cdr.imu_with_orientation(raw, q, cov),
                                                          args.n))]

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=pick_domain("bench.cdr_cost"))
    try:
        node = rclpy.create_node("cdr_cost_bench", context=context)
        pub = node.create_publisher(Imu, "cdr_cost_bench/imu", 10)
        m = deserialize_message(raw, Imu)

        def old_publish():
            o = m.orientation
            o.x, o.y, o.z, o.w = q
            m.orientation_covariance = cov
            pub.publish(m)

        rows.append(("publish: message object (orientation set)", per_call_us(old_publish, args.n)))
        rows.append(("publish: imu_with_orientation + bytes",
                     per_call_us(lambda: pub.publish(cdr.imu_with_orientation(raw, q, cov)), args.n)))
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    for name, us in rows:
        print(f"  {name:45s} {us:7.2f} us/message")
    return 0


if __name__ == "__main__":
    sys.exit(main())
