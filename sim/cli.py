"""``navsvc replay``: the replay simulator's subcommand (registered through the ``navsvc.commands`` entry point).

Sequence formats (``--format``, detected from SEQUENCE when omitted, :func:`detect_format`):
``folder-csv`` (a folder with ``flight.csv``), ``ul14`` (a UL14 root or test folder: ``--place``, ``--height``,
``--frame-interval-s``; without ``--map`` the place's mosaic is built from its satellite crops into the report
folder, or a temporary one), ``tlog`` (a ``.tlog`` / ``.bin`` log with ``--frames DIR``, ``--time-offset-s``,
``--ground-alt-m``).
"""

from __future__ import annotations

import argparse
import logging
import tempfile
from pathlib import Path

from navsvc.localizers import available_localizers

from .errors import SequenceError, SimError
from .replay import replay
from .sequence import FolderCsvSequence, Sequence
from .tlog_sequence import LOG_SUFFIXES, POSITION_SOURCES, TlogSequence
from .ul14_sequence import DEFAULT_FRAME_INTERVAL_S, Ul14Sequence, is_ul14_root

log = logging.getLogger(__name__)

FORMATS = ("folder-csv", "ul14", "tlog")


def detect_format(path: str | Path) -> str:
    """``folder-csv`` for a folder holding ``flight.csv``, ``ul14`` for a folder holding UL14 test samples (or a
    ``test/`` of them), ``tlog`` for a ``.tlog`` / ``.bin`` file; otherwise :class:`SequenceError`."""
    path = Path(path)
    if path.is_file() and path.suffix.lower() in LOG_SUFFIXES:
        return "tlog"
    if path.is_dir() and (path / "flight.csv").is_file():
        return "folder-csv"
    if path.is_dir() and is_ul14_root(path):
        return "ul14"
    if not path.exists():
        raise SequenceError(f"{path}: sequence does not exist")
    raise SequenceError(f"{path}: unknown sequence format (not a folder with flight.csv, a UL14 folder or a "
                        f"{'/'.join(LOG_SUFFIXES)} log); give --format")


def register(sub: argparse._SubParsersAction) -> tuple[type[Exception], ...]:
    p = sub.add_parser("replay", help="replay a recorded flight through the daemon and score it")
    p.add_argument("sequence", help="sequence: folder (flight.csv + photos/), UL14 root, or .tlog/.bin log")
    p.add_argument("--format", choices=FORMATS, help="sequence format (default: detected from SEQUENCE)")
    p.add_argument("--map", help="georeferenced map (GeoTIFF); required except for ul14")
    p.add_argument("--localizer", default="ncc", choices=available_localizers())
    p.add_argument("--hfov-deg", type=float, help="camera horizontal field of view (default: camera.json)")
    p.add_argument("--report", help="folder for report.json")
    u = p.add_argument_group("ul14")
    u.add_argument("--place", help="UL14 place (folder prefix before the first '_')")
    u.add_argument("--height", help="UL14 height folder (second part of the folder name)")
    u.add_argument("--frame-interval-s", type=float, default=DEFAULT_FRAME_INTERVAL_S,
                   help=f"UL14 time between frames, s (default {DEFAULT_FRAME_INTERVAL_S:g})")
    t = p.add_argument_group("tlog")
    t.add_argument("--frames", help="tlog: folder of frames (frames.csv: file, time_s | time_usec; or timestamped "
                                    "file names)")
    t.add_argument("--time-offset-s", type=float, default=0.0, help="tlog: added to frame times to get log time")
    t.add_argument("--ground-alt-m", type=float, help="tlog: ground altitude AMSL, m (default: height above home)")
    t.add_argument("--position-source", default="auto", choices=POSITION_SOURCES,
                   help="tlog: truth from the fused position or the GNSS (default: fused if logged)")
    p.set_defaults(func=_replay)
    return (SimError,)


def _open(fmt: str, args: argparse.Namespace) -> Sequence:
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


def _replay(args: argparse.Namespace) -> int:
    fmt = args.format or detect_format(args.sequence)
    sequence = _open(fmt, args)
    hfov = None if fmt == "ul14" else args.hfov_deg  # UL14: the field of view is part of the sequence's scale
    with tempfile.TemporaryDirectory(prefix="navsvc-replay-") as tmp:
        map_path = args.map
        if map_path is None:
            if not isinstance(sequence, Ul14Sequence):
                raise SequenceError(f"{args.sequence}: --map is required for a {fmt} sequence")
            map_path = sequence.build_mosaic(Path(args.report or tmp) / f"map_{sequence.place}.tif")
            if args.report:
                print(f"map: {map_path}")
        report = replay(sequence, map_path, localizer=args.localizer, hfov_deg=hfov)
    print(report.summary_table())
    if args.report:
        path = report.write(Path(args.report))
        print(f"report: {path}")
    return 0
