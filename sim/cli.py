"""``navsvc replay``: the replay simulator's subcommand (registered through the ``navsvc.commands`` entry point).

Sequence formats (``--format``, detected from SEQUENCE when omitted, :func:`detect_format`):
``folder-csv`` (a folder with ``flight.csv``), ``ul14`` (a UL14 root or test folder: ``--place``, ``--height``,
``--frame-interval-s``; without ``--map`` the place's mosaic is built from its satellite crops into the report
folder, or a temporary one), ``tlog`` (a ``.tlog`` / ``.bin`` log with ``--frames DIR``, ``--time-offset-s``,
``--ground-alt-m``).

``--synthetic`` replays a synthetic flight instead (:mod:`sim.synthetic`): a lawn-mower over the valid area of
``--map`` at ``--alt-m`` and ``--speed-mps``, ``--frames N`` frames (SEQUENCE is not given). ``--autopilot`` and
``--output`` choose the emulated flight stack and the message the daemon sends (``--param NAME=VALUE`` sets an
autopilot parameter), ``--realtime`` paces frames by their timestamps, ``--closed-loop`` adds the navigation
drift comparison (:mod:`sim.closed_loop`), and ``--compare ncc,sift`` replays the same sequence with each localizer,
prints one table and writes one report per localizer into ``--report``/<localizer>/; ``--suite DIR`` replays every
flight under DIR (:mod:`sim.suite`), and with ``--wrong-maps MAPS`` over its wrong maps instead
(:mod:`sim.wrong_map_suite`), both with the ``--set`` overrides. Plots
(:mod:`sim.plots`) are written beside every report.json unless ``--no-plots``.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from navsvc.localizers import available_localizers

from .errors import SequenceError, SimConfigError, SimError
from .replay_options import (AUTOPILOTS, DEFAULT_FRAME_INTERVAL_S, FORMATS, LOG_SUFFIXES, OUTPUTS,
                             POSITION_SOURCES, YAW_MODES)

if TYPE_CHECKING:
    from .scoring import ReplayReport
    from .sequence import Sequence
    from .synthetic import SyntheticSequence

log = logging.getLogger(__name__)


def detect_format(path: str | Path) -> str:
    """``folder-csv`` for a folder holding ``flight.csv``, ``ul14`` for a folder holding UL14 test samples (or a
    ``test/`` of them), ``tlog`` for a ``.tlog`` / ``.bin`` file; otherwise :class:`SequenceError`."""
    path = Path(path)
    if path.is_file() and path.suffix.lower() in LOG_SUFFIXES:
        return "tlog"
    if path.is_dir() and (path / "flight.csv").is_file():
        return "folder-csv"
    from .ul14_sequence import is_ul14_root

    if path.is_dir() and is_ul14_root(path):
        return "ul14"
    if not path.exists():
        raise SequenceError(f"{path}: sequence does not exist")
    raise SequenceError(f"{path}: unknown sequence format (not a folder with flight.csv, a UL14 folder or a "
                        f"{'/'.join(LOG_SUFFIXES)} log); give --format")


def register(sub: argparse._SubParsersAction) -> tuple[type[Exception], ...]:
    p = sub.add_parser("replay", help="replay a recorded flight through the daemon and score it")
    p.add_argument("sequence", nargs="?",
                   help="sequence: folder (flight.csv + photos/), UL14 root, or .tlog/.bin log (not with --synthetic)")
    p.add_argument("--format", choices=FORMATS, help="sequence format (default: detected from SEQUENCE)")
    p.add_argument("--map", help="georeferenced map (GeoTIFF); required except for ul14")
    p.add_argument("--localizer", default="ncc", choices=available_localizers())
    p.add_argument("--hfov-deg", type=float, help="camera horizontal field of view (default: camera.json)")
    p.add_argument("--report", help="folder for report.json and the plots")
    p.add_argument("--no-plots", action="store_true", help="do not draw the PNG plots beside report.json")
    p.add_argument("--autopilot", default="ardupilot", choices=AUTOPILOTS, help="emulated flight stack's rules")
    p.add_argument("--output", choices=OUTPUTS, help="position message the daemon sends (default: the stack's "
                   "recommended one, odometry: ArduPilot ExternalNav / PX4 external vision)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="autopilot parameter over the flavour's defaults, e.g. EK3_CHECK_SCALE=300 (repeatable)")
    p.add_argument("--realtime", action="store_true", help="push frames at their timestamps (default: as fast as "
                                                            "the daemon goes)")
    p.add_argument("--compare", metavar="LOC,LOC",
                   help="replay with each of these localizers (comma-separated); one report folder each")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a daemon config key (VALUE in TOML syntax; repeatable), as navsvc run --set, e.g. "
                        "--set estimator.search_side_m=150")
    p.add_argument("--suite", action="append", metavar="DIR", help="replay every sequence found under DIR "
                   "(repeatable) with --localizer or --compare; one table, --report/suite.json (sim/suite.py)")
    p.add_argument("--wrong-maps", action="append", metavar="MAPS", help="with --suite: replay each folder-csv "
                   "flight over every other map (the .tif under MAPS, repeatable, and the other flights' maps) on "
                   "its grid, its map shifted and mirrored; --report/wrong_maps.json (sim/wrong_map_suite.py)")
    s = p.add_argument_group("synthetic flight")
    s.add_argument("--synthetic", action="store_true", help="fly a synthetic lawn-mower over --map's valid area")
    s.add_argument("--alt-m", type=float, default=100.0, help="synthetic: height above ground, m (default 100)")
    s.add_argument("--speed-mps", type=float, default=10.0, help="synthetic: ground speed, m/s (default 10)")
    s.add_argument("--frame-rate-hz", type=float, default=1.0, help="synthetic: frames per second (default 1)")
    s.add_argument("--yaw", default="along_track", choices=YAW_MODES, help="synthetic: yaw behaviour")
    s.add_argument("--yaw-step-deg", type=float, default=10.0,
                   help="synthetic: heading change per frame with --yaw steps (default 10)")
    s.add_argument("--image-px", default="640x480", help="synthetic: frame WIDTHxHEIGHT (default 640x480)")
    c = p.add_argument_group("closed loop")
    c.add_argument("--closed-loop", action="store_true",
                   help="compare the vehicle's drift corrected by accepted fixes with pure dead reckoning")
    c.add_argument("--corridor-m", type=float, default=20.0, help="closed loop: corridor half-width, m (default 20)")
    c.add_argument("--drift-bias-mps", type=float, default=0.3, help="closed loop: velocity bias, m/s (default 0.3)")
    c.add_argument("--drift-walk", type=float, default=0.02,
                   help="closed loop: velocity random walk, m/s/sqrt(s) (default 0.02)")
    c.add_argument("--seed", type=int, default=0, help="closed loop and synthetic: random seed (default 0)")
    u = p.add_argument_group("ul14")
    u.add_argument("--place", help="UL14 place (folder prefix before the first '_')")
    u.add_argument("--height", help="UL14 height folder (second part of the folder name)")
    u.add_argument("--frame-interval-s", type=float, default=DEFAULT_FRAME_INTERVAL_S,
                   help=f"UL14 time between frames, s (default {DEFAULT_FRAME_INTERVAL_S:g})")
    t = p.add_argument_group("tlog")
    t.add_argument("--frames", help="tlog: folder of frames (frames.csv: file, time_s | time_usec; or timestamped "
                                    "file names); --synthetic: number of frames")
    t.add_argument("--time-offset-s", type=float, default=0.0, help="tlog: added to frame times to get log time")
    t.add_argument("--ground-alt-m", type=float, help="tlog: ground altitude AMSL, m (default: height above home)")
    t.add_argument("--position-source", default="auto", choices=POSITION_SOURCES,
                   help="tlog: truth from the fused position or the GNSS (default: fused if logged)")
    p.set_defaults(func=_replay)
    return (SimError,)


def _open(fmt: str, args: argparse.Namespace) -> Sequence:
    from .sequence import FolderCsvSequence
    from .tlog_sequence import TlogSequence
    from .ul14_sequence import Ul14Sequence

    if fmt == "ul14":
        return Ul14Sequence(args.sequence, args.place, args.height, frame_interval_s=args.frame_interval_s,
                            hfov_deg=args.hfov_deg)
    if fmt == "tlog":
        if not args.frames:
            raise SequenceError(f"{args.sequence}: a tlog replay needs --frames DIR")
        return TlogSequence(args.sequence, args.frames, time_offset_s=args.time_offset_s,
                            ground_alt_msl_m=args.ground_alt_m, hfov_deg=args.hfov_deg,
                            position_source=args.position_source)
    return FolderCsvSequence(args.sequence)


def _synthetic(args: argparse.Namespace, cache_dir: Path) -> SyntheticSequence:
    from .synthetic import CameraSpec, SyntheticFlight, SyntheticSequence, YawSpec

    if args.sequence is not None:
        raise SequenceError(f"--synthetic flies over --map and takes no SEQUENCE, got {args.sequence!r}")
    if args.map is None:
        raise SequenceError("--synthetic needs --map")
    try:
        n_frames = None if args.frames is None else int(args.frames)
        width, height = (int(v) for v in args.image_px.lower().split("x"))
    except ValueError:
        raise SimConfigError(f"--synthetic needs --frames N (an integer, got {args.frames!r}) and --image-px "
                             f"WIDTHxHEIGHT (got {args.image_px!r})") from None
    camera = CameraSpec(args.hfov_deg if args.hfov_deg is not None else CameraSpec.hfov_deg, width, height)
    flight = SyntheticFlight(alt_agl_m=args.alt_m, speed_mps=args.speed_mps, frame_rate_hz=args.frame_rate_hz,
                             n_frames=n_frames, yaw=YawSpec(args.yaw, 0.0, args.yaw_step_deg), camera=camera,
                             seed=args.seed)
    return SyntheticSequence(args.map, flight, cache_dir=cache_dir)


def _params(pairs: list[str]) -> dict[str, float]:
    out = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name.strip():
            raise SimConfigError(f"--param must be NAME=NUMBER, got {pair!r}")
    return out


def compare_table(reports: list[ReplayReport]) -> str:
    """One row per localizer: fixes, error, CEP, availability, time to first fix, lock losses, latency, speed."""
    def f(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f}"

    head = ("localizer", "fixes", "median m", "p95 m", "CEP50 m", "within 10 m", "TTFF s", "lock losses",
            "latency p50 ms", "fps")
    rows = [head] + [(r.localizer, f"{r.fixes}/{r.frames}", f(r.error_m["median"]), f(r.error_m["p95"]), f(r.cep50_m),
                      f"{100 * r.within_m['10']:.0f}%", f(r.time_to_first_fix_s), str(r.lock_losses),
                      f(r.latency_ms.get("p50")), f"{r.fps:.2f}") for r in reports]
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in rows)


def _replay(args: argparse.Namespace) -> int:
    # the simulator (NumPy, OpenCV, rasterio, pymavlink, the daemon) loads only when a replay runs
    from navsvc.config import load_config

    from .closed_loop import ClosedLoopConfig
    from .plots import write_plots
    from .replay import replay
    from .ul14_sequence import Ul14Sequence

    localizers = [n.strip() for n in args.compare.split(",") if n.strip()] if args.compare else [args.localizer]
    unknown = [n for n in localizers if n not in available_localizers()]
    if unknown or not localizers:
        raise SimConfigError(f"--compare: unknown localizer(s) {unknown or args.compare!r}; available: "
                             f"{', '.join(available_localizers())}")
    params = _params(args.param)
    config = load_config(None, overrides=args.set) if args.set else None
    if args.wrong_maps and not args.suite:
        raise SimConfigError("--wrong-maps replays the flights of --suite DIR: give --suite")
    if args.suite:
        from .suite import suite_command
        print(suite_command(args, localizers, params, config))
        return 0
    loop = ClosedLoopConfig(bias_mps=args.drift_bias_mps, random_walk_mps_per_sqrt_s=args.drift_walk,
                            seed=args.seed, corridor_m=args.corridor_m) if args.closed_loop else None
    with tempfile.TemporaryDirectory(prefix="navsvc-replay-") as tmp:
        if args.synthetic:
            fmt, sequence = "synthetic", _synthetic(args, Path(tmp) / "frames")
        else:
            if args.sequence is None:
                raise SequenceError("give a SEQUENCE, or --synthetic with --map")
            fmt = args.format or detect_format(args.sequence)
            sequence = _open(fmt, args)
        hfov = None if fmt in ("ul14", "synthetic") else args.hfov_deg  # part of these sequences' scale
        map_path = args.map
        if map_path is None:
            if not isinstance(sequence, Ul14Sequence):
                raise SequenceError(f"{args.sequence}: --map is required for a {fmt} sequence")
            map_path = sequence.build_mosaic(Path(args.report or tmp) / f"map_{sequence.place}.tif")
            if args.report:
                print(f"map: {map_path}")
        reports = []
        for name in localizers:
            report = replay(sequence, map_path, localizer=name, hfov_deg=hfov, autopilot=args.autopilot,
                            autopilot_params=params, output=args.output, realtime=args.realtime,
                            closed_loop=loop, config=config)
            print(report.summary_table())
            if args.report:
                folder = Path(args.report) / name if args.compare else Path(args.report)
                if not args.no_plots:
                    report = dataclasses.replace(report, plots=write_plots(report, folder, map_path))
                print(f"report: {report.write(folder)}")
            reports.append(report)
    if args.compare:
        print(compare_table(reports))
    return 0
