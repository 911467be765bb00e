"""Helpers shared by the test modules: paths, running ``dov-align`` (in this process or its own), short
scenarios, the one event format of the feeds (``sample_events``, ``feed_stream``, ``replay_events``)."""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
from pathlib import Path

import yaml

from harness import pick_domain
from imu_sim_ros.config import load_sim_config
from imu_sim_ros.simulator import Simulator

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
SHARED_DATA = ROOT.parent / "shared" / "data"
TABLE1 = ROOT / "config" / "sim_table1.yaml"

# imu section overrides that switch every sensor error off
ERROR_FREE = {
    "gyro_drift_dph": [0.0, 0.0, 0.0],
    "gyro_arw_dpsh": [0.0, 0.0, 0.0],
    "accel_bias_ug": [0.0, 0.0, 0.0],
    "accel_vrw_ug_rthz": [0.0, 0.0, 0.0],
    "gyro_scale_ppm": [0.0, 0.0, 0.0],
    "accel_scale_ppm": [0.0, 0.0, 0.0],
    "gyro_misalignment_arcsec": [0.0] * 6,
    "accel_misalignment_arcsec": [0.0] * 6,
    "accel_lever_arm_m": [[0.0] * 3] * 3,
    "encoder_noise_arcsec": 0.0,
    "noise": False,
}


def cli_env() -> dict[str, str]:
    """Environment for a ``dov-align`` subprocess: this source tree, LOCALHOST discovery, a private domain."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(pick_domain("session"))
    return env


def run_cli(*args: object) -> subprocess.CompletedProcess:
    """``dov-align ARGS`` called in this process (``offline.cli.main``: no interpreter start, no import
    of numpy/rosbags/matplotlib per call), its exit status and captured stdout/stderr as a
    CompletedProcess. Where the real process is what is tested (its exit status, everything on its
    stderr), use :func:`run_cli_process`."""
    from dov_align_ros.offline.cli import main

    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse: --help (0), a usage error (2)
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return subprocess.CompletedProcess(["dov-align", *argv], code, out.getvalue(), err.getvalue())


def run_cli_process(*args: object, timeout: float = 900) -> subprocess.CompletedProcess:
    """``dov-align ARGS`` in a process of its own (``python -m dov_align_ros.offline.cli``)."""
    return subprocess.run([sys.executable, "-m", "dov_align_ros.offline.cli", *map(str, args)],
                          capture_output=True, text=True, env=cli_env(), timeout=timeout)


def short_sim_dict(duration_s: float = 40.0, rest_s: float = 10.0, move_deg: float = 300.0,
                   move_s: float = 30.0) -> dict:
    """config/sim_table1.yaml shortened: still for ``rest_s``, then ``move_deg`` in ``move_s``."""
    data = yaml.safe_load((ROOT / "config" / "sim_table1.yaml").read_text())
    data["time"]["duration_s"] = duration_s
    data["turntable"]["sequence"] = [{"rest_s": rest_s}, {"move_deg": move_deg, "duration_s": move_s}]
    return data


def short_sim(**kw: float) -> Simulator:
    return Simulator(load_sim_config(short_sim_dict(**kw)))


def direct_result(sim_config, params_file, seed: int | None = None):
    """The stream fed directly with the simulator's samples (joint k, then IMU k), as ``dov-align replay``
    feeds a bag: what a node on one host gives for the same run. Returns (simulator, final result)."""
    from dov_align_ros.core.config import AlignmentConfig
    from dov_align_ros.offline.replay import load_params_file

    sim = Simulator(load_sim_config(sim_config), seed=seed)
    return sim, stream_result(sim, AlignmentConfig.from_params(load_params_file(params_file).alignment))


def sample_events(blk, names=("turntable",), frame_id: str = "imu_link") -> list[tuple]:
    """The messages of simulator samples as a driver sends them, joint k then IMU k:
    ``("j", stamp_ns, names, [theta])`` and ``("i", stamp_ns, omega_p, f_p, frame_id)`` (lists of floats).
    The one event format of the tests: ``feed_stream`` gives it to core.stream, ``harness.Feeder.send``
    publishes it to a node."""
    ev: list[tuple] = []
    omega, force, theta = blk.omega_p.tolist(), blk.f_p.tolist(), blk.theta.tolist()
    for k, t in enumerate(blk.stamp_ns.tolist()):
        ev.append(("j", t, list(names), [theta[k]]))
        ev.append(("i", t, omega[k], force[k], frame_id))
    return ev


def feed_stream(stream, events, process_every: int = 0):
    """Give ``events`` (see ``sample_events``; None: a message dropped) to a core.stream
    ``AlignmentStream`` in order, calling ``process()`` after every ``process_every``-th event (0: never);
    returns the stream."""
    for i, e in enumerate(events):
        if e is None:
            pass
        elif e[0] == "j":
            stream.add_joint(e[1], e[2], e[3])
        else:
            stream.add_imu(e[1], e[2], e[3], e[4])
        if process_every and i % process_every == 0:
            stream.process()
    return stream


def replay_events(events, cfg, truth, process_every: int = 0):
    """The final result of core.stream fed ``events`` in order (as ``dov-align replay`` feeds a bag), site
    and reference from the simulator's ``truth``."""
    from dov_align_ros.core.stream import AlignmentStream

    stream = AlignmentStream(cfg)
    stream.set_site(truth.lat_deg, truth.lon_deg, truth.h_m)
    stream.set_reference(truth.q_bn_xyzw)
    return feed_stream(stream, events, process_every).finish()


def stream_result(sim: Simulator, cfg):
    """The final result of core.stream fed the simulator's samples one message at a time, joint k
    then IMU k, site and reference from the truth."""
    return replay_events(sample_events(sim.all_samples()), cfg, sim.truth, process_every=1000)


def damage_storage(f: Path, damage: str) -> None:
    """Damage a bag's storage file: ``truncate_half``, ``truncate_tail`` (the last 100 bytes cut),
    ``empty``, or 256 bytes of 0xff written at the head (``garble_head``), the middle (``garble_middle``) or
    a fraction of the size (``garble_0.3``), on a 4096-byte page boundary."""
    size = f.stat().st_size
    if damage == "truncate_half":
        os.truncate(f, size // 2)
    elif damage == "truncate_tail":
        os.truncate(f, size - 100)
    elif damage == "empty":
        os.truncate(f, 0)
    else:
        where = damage.split("_")[1]
        frac = 0.0 if where == "head" else 0.5 if where == "middle" else float(where)
        with f.open("r+b") as fh:
            fh.seek(int(size * frac) // 4096 * 4096)
            fh.write(b"\xff" * 256)
