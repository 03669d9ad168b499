"""Replay sequences: frames with capture time, ground truth and the telemetry an autopilot would have sent.

:class:`FolderCsvSequence` reads a folder holding ``flight.csv`` (one row per photo, in flight order), the photos
(in ``photos/`` or beside the CSV) and optionally ``camera.json`` ({"hfov_deg": ...}). Columns:

| column | meaning |
|---|---|
| ``file`` | photo file name |
| ``time`` | capture time, ISO 8601 |
| ``center_lat``, ``center_lon`` | ground truth: WGS84 position of the photo centre's ground point |
| ``image_up_azimuth_deg`` | direction the photo's top edge faces, degrees clockwise from north (stands in for yaw) |
| ``agl_m`` | height above ground, m |
| ``gps_alt_m`` (optional) | GNSS altitude above mean sea level, m |
| ``footprint_width_m`` (optional) | ground width the photo covers, m (the field of view without ``camera.json``) |

The camera's field of view comes from ``camera.json``, else from ``footprint_width_m`` (the median over the rows of
``2 atan(footprint_width_m / (2 agl_m))``), else from the replay's ``--hfov-deg``; with none of them the replay stops
with that error. With both, ``footprint_width_m`` is checked against ``camera.json`` (a warning beyond 5 %).

``gps_lat``, ``gps_lon`` (the photo's own GNSS: the replay sends GNSS for the first frame only, from the truth) and
``affine_anisotropy`` are known and not used (logged at INFO); any other column gets a warning (a misspelt name
would otherwise be ignored silently).
"""

from __future__ import annotations

import abc
import csv
import json
import logging
import math
import statistics
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Iterator

from .errors import SequenceError

log = logging.getLogger(__name__)

REQUIRED_COLUMNS = ("file", "time", "center_lat", "center_lon", "image_up_azimuth_deg", "agl_m")
OPTIONAL_COLUMNS = ("gps_alt_m", "footprint_width_m")
UNUSED_COLUMNS = {"gps_lat": "the photo's own GNSS (the replay sends GNSS for the first frame only, from the truth)",
                  "gps_lon": "the photo's own GNSS",
                  "affine_anisotropy": "how far the photo is from nadir (the replay assumes a level camera)"}
HFOV_MISMATCH = 0.05  # footprint_width_m vs camera.json: warn beyond this relative difference


@dataclass(frozen=True)
class LabelWindow:
    """A labelled reference window of a frame (UL14's satellite crop): its WGS84 corners, ``tl`` = the corner of
    pixel (0, 0), ``br`` = the corner of pixel (H, W), with UL14's linear pixel <-> degree relation
    (``lon = tl_lon + (br_lon - tl_lon) * col / W``, ``lat = tl_lat - (tl_lat - br_lat) * row / H``). RDS needs only
    positions as fractions of the window's height and width, so the window's size in pixels is not stored."""

    tl_lat_deg: float
    tl_lon_deg: float
    br_lat_deg: float
    br_lon_deg: float

    def to_fraction(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """WGS84 (lat, lon) -> (row / H, col / W) in this window."""
        return ((self.tl_lat_deg - lat_deg) / (self.tl_lat_deg - self.br_lat_deg),
                (lon_deg - self.tl_lon_deg) / (self.br_lon_deg - self.tl_lon_deg))


@dataclass(frozen=True)
class SequenceItem:
    """One frame of a sequence. ``t_us`` counts from the sequence start; yaw is degrees clockwise from north.

    ``roll_deg`` / ``pitch_deg``: the vehicle attitude streamed in ATTITUDE (degrees, right wing down / nose up
    positive; 0 where the sequence does not record it). ``label_window``: a labelled reference window for RDS, when
    the sequence has one (UL14), else ``None``."""

    index: int
    t_us: int
    image_path: Path
    truth_lat_deg: float
    truth_lon_deg: float
    yaw_deg: float
    alt_agl_m: float
    alt_msl_m: float | None
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    label_window: LabelWindow | None = None


class Sequence(abc.ABC):
    """Frames + telemetry + ground truth over time."""

    name: str
    hfov_deg: float | None

    @abc.abstractmethod
    def __iter__(self) -> Iterator[SequenceItem]: ...

    @abc.abstractmethod
    def __len__(self) -> int: ...


def _float(row: dict, col: str, where: str) -> float:
    try:
        value = float(row[col])
    except (TypeError, ValueError):
        raise SequenceError(f"{where}: column {col!r} is not a number: {row[col]!r}") from None
    if not math.isfinite(value):
        raise SequenceError(f"{where}: column {col!r} is not finite: {row[col]!r}")
    return value


class FolderCsvSequence(Sequence):
    def __init__(self, folder: str | Path, csv_name: str = "flight.csv"):
        self.folder = Path(folder)
        self.csv_path = self.folder / csv_name
        if not self.folder.is_dir():
            raise SequenceError(f"{self.folder}: sequence folder does not exist")
        if not self.csv_path.is_file():
            raise SequenceError(f"{self.csv_path}: sequence CSV does not exist")
        self.name = self.folder.name
        photos = self.folder / "photos"
        self.photo_dir = photos if photos.is_dir() else self.folder
        camera_hfov = self._read_camera()
        self._items = self._read_csv()
        self.hfov_deg = self._field_of_view(camera_hfov)

    def _read_camera(self) -> float | None:
        path = self.folder / "camera.json"
        if not path.is_file():
            return None
        try:
            hfov = float(json.loads(path.read_text(encoding="utf-8"))["hfov_deg"])
        except (ValueError, KeyError, TypeError) as exc:
            raise SequenceError(f"{path}: needs a numeric 'hfov_deg': {exc}") from None
        return hfov

    def _read_csv(self) -> list[SequenceItem]:
        with open(self.csv_path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            header = reader.fieldnames or []
            missing = [c for c in REQUIRED_COLUMNS if c not in header]
            if missing:
                raise SequenceError(f"{self.csv_path}: missing column(s) {', '.join(missing)}")
            self._note_columns(header)
            rows = list(reader)
        if not rows:
            raise SequenceError(f"{self.csv_path}: no rows")
        items = []
        t0 = None
        for i, row in enumerate(rows):
            where = f"{self.csv_path}:{i + 2}"
            try:
                t = datetime.fromisoformat(row["time"])
            except (TypeError, ValueError):
                raise SequenceError(f"{where}: column 'time' is not ISO 8601: {row['time']!r}") from None
            t0 = t0 or t
            t_us = int(round((t - t0).total_seconds() * 1e6))
            if items and t_us < items[-1].t_us:
                raise SequenceError(f"{where}: time goes backwards ({row['time']})")
            alt_msl = _float(row, "gps_alt_m", where) if row.get("gps_alt_m") not in (None, "") else None
            if row.get("footprint_width_m") not in (None, ""):
                width, agl = _float(row, "footprint_width_m", where), _float(row, "agl_m", where)
                if width <= 0 or agl <= 0:
                    raise SequenceError(f"{where}: footprint_width_m and agl_m must be > 0, got {width!r} and "
                                        f"{agl!r}")
                self._footprint_hfov.append(math.degrees(2 * math.atan(width / (2 * agl))))
            items.append(SequenceItem(
                index=i, t_us=t_us, image_path=self.photo_dir / row["file"],
                truth_lat_deg=_float(row, "center_lat", where), truth_lon_deg=_float(row, "center_lon", where),
                yaw_deg=_float(row, "image_up_azimuth_deg", where) % 360.0,
                alt_agl_m=_float(row, "agl_m", where), alt_msl_m=alt_msl))
        return items

    def _note_columns(self, header: list[str]) -> None:
        self._footprint_hfov: list[float] = []
        unused = [c for c in header if c in UNUSED_COLUMNS]
        unknown = [c for c in header if c not in (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS, *UNUSED_COLUMNS)]
        if unused:
            log.info("%s: column(s) not used: %s", self.csv_path,
                     "; ".join(f"{c}: {UNUSED_COLUMNS[c]}" for c in unused))
        if unknown:
            log.warning("%s: unknown column(s) %s ignored (known: %s)", self.csv_path, ", ".join(unknown),
                        ", ".join((*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS, *UNUSED_COLUMNS)))

    def _field_of_view(self, camera_hfov: float | None) -> float | None:
        """camera.json's field of view, checked against footprint_width_m; else footprint_width_m's; else None."""
        if not self._footprint_hfov:
            return camera_hfov
        from_footprint = statistics.median(self._footprint_hfov)
        if camera_hfov is None:
            log.info("%s: field of view %.1f deg from footprint_width_m / agl_m (no camera.json)", self.csv_path,
                     from_footprint)
            return from_footprint
        if abs(from_footprint / camera_hfov - 1) > HFOV_MISMATCH:
            log.warning("%s: footprint_width_m / agl_m give a field of view of %.1f deg, camera.json says %.1f deg "
                        "(used)", self.csv_path, from_footprint, camera_hfov)
        return camera_hfov

    def __iter__(self) -> Iterator[SequenceItem]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)
