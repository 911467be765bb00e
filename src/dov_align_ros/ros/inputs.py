"""The node's two sensor subscriptions, read in their own thread, handed over as decoded tuples.

``on_batch(imus, joints)`` is called under the node's lock with ``imus`` = ``[(stamp_ns, frame_id,
omega, f, message)]`` and ``joints`` = ``[(stamp_ns, names, positions)]``, in the order they were taken.
The order does not matter downstream (pairing is by stamp, :mod:`~dov_align_ros.core.ingest`).
"""

from __future__ import annotations

from collections.abc import Callable

from sensor_msgs.msg import Imu, JointState

from .input_pump import make_pump
from .runtime import sensor_qos


def _stamp(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


class InputStreams:
    def __init__(self, node, depth: int, on_batch: Callable, lock, on_error: Callable[[BaseException], None]):
        import rclpy

        self._node = node
        self._on_batch = on_batch
        self._busy = False
        qos = sensor_qos(depth)
        # Same namespace and global remappings as the node; its own name even under a global __node:=.
        name = f"{node.get_name()}_input"
        self._inode = rclpy.create_node(name, context=node.context,
                                        cli_args=["--ros-args", "-r", f"__node:={name}"],
                                        start_parameter_services=False, enable_rosout=False)
        self.sub_joint = self._inode.create_subscription(JointState, "turntable/joint_states",
                                                         lambda m: None, qos)
        self.sub_imu = self._inode.create_subscription(Imu, "imu/data_raw", lambda m: None, qos)
        self._pump = make_pump(node.context, [self.sub_joint, self.sub_imu], self._handle, lock, on_error)
        self.mode = "thread" if self._pump is not None else "executor"
        if self._pump is None:  # rclpy without the wait-set calls: one executor callback per message
            self._inode.destroy_node()
            self._inode = node
            self.sub_joint = node.create_subscription(JointState, "turntable/joint_states",
                                                      lambda m: self._handle([[m], []]), qos)
            self.sub_imu = node.create_subscription(Imu, "imu/data_raw", lambda m: self._handle([[], [m]]),
                                                    qos)

    def _handle(self, batches) -> None:
        joints, imus = batches
        self._busy = bool(joints or imus)
        ji = [(_stamp(m.header), list(m.name), list(m.position)) for m in joints]
        ii = []
        for m in imus:
            w, f = m.angular_velocity, m.linear_acceleration
            ii.append((_stamp(m.header), m.header.frame_id, (w.x, w.y, w.z), (f.x, f.y, f.z), m))
        self._on_batch(ii, ji)

    def publish_imu(self, pub, msg, q_xyzw, cov) -> None:
        if q_xyzw is not None:
            o = msg.orientation
            o.x, o.y, o.z, o.w = q_xyzw
        msg.orientation_covariance = cov
        pub.publish(msg)

    def imu_publishers(self) -> int:
        return self._inode.count_publishers(self.sub_imu.topic_name)

    def idle(self) -> bool:
        """True once a wait found nothing new since the last call (the queues are drained)."""
        busy, self._busy = self._busy, False
        return not busy

    def start(self) -> None:
        if self._pump is not None:
            self._pump.start()

    def stop(self) -> None:
        if self._pump is not None:
            self._pump.stop()
            self._pump = None
            self._inode.destroy_node()
