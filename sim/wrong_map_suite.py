"""``navsvc replay --suite DIR --wrong-maps MAPS``: every folder-csv flight of the suite replayed over its wrong maps
(:mod:`sim.wrong_maps`), one table, ``wrong_maps.json``.

For each flight found under the ``--suite`` folders (:func:`sim.suite.discover`; UL14 and tlog flights are left
out: their maps are built or shared differently), the cases are: every other map, each ``.tif`` under the
``--wrong-maps`` folders and every other suite flight's map, laid on the flight map's grid; the flight's map shifted
by each of :data:`sim.wrong_maps.DEFAULT_SHIFTS_M`; and the flight's map mirrored. Each case is a full replay
(:func:`sim.replay.replay`: the real daemon over UDP to the emulator), with the same ``--set`` overrides. The
acceptance: no case sends a fix with ``fix_type`` 3 (``fixes`` 0); the table also gives the largest error and the
fixes beyond 3 sigma of any that were sent.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from navsvc.config import NavConfig

from .errors import SimConfigError
from .replay import replay
from .sequence import FolderCsvSequence
from .suite import discover
from .wrong_maps import wrong_map_cases

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class WrongMapRow:
    """One flight over one wrong map: frames, fixes sent with ``fix_type`` 3, the largest error among them and
    those beyond 3 x their reported 1-sigma (m), lock losses, wall time (s)."""

    flight: str
    case: str
    kind: str
    localizer: str
    frames: int
    fixes: int
    max_error_m: float | None
    beyond_3_sigma: int
    wall_s: float


def other_maps(folders: list[str | Path]) -> list[Path]:
    """Every ``.tif`` / ``.tiff`` under ``folders``, in name order."""
    found: list[Path] = []
    for d in folders:
        root = Path(d)
        if not root.exists():
            raise SimConfigError(f"--wrong-maps {root}: folder does not exist")
        found += [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.suffix.lower() in
                                                      (".tif", ".tiff"))
    return found


def run_wrong_maps(dirs: list[str | Path], map_dirs: list[str | Path], localizers: list[str],
                   work: str | Path | None = None, *, config: NavConfig | None = None,
                   **replay_options) -> tuple[list[WrongMapRow], float]:
    """Replay every folder-csv flight under ``dirs`` over each of its wrong maps (module docstring) with each
    localizer; the maps are written under ``work`` (default: a temporary folder). Returns the rows and the wall
    time (s)."""
    flights = [f for f in discover(dirs) if f.format == "folder-csv"]
    if not flights:
        raise SimConfigError(f"{', '.join(str(d) for d in dirs)}: no folder-csv flight for the wrong-map replays")
    extra = other_maps(map_dirs)
    rows: list[WrongMapRow] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="navsvc-wrong-maps-") as tmp:
        root = Path(work) if work is not None else Path(tmp)
        for flight in flights:
            others = extra + [f.map_path for f in flights if f.map_path != flight.map_path]
            cases = wrong_map_cases(flight.map_path, others, root / flight.name)
            sequence = FolderCsvSequence(flight.path)
            for case in cases:
                for name in localizers:
                    report = replay(sequence, case.path, localizer=name, config=config, **replay_options)
                    sent = [r for r in report.per_frame if r.fixed]
                    beyond = sum(1 for r in sent if r.error_m is not None and r.sigma_m is not None
                                 and r.error_m > 3.0 * r.sigma_m)
                    rows.append(WrongMapRow(flight.name, case.name, case.kind, name, report.frames, report.fixes,
                                            report.error_m["max"], beyond, report.wall_s))
                    log.info("wrong maps: %s over %s with %s: %d fixes sent", flight.name, case.name, name,
                             report.fixes)
    return rows, time.perf_counter() - t0


def wrong_map_table(rows: list[WrongMapRow]) -> str:
    """One row per flight and case, then the total per flight and kind."""
    head = ("flight", "case", "localizer", "frames", "fix_type 3 sent", "max err m", ">3 sigma", "wall s")
    table = [head] + [(r.flight, r.case, r.localizer, str(r.frames), str(r.fixes),
                       "-" if r.max_error_m is None else f"{r.max_error_m:.1f}", str(r.beyond_3_sigma),
                       f"{r.wall_s:.1f}") for r in rows]
    groups: dict[tuple[str, str], list[WrongMapRow]] = {}
    for r in rows:
        groups.setdefault((r.flight, r.kind), []).append(r)
    for (flight, kind), rs in groups.items():
        table.append((f"total {flight}", f"{kind} ({len(rs)})", rs[0].localizer, str(sum(r.frames for r in rs)),
                      str(sum(r.fixes for r in rs)), "", str(sum(r.beyond_3_sigma for r in rs)),
                      f"{sum(r.wall_s for r in rs):.1f}"))
    widths = [max(len(row[i]) for row in table) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in table]
    bad = [r for r in rows if r.fixes]
    lines.append(f"wrong-map replays: {len(rows)}, with a fix_type 3 fix sent: {len(bad)}"
                 + (" (" + ", ".join(f"{r.flight} over {r.case}" for r in bad) + ")" if bad else ""))
    return "\n".join(lines)


def write_wrong_map_json(rows: list[WrongMapRow], wall_s: float, folder: str | Path) -> Path:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "wrong_maps.json"
    data = {"wall_s": wall_s, "replays": len(rows), "with_fix_sent": sum(1 for r in rows if r.fixes),
            "rows": [dataclasses.asdict(r) for r in rows]}
    path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    return path
