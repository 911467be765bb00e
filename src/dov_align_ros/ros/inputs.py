"""The node's two sensor streams as serialized messages (:mod:`.input_pump`, QoS matched to the publishers by
:mod:`.qos_match`), handed on undecoded: the node feeds them to
:meth:`~dov_align_ros.core.stream.AlignmentStream.add_imu_cdr` / ``add_joint_cdr``, the decode path
``dov-align replay`` uses too (:mod:`..core.cdr`; a message that does not decode is counted there).

``on_batch(imu_raws, joint_raws, imu_received_ns)`` is called under the node's lock with the bytes in the
order they were taken (the IMU queue first, then the turntable's: a turntable message that came before an
IMU message is never left for a later batch) and when the middleware received each IMU message (ns,
system clock; 0 unknown); the order does not matter downstream (pairing is by stamp,
:mod:`~dov_align_ros.core.ingest`).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from sensor_msgs.msg import Imu, JointState

from ..core import cdr
from .input_pump import IMU_TOPIC, JOINT_TOPIC, make_pump
from .runtime import sensor_qos

__all__ = ["InputStreams"]


class InputStreams:
    def __init__(self, node, depth: int, on_batch: Callable, lock, on_error: Callable[[BaseException], None]):
        self._node = node
        self._on_batch = on_batch
        self._lock = lock
        self._busy = False
        self._pump = make_pump(node, Imu, JointState, depth, self._handle, lock, on_error=on_error,
                               on_info=node.get_logger().info)
        self.mode = self._pump.mode if self._pump is not None else "callbacks"
        if self._pump is None:  # DOV_ALIGN_INPUT=callbacks: the node's own executor, one callback each
            qos = sensor_qos(depth)
            self._sub_imu = node.create_subscription(
                Imu, IMU_TOPIC, lambda r, info: self._locked([r], [], [info.get("received_timestamp", 0)]),
                qos, raw=True)
            node.create_subscription(JointState, JOINT_TOPIC, lambda r: self._locked([], [r], []), qos,
                                     raw=True)

    def _locked(self, imu_raws, joint_raws, imu_rx) -> None:
        with self._lock:
            self._handle(imu_raws, joint_raws, imu_rx)

    def _handle(self, imu_raws: list, joint_raws: list, imu_rx: list) -> None:
        self._busy = self._busy or bool(imu_raws or joint_raws)
        self._on_batch(imu_raws, joint_raws, imu_rx)

    @staticmethod
    def publish_imu(pub, raw: bytes, q_xyzw, cov) -> None:
        """imu/data: the input's bytes with the orientation (and its covariance) written in."""
        pub.publish(cdr.imu_with_orientation(raw, q_xyzw, [float(v) for v in cov]))

    def turntable_drained(self) -> float:
        """time.monotonic() when every turntable message received so far had been delivered (the input
        thread last found the queue empty); in ``callbacks`` mode: now (best effort)."""
        return self._pump.turntable_drained if self._pump is not None else time.monotonic()

    def imu_publishers(self) -> int:
        if self._pump is not None:
            return self._pump.publishers(IMU_TOPIC)
        return self._node.count_publishers(self._sub_imu.topic_name)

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
