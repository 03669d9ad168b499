"""A flight log joined by time with a folder of camera frames, as a replay sequence.

The log is a MAVLink telemetry log (``.tlog``: each record an 8-byte big-endian microsecond timestamp, the time
the ground station logged it, followed by one MAVLink v1 or v2 packet) or an ArduPilot DataFlash log (``.bin``,
read with pymavlink's ``DFReader``). :func:`read_log_tracks` is the only function that opens a log; it reads:

| what | ``.tlog`` | ``.bin`` |
|---|---|---|
| fused position (source ``"fused"``) | GLOBAL_POSITION_INT lat, lon (1e-7 deg), alt (mm AMSL) | POS Lat, Lng, Alt |
| GNSS position (source ``"gnss"``) | GPS_RAW_INT with fix_type >= 3 | GPS with Status >= 3 |
| height above home | GLOBAL_POSITION_INT.relative_alt (mm) | POS.RelHomeAlt (m) |
| yaw | ATTITUDE.yaw (rad, -pi..pi, clockwise from north) | ATT.Yaw (deg) |

Clock: every sample is placed on the log's own clock in seconds: the tlog record time (UNIX seconds of the ground
station) or DataFlash's ``_timestamp`` (UNIX time from the GPS week/ms when the log has it, else seconds since
boot). ``position_source="auto"`` uses the fused position when the log has it (higher rate, and it carries the
height above home), else the GNSS one. The recorded flight is assumed to have had GNSS: its position is the ground
truth.

Frames: image files in ``frames_dir``. With a ``frames.csv`` (columns ``file`` and ``time_s``, seconds on the log's
clock, or ``time_usec``, microseconds), those rows in time order; without one, every image whose file name ends in
a timestamp: ``<anything>_<number>.<ext>`` or ``<number>.<ext>``, where a number with a decimal point is seconds
and an integer is microseconds (>= 1e15), milliseconds (>= 1e12) or seconds. ``time_offset_s`` is added to every
frame time to put it on the log's clock (``t_log = t_frame + time_offset_s``).

Per frame, linear interpolation between the two samples around ``t_log`` gives the truth (WGS84 lat/lon), the
AMSL altitude, the height above ground (``alt_msl_m - ground_alt_msl_m`` when that is given, else the height above
home) and the yaw (interpolated along the shorter arc, degrees clockwise from north in [0, 360)). A frame outside
a series' time span, or in a gap of it longer than ``max_gap_s``, is a :class:`SequenceError` naming the frame.
``hfov_deg`` comes from the argument or ``camera.json`` ({"hfov_deg": ...}) in ``frames_dir``.

Not using ``pymavlink.mavutil.mavlink_connection`` on purpose: it opens plain MAVLink with whatever dialect and
protocol version the process's environment selects (v1 by default, which drops MAVLink 2 packets), and it
*executes* a file whose path contains ``/bin/``.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import mmap
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from .errors import SequenceError
from .replay_options import LOG_SUFFIXES, POSITION_SOURCES
from .sequence import Sequence, SequenceItem

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp")
DEFAULT_MAX_GAP_S = 5.0
FRAMES_CSV = "frames.csv"

_ID_GPS_RAW_INT = mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT
_ID_ATTITUDE = mavlink2.MAVLINK_MSG_ID_ATTITUDE
_ID_GLOBAL_POSITION_INT = mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
_WANTED_IDS = frozenset((_ID_GPS_RAW_INT, _ID_ATTITUDE, _ID_GLOBAL_POSITION_INT))
_NAME_TIME = re.compile(r"(?:^|_)(\d+(?:\.\d+)?)$")


@dataclass(frozen=True, eq=False)
class Series:
    """Samples on the log clock: ``t_s`` strictly increasing seconds, ``values`` one column per row of samples."""

    name: str  # what the samples came from, e.g. "GLOBAL_POSITION_INT.relative_alt"
    t_s: np.ndarray
    values: np.ndarray  # len(t_s) x k

    @classmethod
    def from_samples(cls, name: str, samples: list[tuple[float, ...]], width: int) -> "Series":
        """From (t_s, v1, ..., v_width) tuples in any order."""
        arr = np.asarray(samples, dtype=float).reshape(len(samples), width + 1)
        if len(arr):
            arr = arr[np.argsort(arr[:, 0], kind="stable")]
            keep = np.append(np.diff(arr[:, 0]) > 0, True)  # of samples with equal times, keep the last
            arr = arr[keep]
        return cls(name, arr[:, 0].copy(), arr[:, 1:].copy())

    def __len__(self) -> int:
        return int(self.t_s.size)


@dataclass(frozen=True, eq=False)
class LogTracks:
    """What a log says about the vehicle over time (WGS84 degrees, metres, yaw degrees clockwise from north)."""

    path: Path
    position: Series  # lat_deg, lon_deg, alt_msl_m
    rel_alt: Series  # alt above home, m (empty when the log has none)
    yaw: Series  # yaw_deg, unwrapped (continuous), so linear interpolation takes the shorter arc


# -- logs ----------------------------------------------------------------------------------------------------------
def _tlog_packets(path: Path) -> Iterator[tuple[float, int, int, bytes]]:
    """(record time s, message id, source system, packet bytes) of every record of a tlog (memory-mapped)."""
    if path.stat().st_size == 0:
        raise SequenceError(f"{path}: empty log")
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
        i, n = 0, len(data)
        while i + 8 < n:
            (t_us,) = struct.unpack_from(">Q", data, i)
            magic = data[i + 8]
            if magic not in (mavlink2.PROTOCOL_MARKER_V1, mavlink2.PROTOCOL_MARKER_V2):
                raise SequenceError(f"{path}: byte {i}: not a tlog record (no MAVLink packet after the timestamp)")
            if i + (18 if magic == mavlink2.PROTOCOL_MARKER_V2 else 14) > n:  # cut off inside the header
                size = n
            elif magic == mavlink2.PROTOCOL_MARKER_V2:
                size = 12 + data[i + 9] + (mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN if data[i + 10] & 0x01 else 0)
                msg_id, sysid = data[i + 15] | (data[i + 16] << 8) | (data[i + 17] << 16), data[i + 13]
            else:
                size, msg_id, sysid = 8 + data[i + 9], data[i + 13], data[i + 11]
            if i + 8 + size > n:
                log.warning("%s: last record truncated at byte %d; ignored", path, i)
                return
            yield t_us * 1e-6, msg_id, sysid, bytes(data[i + 8:i + 8 + size])
            i += 8 + size


def _read_tlog(path: Path, system_id: int | None) -> dict[str, list[tuple[float, ...]]]:
    codec = mavlink2.MAVLink(None)
    out: dict[str, list[tuple[float, ...]]] = {"fused": [], "gnss": [], "rel_alt": [], "yaw": []}
    bad = 0
    for t_s, msg_id, sysid, packet in _tlog_packets(path):
        if msg_id not in _WANTED_IDS or (system_id is not None and sysid != system_id):
            continue
        try:
            msg = codec.decode(bytearray(packet))
        except mavlink2.MAVError:
            bad += 1
            continue
        if system_id is None:
            system_id = sysid  # the first system heard; other systems' messages are ignored
        if msg_id == _ID_GLOBAL_POSITION_INT:
            if msg.lat or msg.lon:
                out["fused"].append((t_s, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3))
                out["rel_alt"].append((t_s, msg.relative_alt * 1e-3))
        elif msg_id == _ID_GPS_RAW_INT:
            if msg.fix_type >= 3 and (msg.lat or msg.lon):
                out["gnss"].append((t_s, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3))
        elif math.isfinite(msg.yaw):
            out["yaw"].append((t_s, math.degrees(msg.yaw)))
    if bad:
        log.warning("%s: %d packet(s) with a bad checksum skipped", path, bad)
    return out


def _read_dataflash(path: Path) -> dict[str, list[tuple[float, ...]]]:
    from pymavlink import DFReader

    try:
        reader = DFReader.DFReader_binary(str(path))
    except Exception as exc:  # DFReader raises bare Exceptions (and struct errors) on a corrupt file
        raise SequenceError(f"{path}: not a readable DataFlash log: {type(exc).__name__}: {exc}") from None
    out: dict[str, list[tuple[float, ...]]] = {"fused": [], "gnss": [], "rel_alt": [], "yaw": []}
    try:
        while True:
            m = reader.recv_match(type=["POS", "GPS", "ATT"])
            if m is None:
                break
            kind, t_s = m.get_type(), float(m._timestamp)
            if kind == "POS" and (m.Lat or m.Lng):
                out["fused"].append((t_s, float(m.Lat), float(m.Lng), float(m.Alt)))
                if hasattr(m, "RelHomeAlt"):
                    out["rel_alt"].append((t_s, float(m.RelHomeAlt)))
            elif kind == "GPS" and getattr(m, "I", 0) == 0 and m.Status >= 3 and (m.Lat or m.Lng):
                out["gnss"].append((t_s, float(m.Lat), float(m.Lng), float(m.Alt)))
            elif kind == "ATT":
                out["yaw"].append((t_s, float(m.Yaw)))
    finally:
        reader.close()
    return out


def read_log_tracks(path: str | Path, position_source: str = "auto", system_id: int | None = None) -> LogTracks:
    """The position, height-above-home and yaw series of a ``.tlog`` or ``.bin`` log (see the module docstring).

    ``system_id``: the vehicle's MAVLink system id in a tlog (None: the first system that sends one of the
    messages read)."""
    path = Path(path)
    if position_source not in POSITION_SOURCES:
        raise SequenceError(f"position source must be one of {', '.join(POSITION_SOURCES)}, got {position_source!r}")
    if not path.is_file():
        raise SequenceError(f"{path}: log file does not exist")
    suffix = path.suffix.lower()
    if suffix == ".tlog":
        raw, names = _read_tlog(path, system_id), ("GLOBAL_POSITION_INT", "GPS_RAW_INT", "ATTITUDE.yaw",
                                                   "GLOBAL_POSITION_INT.relative_alt")
    elif suffix == ".bin":
        raw, names = _read_dataflash(path), ("POS", "GPS", "ATT.Yaw", "POS.RelHomeAlt")
    else:
        raise SequenceError(f"{path}: unknown log type {path.suffix!r} (known: {', '.join(LOG_SUFFIXES)})")
    source = position_source if position_source != "auto" else ("fused" if raw["fused"] else "gnss")
    pos_name = names[0] if source == "fused" else names[1]
    if not raw[source]:
        raise SequenceError(f"{path}: no {pos_name} position in the log (position source {position_source!r})")
    if not raw["yaw"]:
        raise SequenceError(f"{path}: no {names[2]} in the log")
    yaw = Series.from_samples(names[2], raw["yaw"], 1)
    yaw = Series(yaw.name, yaw.t_s, np.degrees(np.unwrap(np.radians(yaw.values[:, 0])))[:, None])
    return LogTracks(path=path, position=Series.from_samples(pos_name, raw[source], 3),
                     rel_alt=Series.from_samples(names[3], raw["rel_alt"], 1), yaw=yaw)


# -- frames --------------------------------------------------------------------------------------------------------
def time_from_name(name: str) -> float | None:
    """The timestamp (seconds) a frame's file name ends with, or None (see the module docstring)."""
    m = _NAME_TIME.search(Path(name).stem)
    if m is None:
        return None
    text = m.group(1)
    if "." in text:
        return float(text)
    value = int(text)
    return value * 1e-6 if value >= 10**15 else value * 1e-3 if value >= 10**12 else float(value)


def _csv_times(path: Path, folder: Path) -> list[tuple[Path, float]]:
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        header = reader.fieldnames or []
        col = "time_s" if "time_s" in header else "time_usec" if "time_usec" in header else None
        if "file" not in header or col is None:
            raise SequenceError(f"{path}: needs columns 'file' and 'time_s' (or 'time_usec'), has {header}")
        out = []
        for i, row in enumerate(reader):
            try:
                t = float(row[col])
            except (TypeError, ValueError):
                raise SequenceError(f"{path}:{i + 2}: column {col!r} is not a number: {row[col]!r}") from None
            if not math.isfinite(t):
                raise SequenceError(f"{path}:{i + 2}: column {col!r} is not finite: {row[col]!r}")
            image = folder / row["file"]
            if not image.is_file():
                raise SequenceError(f"{path}:{i + 2}: frame {row['file']!r} does not exist in {folder}")
            out.append((image, t * 1e-6 if col == "time_usec" else t))
    if not out:
        raise SequenceError(f"{path}: no rows")
    return out


def read_frame_times(frames_dir: str | Path, csv_name: str = FRAMES_CSV) -> list[tuple[Path, float]]:
    """(image path, frame time s) of every frame, in time order: from ``csv_name`` if present, else file names."""
    folder = Path(frames_dir)
    if not folder.is_dir():
        raise SequenceError(f"{folder}: frame folder does not exist")
    if (folder / csv_name).is_file():
        frames = _csv_times(folder / csv_name, folder)
    else:
        images = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
        if not images:
            raise SequenceError(f"{folder}: no {csv_name} and no image files")
        frames = []
        for p in images:
            t = time_from_name(p.name)
            if t is None:
                raise SequenceError(f"{p}: no {csv_name} in {folder} and the file name carries no timestamp "
                                    "(expected <name>_<time>.<ext>)")
            frames.append((p, t))
    frames.sort(key=lambda f: f[1])
    for (a, ta), (b, tb) in zip(frames, frames[1:]):
        if tb <= ta:
            raise SequenceError(f"{b}: frame time {tb!r} s equals that of {a.name}; frame times must differ")
    return frames


# -- the sequence --------------------------------------------------------------------------------------------------
def _interp(series: Series, t_s: float, frame: Path, max_gap_s: float) -> np.ndarray:
    ts = series.t_s
    if not ts[0] <= t_s <= ts[-1]:
        raise SequenceError(f"{frame}: frame time {t_s:.3f} s (log clock) is outside the log's {series.name} span "
                            f"{ts[0]:.3f}-{ts[-1]:.3f} s (check the time offset)")
    j = int(np.searchsorted(ts, t_s))
    if j > 0 and ts[j] != t_s and ts[j] - ts[j - 1] > max_gap_s:
        raise SequenceError(f"{frame}: frame time {t_s:.3f} s falls in a {ts[j] - ts[j - 1]:.1f} s gap of "
                            f"{series.name} (more than {max_gap_s:g} s)")
    return np.array([np.interp(t_s, ts, series.values[:, k]) for k in range(series.values.shape[1])])


class TlogSequence(Sequence):
    """Frames of ``frames_dir`` with the truth, yaw and height the log at ``log_path`` gives at their times."""

    def __init__(self, log_path: str | Path, frames_dir: str | Path, *, time_offset_s: float = 0.0,
                 ground_alt_msl_m: float | None = None, hfov_deg: float | None = None,
                 position_source: str = "auto", system_id: int | None = None,
                 max_gap_s: float = DEFAULT_MAX_GAP_S, csv_name: str = FRAMES_CSV):
        for label, value in (("time offset", time_offset_s), ("max gap", max_gap_s)):
            if not math.isfinite(value):
                raise SequenceError(f"{label} must be finite seconds, got {value!r}")
        if max_gap_s <= 0:
            raise SequenceError(f"max gap must be > 0 s, got {max_gap_s!r}")
        if ground_alt_msl_m is not None and not math.isfinite(ground_alt_msl_m):
            raise SequenceError(f"ground altitude must be finite metres, got {ground_alt_msl_m!r}")
        self.log_path, self.frames_dir = Path(log_path), Path(frames_dir)
        self.time_offset_s = float(time_offset_s)
        self.name = self.log_path.stem
        self.hfov_deg = hfov_deg if hfov_deg is not None else self._read_camera()
        self.tracks = read_log_tracks(self.log_path, position_source, system_id)
        if ground_alt_msl_m is None and not len(self.tracks.rel_alt):
            raise SequenceError(f"{self.log_path}: no height above home in the log ({self.tracks.rel_alt.name}): "
                                "give the ground altitude (ground_alt_msl_m, --ground-alt-m)")
        frames = read_frame_times(self.frames_dir, csv_name)
        t0 = frames[0][1] + self.time_offset_s
        self._items = []
        for i, (image, t_frame) in enumerate(frames):
            t_log = t_frame + self.time_offset_s
            lat, lon, alt_msl = _interp(self.tracks.position, t_log, image, max_gap_s)
            yaw = float(_interp(self.tracks.yaw, t_log, image, max_gap_s)[0]) % 360.0
            if ground_alt_msl_m is not None:
                alt_agl = float(alt_msl) - float(ground_alt_msl_m)
            else:
                alt_agl = float(_interp(self.tracks.rel_alt, t_log, image, max_gap_s)[0])
            if not alt_agl > 0:
                raise SequenceError(f"{image}: height above ground at frame time {t_log:.3f} s is {alt_agl:.2f} m "
                                    "(on the ground? trim the frames or give the ground altitude)")
            self._items.append(SequenceItem(
                index=i, t_us=int(round((t_log - t0) * 1e6)), image_path=image, truth_lat_deg=float(lat),
                truth_lon_deg=float(lon), yaw_deg=yaw, alt_agl_m=alt_agl, alt_msl_m=float(alt_msl)))
        log.info("%s: %d frames joined with %s (offset %+.3f s)", self.name, len(self._items),
                 self.tracks.position.name, self.time_offset_s)

    def _read_camera(self) -> float | None:
        path = self.frames_dir / "camera.json"
        if not path.is_file():
            return None
        try:
            return float(json.loads(path.read_text(encoding="utf-8"))["hfov_deg"])
        except (ValueError, KeyError, TypeError) as exc:
            raise SequenceError(f"{path}: needs a numeric 'hfov_deg': {exc}") from None

    def __iter__(self) -> Iterator[SequenceItem]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)
