"""A consumer of the alignment node's outputs for test_two_hosts.py, run inside a network namespace.

``python two_host_consumer.py OUT.jsonl``: subscribes ``/diagnostics`` (default QoS) and
``alignment/dov``, ``alignment/attitude`` (reliable, transient-local) and appends one JSON line per
message to OUT (flushed at once) until SIGINT.
"""

from __future__ import annotations

import json
import sys


def main(argv: list[str]) -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    out = open(argv[1], "a", encoding="utf-8")  # noqa: SIM115 - closed at exit

    def write(doc: dict) -> None:
        out.write(json.dumps(doc) + "\n")
        out.flush()

    def stamp(h) -> int:
        return int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec)

    rclpy.init(args=argv)
    node = rclpy.create_node("two_host_consumer")
    latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

    def on_diag(msg) -> None:
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            if "phase" in values:
                level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
                write({"topic": "diagnostics", "level": level, "message": st.message, "values": values})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    node.create_subscription(Vector3Stamped, "alignment/dov", lambda m: write(
        {"topic": "dov", "stamp": stamp(m.header), "xyz": [m.vector.x, m.vector.y, m.vector.z]}), latched)
    node.create_subscription(QuaternionStamped, "alignment/attitude", lambda m: write(
        {"topic": "attitude", "stamp": stamp(m.header),
         "xyzw": [m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w]}), latched)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        out.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
