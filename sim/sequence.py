"""Replay sequences: frames with capture time, ground truth and the telemetry an autopilot would have sent.

:class:`FolderCsvSequence` reads a folder holding ``flight.csv`` (one row per photo, in flight order), the photos
(in ``photos/`` or beside the CSV) and optionally ``camera.json`` ({"hfov_deg": ...}). Columns used:

| column | meaning |
|---|---|
| ``file`` | photo file name |
| ``time`` | capture time, ISO 8601 |
| ``center_lat``, ``center_lon`` | ground truth: WGS84 position of the photo centre's ground point |
| ``image_up_azimuth_deg`` | direction the photo's top edge faces, degrees clockwise from north (stands in for yaw) |
| ``agl_m`` | height above ground, m |
| ``gps_alt_m`` (optional) | GNSS altitude above mean sea level, m |
"""

from __future__ import annotations

import abc
import csv
import json
import math
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Iterator

from .errors import SequenceError

REQUIRED_COLUMNS = ("file", "time", "center_lat", "center_lon", "image_up_azimuth_deg", "agl_m")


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
        self.hfov_deg = self._read_camera()
        self._items = self._read_csv()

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
            items.append(SequenceItem(
                index=i, t_us=t_us, image_path=self.photo_dir / row["file"],
                truth_lat_deg=_float(row, "center_lat", where), truth_lon_deg=_float(row, "center_lon", where),
                yaw_deg=_float(row, "image_up_azimuth_deg", where) % 360.0,
                alt_agl_m=_float(row, "agl_m", where), alt_msl_m=alt_msl))
        return items

    def __iter__(self) -> Iterator[SequenceItem]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)
