"""The names of the message types the bag tools handle and where a bag's truth sidecar is: what the replay
needs without importing a typestore (:mod:`.messages`) or a writer (:mod:`.writer`)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["IMU", "JOINT_STATE", "NAVSATFIX", "QUATERNION_STAMPED", "truth_path_of"]

IMU = "sensor_msgs/msg/Imu"
JOINT_STATE = "sensor_msgs/msg/JointState"
QUATERNION_STAMPED = "geometry_msgs/msg/QuaternionStamped"
NAVSATFIX = "sensor_msgs/msg/NavSatFix"


def truth_path_of(bag: str | Path) -> Path:
    """The truth sidecar of a bag: ``<BAG>.truth.json`` beside the bag folder."""
    bag = Path(bag)
    return bag.with_name(bag.name.rstrip("/") + ".truth.json")
