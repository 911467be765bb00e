"""Writing rosbag2 files (metadata version 9, sqlite3 or mcap) with recorded QoS profiles.

:class:`BagWriter` wraps :class:`rosbags.rosbag2.Writer` so that a failed write leaves no half bag
behind; :func:`write_simulation` turns a :class:`imu_sim_ros.simulator.Simulator` into the bag of the
simulator's topics (``/imu/data_raw``, ``/turntable/joint_states``, ``/reference/attitude``, ``/fix``)
plus a truth sidecar ``<BAG>.truth.json``.
"""

from __future__ import annotations

import shutil
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer

from ..core.errors import BagError
from ..core.units import ARCSEC
from . import messages as m
from .msgtypes import truth_path_of

__all__ = [
    "LATCHED", "RELIABLE", "STORAGES", "BagWriter", "qos_profile", "SimulationBag", "truth_dict",
    "truth_path_of", "write_simulation",
]

_ZERO_TIME = QosTime(0, 0)


def qos_profile(durability: str = "volatile", reliability: str = "reliable", depth: int = 10) -> Qos:
    """A QoS profile as ``ros2 bag record`` stores it in ``offered_qos_profiles``."""
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=depth,
        reliability=QosReliability[reliability.upper()],
        durability=QosDurability[durability.upper()],
        deadline=_ZERO_TIME,
        lifespan=_ZERO_TIME,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=_ZERO_TIME,
        avoid_ros_namespace_conventions=False,
    )


RELIABLE = qos_profile()
LATCHED = qos_profile("transient_local")

STORAGES = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}


class BagWriter:
    """A new rosbag2 (version 9) being written; on an exception inside ``with`` the folder is removed."""

    def __init__(self, path: str | Path, storage: str = "sqlite3") -> None:
        self.path = Path(path)
        if storage not in STORAGES:
            raise BagError(f"unknown storage {storage!r} (choose sqlite3 or mcap)")
        if self.path.exists() or self.path.is_symlink():
            raise BagError(f"output {self.path} exists already; not overwriting")
        if not self.path.parent.is_dir():
            raise BagError(f"output folder {self.path.parent} does not exist")
        self._writer = Writer(self.path, version=9, storage_plugin=STORAGES[storage])
        self._connections: dict[str, Any] = {}

    def __enter__(self) -> BagWriter:
        try:
            self._writer.open()
        except Exception as exc:
            raise BagError(f"cannot create bag {self.path}: {exc}") from exc
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self._writer.close()
            return
        try:
            self._writer.abort()
        except Exception:
            pass
        shutil.rmtree(self.path, ignore_errors=True)

    def add_topic(self, topic: str, msgtype: str, qos: Qos | list[Qos] = RELIABLE) -> None:
        """Register ``topic`` of ``msgtype`` (a type of rosbags' Jazzy typestore) with its QoS."""
        profiles = qos if isinstance(qos, list) else [qos]
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=m.TYPESTORE, offered_qos_profiles=profiles)

    def write(self, topic: str, timestamp_ns: int, msg: Any) -> None:
        """Serialize and write one message (rosbags message object) at bag time ``timestamp_ns``."""
        self._writer.write(self._connections[topic], int(timestamp_ns), m.serialize(msg))

    def write_raw(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        self._writer.write(self._connections[topic], int(timestamp_ns), data)


# ------------------------------------------------------------------------------------------------
# the simulator's bag
@dataclass(frozen=True)
class SimulationBag:
    """What :func:`write_simulation` wrote."""

    path: Path
    truth_path: Path
    n_samples: int
    duration_s: float
    truth: dict[str, Any]


def truth_dict(truth: Any, bag_name: str = "", motion: dict[str, Any] | None = None, imu: Any = None
               ) -> dict[str, Any]:
    """The sidecar keys (as in ``shared/data/continuous_45n.truth.json``) of a simulator ``Truth``;
    ``q_bn_xyzw`` and the Euler angles are the reference attitude (the base's mean over the run, before a
    bump), ``motion`` the simulator's ``motion_summary()`` when given; with the simulator's ``imu``
    configuration also its constant sensor biases (``gyro_drift_dph``, ``accel_bias_ug``, in p)."""
    biases = {} if imu is None else {"gyro_drift_dph": [float(v) for v in imu.gyro_drift_dph],
                                     "accel_bias_ug": [float(v) for v in imu.accel_bias_ug]}
    out = {
        "bag": bag_name,
        "eta_arcsec": float(truth.eta_rad) / ARCSEC,
        "xi_arcsec": float(truth.xi_rad) / ARCSEC,
        "q_bn_xyzw": [float(v) for v in truth.q_bn_xyzw],
        "lat_deg": float(truth.lat_deg),
        "lon_deg": float(truth.lon_deg),
        "h_m": float(truth.h_m),
        "dg_mgal": float(truth.dg_mps2) * 1e5,
        "pitch_deg": float(truth.pitch_deg),
        "roll_deg": float(truth.roll_deg),
        "heading_deg": float(truth.heading_deg),
        **biases,
    }
    if motion is not None:
        out["motion"] = motion
    return out


def write_simulation(sim: Any, out: str | Path, storage: str = "sqlite3", progress: bool | None = None,
                     namespace: str = "", block_size: int = 10000,
                     on_block: Callable[[Any], None] | None = None) -> SimulationBag:
    """Write the simulator's topics into a new bag ``out`` and its truth sidecar.

    Bag timestamps equal the sample stamps (simulated time). The reference attitude and the fix are
    written once, at the first sample's stamp, before it, with transient-local QoS recorded.
    ``progress`` None: a tqdm bar on stderr when it is a terminal.
    """
    from tqdm import tqdm

    from .jsonio import write_json_atomic

    out = Path(out)
    sidecar = truth_path_of(out)
    if sidecar.exists():
        raise BagError(f"output {sidecar} exists already; not overwriting")
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    t_imu, t_joint = f"{ns}/imu/data_raw", f"{ns}/turntable/joint_states"
    t_ref, t_fix = f"{ns}/reference/attitude", f"{ns}/fix"
    truth = sim.truth
    start = int(sim.start_ns)
    n_total = int(sim.n_samples)
    show = sys.stderr.isatty() if progress is None else progress
    written = 0
    with BagWriter(out, storage) as bag:
        bag.add_topic(t_imu, m.IMU, RELIABLE)
        bag.add_topic(t_joint, m.JOINT_STATE, RELIABLE)
        bag.add_topic(t_ref, m.QUATERNION_STAMPED, LATCHED)
        bag.add_topic(t_fix, m.NAVSATFIX, LATCHED)
        bag.write(t_ref, start, m.quaternion_stamped_msg(start, truth.q_bn_xyzw, "enu"))
        bag.write(t_fix, start, m.navsatfix_msg(start, truth.lat_deg, truth.lon_deg, truth.h_m))
        with tqdm(total=n_total, unit="sample", desc="simulate", file=sys.stderr, disable=not show,
                  dynamic_ncols=True) as bar:
            for block in sim.blocks(block_size):
                if on_block is not None:
                    on_block(block)
                stamps = block.stamp_ns.tolist()
                w, f = block.omega_p.tolist(), block.f_p.tolist()
                th, thd = block.theta.tolist(), block.theta_dot.tolist()
                for k, stamp in enumerate(stamps):
                    bag.write(t_imu, stamp, m.imu_msg(stamp, w[k], f[k]))
                    bag.write(t_joint, stamp, m.joint_state_msg(stamp, ["turntable"], [th[k]], [thd[k]]))
                written += len(stamps)
                bar.update(len(stamps))
    info = truth_dict(truth, out.name, sim.motion_summary(), sim.cfg.imu)
    write_json_atomic(sidecar, info)
    rate = float(sim.rate_hz)
    return SimulationBag(out, sidecar, written, written / rate if rate > 0 else 0.0, info)
