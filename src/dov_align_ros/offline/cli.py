"""``dov-align``: the offline command-line tool (simulate, replay, play, and the lead's extensions).

Every failure the user can cause (missing or corrupt bag, wrong topic, bad parameters file, existing
output, a file that cannot be read or written) ends with one line ``dov-align: error: ...`` on stderr
and exit status 2, and leaves no partial output file. Anything else is a bug of the tool: one line
``dov-align: error: internal error: ...`` and exit status 1 (:data:`EXIT_INTERNAL`). Warnings go to
stderr as ``dov-align: warning: ...`` once the command succeeded.

More subcommands plug in through :data:`EXTENSIONS`: a module offering ``add_arguments(parser)`` and
``run(args) -> int`` (and optionally ``HELP``, a one-line description).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

from ..core.errors import BagError, CliError, DovAlignError
from .argtypes import finite, non_negative_int, positive

PROG = "dov-align"
EXIT_USAGE = 2
"""Bad usage or unreadable input (every :class:`DovAlignError`, and a file that cannot be read or written)."""
EXIT_INTERNAL = 1
"""An internal error: an exception the tool did not raise on purpose."""
EXIT_INVALID = 3
"""``replay`` ran to the end but the result is invalid (the JSON is still written, with the reasons)."""

# (subcommand, module): each module offers add_arguments(parser) and run(args) -> int.
EXTENSIONS: tuple[tuple[str, str], ...] = (
    ("experiment", "dov_align_ros.offline.experiments.cli"),
    ("bench", "dov_align_ros.offline.bench"),
    ("survey", "dov_align_ros.offline.survey"),
)


def _error(text: str, status: int = EXIT_USAGE) -> int:
    print(f"{PROG}: error: {' '.join(str(text).split())}", file=sys.stderr)
    return status


def _warn(text: str) -> None:
    print(f"{PROG}: warning: {text}", file=sys.stderr)


# ------------------------------------------------------------------------------------------------
# simulate
def _add_simulate(sub: Any) -> None:
    p = sub.add_parser(
        "simulate", help="write a bag of the simulator's topics (faster than real time)",
        description="Run the IMU/turntable simulator and write /imu/data_raw (sensor_msgs/Imu), "
                    "/turntable/joint_states (sensor_msgs/JointState), /reference/attitude "
                    "(geometry_msgs/QuaternionStamped, true base attitude, transient-local) and /fix "
                    "(sensor_msgs/NavSatFix, transient-local) into a new rosbag2 (metadata version 9), "
                    "plus the truth sidecar BAG.truth.json beside it.")
    p.add_argument("--config", required=True, metavar="FILE",
                   help="simulator YAML (e.g. config/sim_table1.yaml)")
    p.add_argument("--out", required=True, metavar="BAG", help="bag folder to create (must not exist)")
    p.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3",
                   help="storage plugin (default: %(default)s)")
    p.add_argument("--seed", type=non_negative_int, default=None, metavar="N",
                   help="noise seed (default: the config's seed)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override one config value by its dotted key (YAML value), repeatable: a survey "
                        "station's site and DOV, e.g. --set site.latitude_deg=34.05 "
                        "--set dov.eta_arcsec=-3.5")
    p.set_defaults(func=_run_simulate)


def _overrides(items: list[str]) -> dict[str, Any]:
    """``["a.b=1", ...]`` -> ``{"a.b": 1}`` (values parsed as YAML: numbers, booleans, lists)."""
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise CliError(f"--set {item!r}: expected KEY=VALUE (e.g. dov.eta_arcsec=3.5)")
        try:
            out[key.strip()] = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise CliError(f"--set {item!r}: the value is not valid YAML") from exc
    return out


def _run_simulate(args: argparse.Namespace) -> int:
    from imu_sim_ros.config import ConfigError, load_sim_config
    from imu_sim_ros.simulator import Simulator

    from .writer import truth_path_of, write_simulation

    out = Path(args.out)
    if out.exists() or out.is_symlink():
        raise CliError(f"output {out} exists already; not overwriting")
    if truth_path_of(out).exists():
        raise CliError(f"output {truth_path_of(out)} exists already; not overwriting")
    if not out.parent.is_dir():
        raise CliError(f"output folder {out.parent} does not exist")
    try:
        cfg = load_sim_config(args.config)
        if args.overrides:
            cfg = cfg.replace(**_overrides(args.overrides))
        sim = Simulator(cfg, seed=args.seed)
    except (ConfigError, ValueError) as exc:
        raise CliError(f"config {args.config}: {exc}") from exc
    except OSError as exc:
        raise CliError(f"cannot read config {args.config}: {exc.strerror or exc}") from exc
    try:
        info = write_simulation(sim, out, storage=args.storage)
    except BagError as exc:
        raise CliError(str(exc)) from exc
    t = info.truth
    print(f"wrote {info.path} ({args.storage}, {info.n_samples} IMU samples, {info.duration_s:.1f} s) "
          f"and {info.truth_path.name}")
    print(f"truth: eta {t['eta_arcsec']:.3f}\", xi {t['xi_arcsec']:.3f}\", site {t['lat_deg']:.6f} N "
          f"{t['lon_deg']:.6f} E {t['h_m']:.1f} m")
    mo = t.get("motion") or {}
    if mo.get("active"):
        print(f"motion: base rotation from the reference RMS {mo['rotation_rms_arcsec']:.1f}\", peak "
              f"{mo['rotation_peak_arcsec']:.1f}\", {len(mo['bumps'])} bump(s)")
    return 0


# ------------------------------------------------------------------------------------------------
# replay
def _add_replay(sub: Any) -> None:
    p = sub.add_parser(
        "replay", help="run the alignment over a recorded bag and print/write the result",
        description="Run the same alignment as alignment_node over a rosbag2 (sqlite3 or mcap, metadata "
                    "v4-v9, from ros2 bag record, rosbags or dov-align simulate). Topics are matched "
                    "with or without the leading slash and under a namespace (/robot1/imu/data_raw), "
                    "else by type. The site comes from --latitude/--longitude/--height, else the "
                    "parameters file, else the bag's fix (sensor_msgs/NavSatFix). Without a turntable "
                    "topic the alignment is static; without a reference attitude there is no "
                    "misalignment and no DOV. Exit status: 0 valid result, 3 ran to the end but the "
                    "result failed an integrity check (JSON still written, with valid and "
                    "invalid_reasons), 2 bad usage or unreadable input, 1 internal error.")
    p.add_argument("bag", metavar="BAG", help="bag folder (or a single .db3/.mcap file)")
    p.add_argument("--params-file", metavar="FILE",
                   help="ROS 2 parameters YAML of alignment_node (/**: ros__parameters: ..., e.g. "
                        "config/alignment.yaml); node-only parameters but turntable_joint mean nothing "
                        "offline; an unknown key is refused (exit 2) naming it")
    p.add_argument("--latitude", type=finite, metavar="DEG", help="geodetic latitude of the site, deg")
    p.add_argument("--longitude", type=finite, metavar="DEG", help="longitude of the site, deg")
    p.add_argument("--height", type=finite, metavar="M", help="ellipsoidal height of the site, m")
    p.add_argument("--imu-topic", metavar="T", help="sensor_msgs/Imu topic (default: imu/data_raw)")
    p.add_argument("--turntable-topic", metavar="T",
                   help="sensor_msgs/JointState topic of the turntable (default: turntable/joint_states)")
    p.add_argument("--reference-topic", metavar="T",
                   help="geometry_msgs/QuaternionStamped true base attitude (default: reference/attitude)")
    p.add_argument("--fix-topic", metavar="T", help="sensor_msgs/NavSatFix site topic (default: fix)")
    p.add_argument("--turntable-joint", metavar="NAME",
                   help="joint name in JointState.name (default: parameter turntable_joint, else "
                        "'turntable'; a message with one joint uses it)")
    p.add_argument("--json", metavar="FILE", help="write the result as JSON (atomically)")
    p.add_argument("--plot", metavar="DIR",
                   help="write PNG figures into DIR: attitude, misalignment, DOV, gyro and "
                        "accelerometer bias vs time")
    p.add_argument("--out-bag", metavar="OUT",
                   help="write what alignment_node would have published (imu/data, alignment/*, "
                        "/diagnostics) as a new rosbag2 OUT, with the input stamps, for ros2 bag play, "
                        "Foxglove or PlotJuggler")
    p.add_argument("--out-bag-storage", choices=("mcap", "sqlite3"), default="mcap",
                   help="storage plugin of --out-bag (default: %(default)s)")
    p.add_argument("--truth", metavar="FILE",
                   help="truth json (eta_arcsec, xi_arcsec) to compare with (default: BAG.truth.json "
                        "if present)")
    p.add_argument("--eta", type=finite, metavar="ARCSEC", help="true eta (east-west DOV), arcsec")
    p.add_argument("--xi", type=finite, metavar="ARCSEC", help="true xi (north-south DOV), arcsec")
    p.add_argument("--quiet", action="store_true", help="no summary on stdout")
    p.set_defaults(func=_run_replay)


def _check_output_file(path: str, what: str) -> None:
    p = Path(path)
    if p.is_dir():
        raise CliError(f"{what} {p} is a folder")
    if not p.parent.is_dir():
        raise CliError(f"folder of {what} {p} does not exist")
    if not os.access(p.parent, os.W_OK):
        raise CliError(f"folder of {what} {p} is not writable")


def _one_blas_thread() -> None:
    """One OpenBLAS thread unless the caller's environment sets ``OPENBLAS_NUM_THREADS``: the replay's
    matrix products are small (the filter's 18 x 18, stacks of 3 x 3, a second's sums), below the size
    where OpenBLAS splits a product over threads, so a thread pool only costs: its worker threads (one per
    further core) spin while numpy is imported, about 0.14 s of a second core per run (docs/results.md).
    Read when numpy is first imported: call before that."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _run_replay(args: argparse.Namespace) -> int:
    _one_blas_thread()
    from .replay import ReplayOptions, replay_bag
    from .report import json_document, resolve_truth, summary_text

    if args.json:
        _check_output_file(args.json, "--json file")
    if args.plot and Path(args.plot).exists() and not Path(args.plot).is_dir():
        raise CliError(f"--plot {args.plot} exists and is not a folder")
    if (args.latitude is None) != (args.longitude is None):
        raise CliError("--latitude and --longitude go together")
    if args.params_file and not Path(args.params_file).is_file():
        raise CliError(f"parameters file {args.params_file} does not exist")
    if args.out_bag:
        out_bag = Path(args.out_bag)
        if out_bag.exists() or out_bag.is_symlink():
            raise CliError(f"--out-bag {out_bag} exists already; not overwriting")
        if not out_bag.parent.is_dir():
            raise CliError(f"folder of --out-bag {out_bag} does not exist")
    truth = resolve_truth(args.bag, args.truth, args.eta, args.xi)
    opts = ReplayOptions(
        params_file=args.params_file, latitude=args.latitude, longitude=args.longitude,
        height=args.height, imu_topic=args.imu_topic, turntable_topic=args.turntable_topic,
        reference_topic=args.reference_topic, fix_topic=args.fix_topic,
        turntable_joint=args.turntable_joint, history=bool(args.plot or args.out_bag))
    outcome = replay_bag(args.bag, opts)
    if args.out_bag:
        from .result_bag import write_result_bag
        written = write_result_bag(outcome, args.out_bag, storage=args.out_bag_storage)
    if args.plot:
        from .plots import write_plots
        write_plots(outcome.history, args.plot, truth=truth, reference_q_xyzw=outcome.reference_q_xyzw,
                    title=Path(args.bag).name, lat_deg=outcome.site[0])
    if args.json:
        from .jsonio import write_json_atomic
        write_json_atomic(args.json, json_document(outcome, truth))
    for text in outcome.warnings:
        _warn(text)
    if not args.quiet:
        print(summary_text(outcome, truth))
        if args.plot:
            print(f"plots     {args.plot}")
        if args.json:
            print(f"json      {args.json}")
        if args.out_bag:
            print(f"out bag   {args.out_bag} ({args.out_bag_storage}, "
                  f"{sum(written.counts.values())} messages on {len(written.counts)} topics)")
    return 0 if outcome.result.valid else EXIT_INVALID


# ------------------------------------------------------------------------------------------------
# play
def _add_play(sub: Any) -> None:
    p = sub.add_parser(
        "play", help="publish a bag's messages on live ROS 2 topics with their timing",
        description="Publish every message of a bag (serialized, as recorded) on its topic with rclpy, "
                    "with the recorded timing scaled by 1/RATE and each topic's recorded reliability and "
                    "durability. Ctrl-C stops cleanly (exit 0).")
    p.add_argument("bag", metavar="BAG", help="bag folder (or a single .db3/.mcap file)")
    p.add_argument("--rate", type=positive, default=1.0, metavar="R",
                   help="playback speed factor (default: %(default)s)")
    p.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    p.add_argument("--clock", action="store_true", help="publish the bag time on /clock")
    p.add_argument("--topics", nargs="+", metavar="T", help="play only these topics")
    p.add_argument("--delay", type=finite, default=0.0, metavar="S",
                   help="seconds to wait after creating the publishers (default: %(default)s)")
    p.add_argument("--wait-for-subscribers", type=finite, default=0.0, metavar="S",
                   help="wait up to S seconds until every topic has a subscriber (default: no wait)")
    p.set_defaults(func=_run_play)


def _run_play(args: argparse.Namespace) -> int:
    from .play import play_bag

    stats = play_bag(args.bag, rate=args.rate, loop=args.loop, clock=args.clock, topics=args.topics,
                     delay_s=max(0.0, args.delay), wait_for_subscribers_s=max(0.0, args.wait_for_subscribers),
                     log=lambda text: print(text, file=sys.stderr))
    state = "interrupted" if stats.interrupted else "done"
    print(f"played {stats.messages} messages on {stats.topics} topics in {stats.wall_s:.2f} s "
          f"({stats.loops} full pass(es), {state})")
    return 0


# ------------------------------------------------------------------------------------------------
# extensions
def _load_extension(module: str) -> tuple[ModuleType | None, str]:
    try:
        mod = importlib.import_module(module)
    except Exception as exc:  # an extension that fails to import must not break the tool
        return None, f"{type(exc).__name__}: {exc}"
    if not (hasattr(mod, "add_arguments") and hasattr(mod, "run")):
        return None, f"{module} has no add_arguments/run"
    return mod, ""


def _add_extension(sub: Any, name: str, module: str) -> None:
    mod, why = _load_extension(module)
    if mod is None:
        p = sub.add_parser(name, help=f"(not available: {why})", add_help=False,
                           description=f"not available: {why}")
        p.add_argument("rest", nargs=argparse.REMAINDER)
        p.set_defaults(func=lambda args, n=name, w=why: (_ for _ in ()).throw(
            CliError(f"the {n} subcommand is not available ({w})")))
        return
    doc = (getattr(mod, "HELP", None) or (mod.__doc__ or "").strip().splitlines() or [""])
    text = doc if isinstance(doc, str) else doc[0]
    p = sub.add_parser(name, help=text, description=getattr(mod, "DESCRIPTION", None) or text)
    mod.add_arguments(p)
    p.set_defaults(func=mod.run)


# ------------------------------------------------------------------------------------------------
_BUILTIN = ("simulate", "replay", "play")


def _command_of(argv: Sequence[str]) -> str | None:
    """The built-in subcommand ``argv`` starts with, else None (``--help``, an extension, a mistake): the
    extensions' modules (heavy imports) are loaded only when they may be asked for or listed."""
    return argv[0] if argv and argv[0] in _BUILTIN else None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand; ``command`` (a built-in one): the extensions get a placeholder
    without importing their modules (nothing else is parsed then)."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Offline tool of dov_align_ros: simulate a rotating-IMU bag, replay a bag through "
                    "the alignment (attitude, misalignment, deflection of the vertical), play a bag live.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    _add_simulate(sub)
    _add_replay(sub)
    _add_play(sub)
    for name, module in EXTENSIONS:
        if command in _BUILTIN:
            sub.add_parser(name, help=f"(see {PROG} --help)", add_help=False)
        else:
            _add_extension(sub, name, module)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``dov-align``; returns the exit status."""
    argv = list(argv) if argv is not None else sys.argv[1:]
    parser = build_parser(_command_of(argv))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except DovAlignError as exc:  # a usage, bag or configuration problem: one line, exit 2
        return _error(str(exc))
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except OSError as exc:  # a file that cannot be read or written (permissions, disk full): exit 2
        if os.environ.get("DOV_ALIGN_DEBUG"):
            raise
        where = f" ({exc.filename})" if exc.filename else ""
        return _error(f"{exc.strerror or exc}{where}")
    except Exception as exc:  # a bug of the tool: exit 1, as --help says
        if os.environ.get("DOV_ALIGN_DEBUG"):
            raise
        return _error(f"internal error: {type(exc).__name__}: {exc} (set DOV_ALIGN_DEBUG=1 for a traceback)",
                      EXIT_INTERNAL)


if __name__ == "__main__":
    sys.exit(main())
