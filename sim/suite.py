"""``navsvc replay --suite DIR``: every sequence under DIR replayed with each localizer, one table, ``suite.json``.

Discovery (:func:`discover`, folders walked in name order, hidden ones skipped, a sequence's own folder not
entered): a folder with ``flight.csv`` is a ``folder-csv`` flight; a UL14 root (or ``test/`` folder) gives one
flight per (place, height); a ``.tlog`` / ``.bin`` log is a ``tlog`` flight when its folder holds ``frames/`` (or is
itself the frames folder, with ``frames.csv``), and is skipped with a warning otherwise. DIR may itself be one
sequence.

The map (:func:`find_map`): the ``map`` entry of the flight's ``camera.json`` (a path relative to that file) when
there is one; else the folder's ``ortho*.tif`` / ``ortho*.tiff``: the only one, or, of several, the one whose name
gives the finest resolution (``ortho_0p30m.tif`` = 0.30 m/px) when every name gives one and the finest is
unique; anything else is a :class:`SequenceError` naming the candidates. A UL14 flight's map is its place's
mosaic, built from the satellite crops into ``<report>/maps/`` (or a temporary folder).

Per flight and localizer (:class:`SuiteRow`): the sequence's spacing (``report.spacing``), the localizer-alone
rate (:mod:`sim.localizer_alone`), then a full replay (:func:`sim.replay.replay`: the real daemon over a real
UDP socket to the emulator) and from its report: fixes, ``within_m`` 5 / 10 / 20 (fractions of all frames), the
max error, ``beyond_3_sigma`` (fixes whose error exceeds 3 x their reported 1-sigma), ``lock_losses``
(TRACKING -> not TRACKING), fps, and ``fixed_on_alone_good``: the share of the frames the localizer alone puts
within 10 m on which the service sent a fix.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import re
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from navsvc.config import NavConfig

from .errors import SequenceError, SimConfigError
from .localizer_alone import AloneConfig, AloneResult, localizer_alone
from .plots import write_plots
from .replay import replay
from .scoring import ReplayReport
from .sequence import FolderCsvSequence, Sequence
from .tlog_sequence import FRAMES_CSV, LOG_SUFFIXES, TlogSequence
from .ul14_sequence import Ul14Sequence, is_ul14_root, ul14_groups

log = logging.getLogger(__name__)

MAP_GLOBS = ("ortho*.tif", "ortho*.tiff")
_RES_IN_NAME = re.compile(r"(\d+)p(\d+)m", re.IGNORECASE)


@dataclass(frozen=True)
class SuiteFlight:
    """One sequence found under a suite folder: its format, where it is, and its map (``None``: a UL14 place's
    mosaic, built when the flight is run)."""

    name: str
    format: str
    path: Path
    map_path: Path | None
    frames_dir: Path | None = None  # tlog
    place: str | None = None  # ul14
    height: str | None = None  # ul14


@dataclass(frozen=True)
class SuiteRow:
    """One flight replayed with one localizer; fractions are of all frames, distances in metres."""

    flight: str
    format: str
    localizer: str
    map: str
    frames: int
    median_dt_s: float | None
    median_distance_m: float | None
    alone_within: int
    alone_rate: float
    fixes: int
    within_5_m: float
    within_10_m: float
    within_20_m: float
    max_error_m: float | None
    beyond_3_sigma: int
    lock_losses: int
    fps: float
    wall_s: float
    alone_within_fixed: int  # of the alone_within frames, those on which the service sent a fix
    report: str | None

    @property
    def fixed_on_alone_good(self) -> float | None:
        return self.alone_within_fixed / self.alone_within if self.alone_within else None


@dataclass(frozen=True)
class SuiteResult:
    rows: tuple[SuiteRow, ...]
    alone: tuple[AloneResult, ...]
    alone_config: AloneConfig
    wall_s: float


def _resolution_m(path: Path) -> float | None:
    m = _RES_IN_NAME.search(path.stem)
    return float(f"{m.group(1)}.{m.group(2)}") if m else None


def find_map(folder: str | Path, camera_json: Path | None = None) -> Path:
    """The map of the flight in ``folder`` by the rule of the module docstring."""
    folder = Path(folder)
    camera_json = camera_json or folder / "camera.json"
    if camera_json.is_file():
        try:
            entry = json.loads(camera_json.read_text(encoding="utf-8")).get("map")
        except (OSError, ValueError, AttributeError) as exc:
            raise SequenceError(f"{camera_json}: not a JSON object: {exc}") from None
        if entry is not None:
            path = camera_json.parent / str(entry)
            if not path.is_file():
                raise SequenceError(f"{camera_json}: map {entry!r} does not exist ({path})")
            return path
    found = sorted({p for g in MAP_GLOBS for p in folder.glob(g) if p.is_file()})
    if len(found) == 1:
        return found[0]
    if not found:
        raise SequenceError(f"{folder}: no map: put one ortho*.tif in the folder or a 'map' entry in camera.json")
    res = {p: _resolution_m(p) for p in found}
    finest = min((r for r in res.values() if r is not None), default=None)
    best = [p for p, r in res.items() if r == finest]
    if None in res.values() or len(best) != 1:
        raise SequenceError(f"{folder}: {len(found)} candidate maps ({', '.join(p.name for p in found)}) and no "
                            "unique finest ortho_<a>p<b>m name: say which in camera.json ('map': FILE)")
    log.info("%s: %d maps, using the finest: %s", folder, len(found), best[0].name)
    return best[0]


def _log_frames_dir(log_path: Path) -> Path | None:
    folder = log_path.parent
    if (folder / "frames").is_dir():
        return folder / "frames"
    return folder if (folder / FRAMES_CSV).is_file() else None


def _flights_in(root: Path) -> list[SuiteFlight]:
    out: list[SuiteFlight] = []
    for folder, dirs, files in os.walk(root):
        here = Path(folder)
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        if (here / "flight.csv").is_file():
            out.append(SuiteFlight(here.name, "folder-csv", here, find_map(here)))
            dirs[:] = []
            continue
        if is_ul14_root(here):
            for place, height in ul14_groups(here):
                out.append(SuiteFlight(f"{here.name}/{place}_{height}", "ul14", here, None, place=place,
                                       height=height))
            dirs[:] = []
            continue
        for name in sorted(f for f in files if Path(f).suffix.lower() in LOG_SUFFIXES):
            frames = _log_frames_dir(here / name)
            if frames is None:
                log.warning("%s: a log without frames/ or %s beside it: skipped", here / name, FRAMES_CSV)
                continue
            cam = frames / "camera.json" if (frames / "camera.json").is_file() else here / "camera.json"
            out.append(SuiteFlight(Path(name).stem, "tlog", here / name, find_map(here, cam), frames_dir=frames))
    return out


def discover(dirs: list[str | Path]) -> list[SuiteFlight]:
    """Every flight under ``dirs`` (each a folder, possibly itself a sequence), names made unique; a missing
    folder or no flight at all is a :class:`SequenceError`."""
    flights: list[SuiteFlight] = []
    seen: set[tuple[Path, str]] = set()
    for d in dirs:
        root = Path(d)
        if not root.is_dir():
            raise SequenceError(f"{root}: suite folder does not exist")
        for f in _flights_in(root):
            key = (f.path.resolve(), f.name)
            if key not in seen:
                seen.add(key)
                flights.append(f)
    if not flights:
        raise SequenceError(f"{', '.join(str(d) for d in dirs)}: no sequence found (a folder with flight.csv, a "
                            f"UL14 root, or a {'/'.join(LOG_SUFFIXES)} log with frames/)")
    names: dict[str, int] = {}
    unique = []
    for f in flights:
        names[f.name] = names.get(f.name, 0) + 1
        unique.append(f if names[f.name] == 1 else dataclasses.replace(f, name=f"{f.name}-{names[f.name]}"))
    return unique


def open_flight(flight: SuiteFlight, maps_dir: Path) -> tuple[Sequence, Path]:
    """The flight's sequence and map (a UL14 place's mosaic is built into ``maps_dir``)."""
    if flight.format == "folder-csv":
        return FolderCsvSequence(flight.path), flight.map_path
    if flight.format == "tlog":
        return TlogSequence(flight.path, flight.frames_dir), flight.map_path
    seq = Ul14Sequence(flight.path, flight.place, flight.height)
    maps_dir.mkdir(parents=True, exist_ok=True)
    return seq, seq.build_mosaic(maps_dir / f"map_{flight.name.replace('/', '_')}.tif")


def _row(flight: SuiteFlight, map_path: Path, report: ReplayReport, alone: AloneResult,
         report_path: Path | None) -> SuiteRow:
    fixed = {r.index for r in report.per_frame if r.fixed}
    good = alone.good_indices()
    beyond = sum(1 for r in report.per_frame
                 if r.fixed and r.sigma_m is not None and r.error_m is not None and r.error_m > 3.0 * r.sigma_m)
    return SuiteRow(
        flight=flight.name, format=flight.format, localizer=report.localizer, map=str(map_path),
        frames=report.frames, median_dt_s=report.spacing.get("median_dt_s"),
        median_distance_m=report.spacing.get("median_distance_m"), alone_within=alone.within,
        alone_rate=alone.rate, fixes=report.fixes, within_5_m=report.within_m["5"],
        within_10_m=report.within_m["10"], within_20_m=report.within_m["20"], max_error_m=report.error_m["max"],
        beyond_3_sigma=beyond, lock_losses=report.lock_losses, fps=report.fps, wall_s=report.wall_s,
        alone_within_fixed=len(good & fixed),
        report=None if report_path is None else str(report_path))


def run_suite(dirs: list[str | Path], localizers: list[str], report_dir: str | Path | None = None, *,
              config: NavConfig | None = None, alone: AloneConfig | None = None, plots: bool = True,
              **replay_options) -> SuiteResult:
    """Find the flights under ``dirs`` and run each with each localizer (module docstring); with ``report_dir``
    each replay's report (and plots) goes to ``<report_dir>/<flight>/<localizer>/``. ``replay_options``: the
    :func:`sim.replay.replay` keywords autopilot, autopilot_params, output, realtime."""
    if not localizers:
        raise SimConfigError("the suite needs at least one localizer, got none")
    alone = alone or AloneConfig()
    flights = discover(dirs)
    log.info("suite: %d flights: %s", len(flights), ", ".join(f.name for f in flights))
    rows: list[SuiteRow] = []
    alones: list[AloneResult] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="navsvc-suite-") as tmp:
        maps_dir = Path(report_dir) / "maps" if report_dir is not None else Path(tmp)
        for flight in flights:
            sequence, map_path = open_flight(flight, maps_dir)
            for name in localizers:
                a = localizer_alone(sequence, map_path, localizer=name, config=config, alone=alone)
                report = replay(sequence, map_path, localizer=name, config=config, **replay_options)
                path = None
                if report_dir is not None:
                    folder = Path(report_dir) / flight.name / name
                    if plots:
                        report = dataclasses.replace(report, plots=write_plots(report, folder, map_path))
                    path = report.write(folder)
                rows.append(_row(flight, map_path, report, a, path))
                alones.append(a)
                log.info("suite: %s with %s: %d fixes of %d frames", flight.name, name, report.fixes, report.frames)
    return SuiteResult(tuple(rows), tuple(alones), alone, time.perf_counter() - t0)


def _totals(rows: list[SuiteRow]) -> dict:
    frames = sum(r.frames for r in rows)
    errs = [r.max_error_m for r in rows if r.max_error_m is not None]
    good = sum(r.alone_within for r in rows)
    fixed_good = sum(r.alone_within_fixed for r in rows)
    wall = sum(r.wall_s for r in rows)

    def pooled(attr: str) -> float:
        return sum(getattr(r, attr) * r.frames for r in rows) / frames if frames else 0.0

    return {"flights": len(rows), "frames": frames, "alone_within": good, "alone_rate": good / frames if frames
            else 0.0, "fixes": sum(r.fixes for r in rows), "within_5_m": pooled("within_5_m"),
            "within_10_m": pooled("within_10_m"), "within_20_m": pooled("within_20_m"),
            "max_error_m": max(errs) if errs else None, "beyond_3_sigma": sum(r.beyond_3_sigma for r in rows),
            "lock_losses": sum(r.lock_losses for r in rows), "fps": frames / wall if wall > 0 else 0.0,
            "fixed_on_alone_good": fixed_good / good if good else None}


def totals_by_localizer(result: SuiteResult) -> dict[str, dict]:
    """Per localizer: frames, counts and maxima summed over the flights, fractions pooled over all frames."""
    names = list(dict.fromkeys(r.localizer for r in result.rows))
    return {n: _totals([r for r in result.rows if r.localizer == n]) for n in names}


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.0f}%"


def _num(v: float | None, digits: int = 1) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def suite_table(result: SuiteResult) -> str:
    """One row per flight and localizer, then a total per localizer, then what the columns mean."""
    head = ("flight", "localizer", "frames", "median dt s", "median step m", "alone <10 m", "fixes",
            "within 5/10/20 m", "max err m", ">3 sigma", "lock losses", "fps", "fixed on alone <10 m")
    rows = [head]
    for r in result.rows:
        rows.append((r.flight, r.localizer, str(r.frames), _num(r.median_dt_s), _num(r.median_distance_m),
                     f"{r.alone_within} ({_pct(r.alone_rate)})", str(r.fixes),
                     "/".join(_pct(v) for v in (r.within_5_m, r.within_10_m, r.within_20_m)), _num(r.max_error_m),
                     str(r.beyond_3_sigma), str(r.lock_losses), _num(r.fps, 2), _pct(r.fixed_on_alone_good)))
    for name, t in totals_by_localizer(result).items():
        rows.append((f"total ({t['flights']})", name, str(t["frames"]), "", "",
                     f"{t['alone_within']} ({_pct(t['alone_rate'])})", str(t["fixes"]),
                     "/".join(_pct(t[k]) for k in ("within_5_m", "within_10_m", "within_20_m")),
                     _num(t["max_error_m"]), str(t["beyond_3_sigma"]), str(t["lock_losses"]), _num(t["fps"], 2),
                     _pct(t["fixed_on_alone_good"])))
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in rows]
    a = result.alone_config
    lines.append(f"alone: each frame localized alone in a window centred {a.offset_m:g} m from the truth (seeded "
                 f"bearing, seed {a.seed}), counted within {a.within_m:g} m; within / alone: fractions of all "
                 "frames; >3 sigma: fixes sent with error > 3 x the reported 1-sigma; fixed on alone <10 m: share "
                 "of those frames on which the service sent a fix.")
    return "\n".join(lines)


def suite_json(result: SuiteResult) -> dict:
    """Everything of the table, with each flight's localizer-alone pass frame by frame."""
    return {"alone_config": dataclasses.asdict(result.alone_config), "wall_s": result.wall_s,
            "totals": totals_by_localizer(result),
            "flights": [{**dataclasses.asdict(r), "fixed_on_alone_good": r.fixed_on_alone_good,
                         "alone": dataclasses.asdict(a)}
                        for r, a in zip(result.rows, result.alone)]}


def write_suite_json(result: SuiteResult, folder: str | Path) -> Path:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "suite.json"
    path.write_text(json.dumps(suite_json(result), indent=2) + "\n", encoding="utf-8")
    return path


def suite_command(args: argparse.Namespace, localizers: list[str], params: dict[str, float],
                  config: NavConfig | None = None) -> str:
    """``navsvc replay --suite DIR...`` (with ``--wrong-maps MAPS``: the wrong-map replays,
    :mod:`sim.wrong_map_suite`): runs it with ``config`` (the ``--set`` overrides) and returns the text the CLI
    prints."""
    for given, option in ((args.sequence, "SEQUENCE"), (args.map, "--map"), (args.synthetic, "--synthetic"),
                          (args.closed_loop, "--closed-loop"), (args.hfov_deg, "--hfov-deg")):
        if given:
            raise SimConfigError(f"--suite finds each flight's sequence, map and camera itself: {option} does not "
                                 f"apply (got {given!r})")
    options = dict(autopilot=args.autopilot, autopilot_params=params, output=args.output, realtime=args.realtime)
    if getattr(args, "wrong_maps", None):
        from .wrong_map_suite import run_wrong_maps, wrong_map_table, write_wrong_map_json

        rows, wall_s = run_wrong_maps(args.suite, args.wrong_maps, localizers, config=config, **options)
        text = wrong_map_table(rows) + f"\nwall time: {wall_s:.1f} s"
        return text + (f"\nwrong maps: {write_wrong_map_json(rows, wall_s, args.report)}" if args.report else "")
    result = run_suite(args.suite, localizers, args.report, config=config, plots=not args.no_plots, **options)
    text = suite_table(result) + f"\nwall time: {result.wall_s:.1f} s"
    if args.report:
        text += f"\nsuite: {write_suite_json(result, args.report)}"
    return text
