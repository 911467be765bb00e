"""The node's two sensor streams as decoded tuples, from serialized messages (:mod:`.input_pump`, QoS
matched to the publishers by :mod:`.qos_match`, decoded by :mod:`..core.cdr`).

``on_batch(imus, joints)`` is called under the node's lock with ``imus`` = ``[(stamp_ns, frame_id, omega,
f, raw)]`` and ``joints`` = ``[(stamp_ns, names, positions)]``, in the order they were taken; the order
does not matter downstream (pairing is by stamp, :mod:`~dov_align_ros.core.ingest`). A message that is
not whole CDR is counted in :attr:`InputStreams.malformed` and dropped.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, JointState

from ..core import cdr
from .input_pump import IMU_TOPIC, JOINT_TOPIC, make_pump
from .runtime import sensor_qos

__all__ = ["InputStreams"]


def _decode_imu(raw: bytes):
    got = cdr.decode_imu(raw)
    if got is None:  # not little-endian CDR: the general decoder, re-serialized for imu/data
        m = deserialize_message(raw, Imu)
        w, f = m.angular_velocity, m.linear_acceleration
        raw = serialize_message(m)
        got = (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.header.frame_id,
               (w.x, w.y, w.z), (f.x, f.y, f.z))
    return (*got, raw)


def _decode_joint(raw: bytes):
    got = cdr.decode_joint_state(raw)
    if got is None:
        m = deserialize_message(raw, JointState)
        return m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, list(m.name), list(m.position)
    return got[0], got[1], got[2]


class InputStreams:
    def __init__(self, node, depth: int, on_batch: Callable, lock, on_error: Callable[[BaseException], None]):
        self._node = node
        self._on_batch = on_batch
        self._lock = lock
        self._busy = False
        self.malformed = 0
        self._pump = make_pump(node, Imu, JointState, depth, self._handle, lock, on_error=on_error,
                               on_info=node.get_logger().info)
        self.mode = self._pump.mode if self._pump is not None else "callbacks"
        if self._pump is None:  # DOV_ALIGN_INPUT=callbacks: the node's own executor, one callback each
            qos = sensor_qos(depth)
            self._sub_imu = node.create_subscription(Imu, IMU_TOPIC, lambda r: self._locked([r], []), qos,
                                                     raw=True)
            node.create_subscription(JointState, JOINT_TOPIC, lambda r: self._locked([], [r]), qos, raw=True)

    def _locked(self, imu_raws, joint_raws) -> None:
        with self._lock:
            self._handle(imu_raws, joint_raws)

    def _handle(self, imu_raws: list, joint_raws: list) -> None:
        self._busy = self._busy or bool(imu_raws or joint_raws)
        joints, imus = [], []
        for raws, out, decode in ((joint_raws, joints, _decode_joint), (imu_raws, imus, _decode_imu)):
            for raw in raws:
                try:
                    out.append(decode(raw))
                except Exception as exc:  # noqa: BLE001 - cdr.CdrError, or a deserializer's error
                    self.malformed += 1
                    if self.malformed == 1:
                        self._node.get_logger().warning(f"malformed message dropped ({exc}); counting")
        self._on_batch(imus, joints)

    @staticmethod
    def publish_imu(pub, raw: bytes, q_xyzw, cov) -> None:
        """imu/data: the input's bytes with the orientation (and its covariance) written in."""
        pub.publish(cdr.imu_with_orientation(raw, q_xyzw, [float(v) for v in cov]))

    def imu_publishers(self) -> int:
        if self._pump is not None:
            return self._pump.publishers(IMU_TOPIC)
        return self._node.count_publishers(self._sub_imu.topic_name)

    def drained_wall(self) -> float:
        """Monotonic time before the input thread last found both queues empty (callbacks: now): every
        message received before it has been handed to the node."""
        return time.monotonic() if self._pump is None else self._pump.drained_wall

    def idle(self) -> bool:
        """True when nothing arrived since the last call (the queues are drained)."""
        busy, self._busy = self._busy, False
        return not busy

    def start(self) -> None:
        if self._pump is not None:
            self._pump.start()

    def stop(self) -> None:
        if self._pump is not None:
            self._pump.destroy()
            self._pump = None
