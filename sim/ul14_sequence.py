"""UL14 test folders, in the dataset's original on-disk layout, as replay sequences (one per place and height).

Layout (the one the UL14 authors' generator and ``navsvc dataset ul14`` write)::

    <root>/test/<Place>_<HeightDir>_<imgname>/UAV/0.JPG        north-up UAV image
    <root>/test/<Place>_<HeightDir>_<imgname>/Satellite/k.jpg  satellite crops (used only to build the map)
    <root>/test/<Place>_<HeightDir>_<imgname>/GPS_info.json    {"UAV": {"E": lon, "N": lat, ["footprint_m"]},
                                                                "Satellite": {"k.jpg": {"tl_E", "tl_N", ...}}}

``root`` may also be the ``test`` folder itself. ``Place`` and ``HeightDir`` contain no ``_``; ``imgname`` is the
rest of the folder name. The folders of one (place, height) ordered by ``imgname`` (natural order: ``2`` before
``10``) form one flight; :func:`ul14_groups` lists what a root holds and :class:`Ul14Sequence` selects one.

What each :class:`SequenceItem` carries, and why:

- truth: ``GPS_info.json`` ``UAV.N`` / ``UAV.E`` (WGS84 degrees), the ground point under the UAV image's centre.
- ``t_us``: UL14 has no timestamps. Frame ``i`` of the flight is stamped ``i * frame_interval_s`` (default
  :data:`DEFAULT_FRAME_INTERVAL_S` = 1 s); the filter's motion model sees that cadence, so pick it to match the
  spacing of the positions. The ``navsvc dataset ul14`` photo mode keeps a flight's order (imgname = CSV row), not
  its times; its rendered mode draws positions at random, so those folders are not a flight.
- ``yaw_deg`` = 0: ``GPS_info.json`` records no yaw. The ``navsvc`` writer stores north-up UAV images (photos
  rotated north-up with their recorded azimuth; rendered views north-up up to the shift profile's unrecorded yaw
  error), and the original UL14 images are matched to north-up satellite crops without any rotation, so they are
  taken as north-up too.
- ``alt_agl_m`` and the sequence's ``hfov_deg``: the daemon uses the two only through the ground side of the square
  image, ``footprint_m = 2 * alt_agl_m * tan(hfov_deg / 2)``. When ``GPS_info.json`` gives ``UAV.footprint_m``
  (the ``navsvc`` writer does), the height is that footprint's equivalent at the sequence's field of view, so every
  frame has its exact scale; the field of view is ``hfov_deg`` if given, else the one that puts the median frame at
  ``alt_agl_m`` if given, else at the folder's height (``HeightDir`` read as metres), else
  :data:`DEFAULT_HFOV_DEG`. Without ``footprint_m`` (the
  original UL14) the height is ``alt_agl_m`` if given, else ``HeightDir`` in metres, and ``hfov_deg`` must be given
  (the UAV images' field of view is not recorded): give it to this class, not to :func:`sim.replay.replay`.
- ``alt_msl_m`` = None (not recorded).
- ``label_window``: the corners (``tl_N/tl_E``, ``br_N/br_E``) of the folder's first satellite crop in natural name
  order (``0.jpg`` before ``1.jpg``), so the replay report can give RDS against that crop; ``None`` when
  ``GPS_info.json`` lists no crop with all four corners.

The original UL14 train layout (``train/<Place>_<idx>/UAV/0.JPG`` + ``Satellite/0.tif``, no ``GPS_info.json``) has
no coordinates and no flight order, so it cannot be a replay sequence and is not read here.

:func:`build_place_mosaic` builds one map per place from the satellite crops of every height
(:func:`maps.build.build_from_ul14`: EPSG:4326 COG at the finest crop's resolution); its errors are
:class:`maps.MapBuildError`.
"""

from __future__ import annotations

import json
import logging
import math
import re
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from maps.build import build_from_ul14

from .errors import SequenceError
from .replay_options import DEFAULT_FRAME_INTERVAL_S
from .sequence import LabelWindow, Sequence, SequenceItem

log = logging.getLogger(__name__)

DEFAULT_HFOV_DEG = 60.0
UAV_NAMES = ("0.JPG", "0.jpg", "0.jpeg", "0.JPEG", "0.png", "0.PNG")


def _natural_key(text: str) -> tuple:
    return tuple((0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", text) if t)


def ul14_test_dir(root: str | Path) -> Path:
    """The folder holding the sample folders: ``root/test`` when it exists, else ``root``."""
    root = Path(root)
    if not root.is_dir():
        raise SequenceError(f"{root}: UL14 folder does not exist")
    return root / "test" if (root / "test").is_dir() else root


def _split_name(name: str) -> tuple[str, str, str] | None:
    parts = name.split("_", 2)
    if len(parts) != 3 or not all(parts):
        return None
    return parts[0], parts[1], parts[2]


def _scan(root: str | Path) -> tuple[Path, dict[tuple[str, str], list[Path]]]:
    """(test folder, {(place, height): sample folders in image-name order})."""
    folder = ul14_test_dir(root)
    groups: dict[tuple[str, str], list[Path]] = {}
    for d in folder.iterdir():
        if not d.is_dir() or d.name.startswith("."):
            continue
        parts = _split_name(d.name)
        if parts is None or not (d / "UAV").is_dir():
            raise SequenceError(f"{d}: not a UL14 test sample folder (<Place>_<HeightDir>_<imgname> with UAV/)")
        groups.setdefault(parts[:2], []).append(d)
    if not groups:
        raise SequenceError(f"{folder}: no UL14 sample folders (<Place>_<HeightDir>_<imgname>/)")
    for dirs in groups.values():
        dirs.sort(key=lambda d: _natural_key(_split_name(d.name)[2]))
    return folder, groups


def _counts(groups: dict[tuple[str, str], list[Path]]) -> dict[tuple[str, str], int]:
    return {k: len(groups[k]) for k in sorted(groups, key=lambda k: (k[0], _natural_key(k[1])))}


def ul14_groups(root: str | Path) -> dict[tuple[str, str], int]:
    """Every (place, height) of a UL14 test folder with its number of frames, in natural order."""
    return _counts(_scan(root)[1])


def is_ul14_root(path: str | Path) -> bool:
    """Whether ``path`` (or its ``test/``) holds UL14 test sample folders (a cheap check for format detection)."""
    path = Path(path)
    folder = path / "test" if (path / "test").is_dir() else path
    if not folder.is_dir():
        return False
    return any(d.is_dir() and _split_name(d.name) is not None and (d / "UAV").is_dir() and
               (d / "GPS_info.json").is_file() for d in folder.iterdir())


def _describe(groups: dict[tuple[str, str], int]) -> str:
    return ", ".join(f"place {p!r} height {h!r} ({n} frames)" for (p, h), n in groups.items())


def select_group(root: str | Path, place: str | None = None, height: str | int | None = None) -> tuple[str, str]:
    """The one (place, height) matching the selectors (None = any); :class:`SequenceError` listing what exists when
    none or several match."""
    folder, groups = _scan(root)
    return _select(folder, _counts(groups), place, height)


def _select(folder: Path, groups: dict[tuple[str, str], int], place: str | None,
            height: str | int | None) -> tuple[str, str]:
    height = None if height is None else str(height)  # folder names are strings: 150 and "150" select the same
    match = [k for k in groups if (place is None or k[0] == place) and (height is None or k[1] == height)]
    if len(match) == 1:
        return match[0]
    wanted = (f"place {place!r}" if place is not None else "any place") + \
        (f", height {height!r}" if height is not None else ", any height")
    if not match:
        raise SequenceError(f"{folder}: no UL14 sequence for {wanted}; available: {_describe(groups)}")
    raise SequenceError(f"{folder}: {len(match)} UL14 sequences for {wanted}; choose one with place= and height= "
                        f"(--place, --height): {_describe({k: groups[k] for k in match})}")


@dataclass(frozen=True)
class Ul14Frame:
    """One sample folder of a flight: its UAV image and what ``GPS_info.json`` says (WGS84 degrees, metres)."""

    folder: Path
    image_name: str
    uav_path: Path
    lat_deg: float
    lon_deg: float
    footprint_m: float | None
    label_window: LabelWindow | None = None


def _number(value, path: Path, key: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise SequenceError(f"{path}: {key} is not a number: {value!r}") from None
    if not math.isfinite(out):
        raise SequenceError(f"{path}: {key} is not finite: {value!r}")
    return out


def read_ul14_frame(folder: Path) -> Ul14Frame:
    """The UAV image path and ``GPS_info.json`` UAV entry of one sample folder."""
    uav_path = next((folder / "UAV" / n for n in UAV_NAMES if (folder / "UAV" / n).is_file()), None)
    if uav_path is None:
        raise SequenceError(f"{folder / 'UAV'}: no UAV image (looked for {', '.join(UAV_NAMES[:2])})")
    gps_path = folder / "GPS_info.json"
    try:
        doc = json.loads(gps_path.read_text(encoding="utf-8"))
        uav = doc["UAV"]
        lon_raw, lat_raw = uav["E"], uav["N"]
    except FileNotFoundError:
        raise SequenceError(f"{gps_path}: missing") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise SequenceError(f"{gps_path}: needs UAV.E and UAV.N ({type(exc).__name__}: {exc})") from None
    lat, lon = _number(lat_raw, gps_path, "UAV.N"), _number(lon_raw, gps_path, "UAV.E")
    if not (abs(lat) <= 90 and abs(lon) <= 360):
        raise SequenceError(f"{gps_path}: UAV position is not WGS84 degrees: N={lat!r}, E={lon!r}")
    foot = uav.get("footprint_m") if isinstance(uav, dict) else None
    if foot is not None:
        foot = _number(foot, gps_path, "UAV.footprint_m")
        if foot <= 0:
            raise SequenceError(f"{gps_path}: UAV.footprint_m must be > 0 m, got {foot!r}")
    sats = doc.get("Satellite") if isinstance(doc, dict) else None
    return Ul14Frame(folder, _split_name(folder.name)[2], uav_path, lat, lon, foot, _label_window(sats, gps_path))


def _label_window(sats, path: Path) -> LabelWindow | None:
    """The first satellite crop (natural name order) with all four corners, as a :class:`LabelWindow`."""
    if not isinstance(sats, dict):
        return None
    for name in sorted(sats, key=_natural_key):
        entry = sats[name]
        if isinstance(entry, dict) and all(k in entry for k in ("tl_N", "tl_E", "br_N", "br_E")):
            tl_n, tl_e, br_n, br_e = (_number(entry[k], path, f"Satellite.{name}.{k}")
                                      for k in ("tl_N", "tl_E", "br_N", "br_E"))
            if tl_n == br_n or tl_e == br_e:
                raise SequenceError(f"{path}: Satellite.{name} has an empty extent: tl=({tl_n}, {tl_e}), "
                                    f"br=({br_n}, {br_e})")
            return LabelWindow(tl_n, tl_e, br_n, br_e)
    return None


def _height_m(height: str) -> float | None:
    try:
        h = float(height)
    except ValueError:
        return None
    return h if math.isfinite(h) and h > 0 else None


class Ul14Sequence(Sequence):
    """One UL14 flight: the frames of ``place`` at ``height`` (folder-name strings; None = the only one there is).

    ``frame_interval_s``: time between frames (UL14 has none). ``hfov_deg`` / ``alt_agl_m``: see the module
    docstring for how the camera model is chosen. Iterating yields frames in image-name order, ``t_us`` from 0.
    """

    def __init__(self, root: str | Path, place: str | None = None, height: str | int | None = None, *,
                 frame_interval_s: float = DEFAULT_FRAME_INTERVAL_S, hfov_deg: float | None = None,
                 alt_agl_m: float | None = None):
        if not (math.isfinite(frame_interval_s) and frame_interval_s > 0):
            raise SequenceError(f"frame interval must be > 0 s, got {frame_interval_s!r}")
        if hfov_deg is not None and not (math.isfinite(hfov_deg) and 0 < hfov_deg < 180):
            raise SequenceError(f"hfov_deg must be in (0, 180), got {hfov_deg!r}")
        if alt_agl_m is not None and not (math.isfinite(alt_agl_m) and alt_agl_m > 0):
            raise SequenceError(f"alt_agl_m must be > 0 m, got {alt_agl_m!r}")
        self.root = Path(root)
        self.test_dir, groups = _scan(root)
        self.place, self.height = _select(self.test_dir, _counts(groups), place, height)
        self.name = f"{self.place}_{self.height}"
        self.frame_interval_s = float(frame_interval_s)
        self.frames = tuple(read_ul14_frame(d) for d in groups[(self.place, self.height)])
        self.hfov_deg, alts = self._camera(hfov_deg, alt_agl_m)
        step_us = int(round(self.frame_interval_s * 1e6))
        self._items = [SequenceItem(index=i, t_us=i * step_us, image_path=f.uav_path, truth_lat_deg=f.lat_deg,
                                    truth_lon_deg=f.lon_deg, yaw_deg=0.0, alt_agl_m=alt, alt_msl_m=None,
                                    label_window=f.label_window)
                       for i, (f, alt) in enumerate(zip(self.frames, alts))]
        log.info("UL14 %s: %d frames, hfov %s deg", self.name, len(self._items), self.hfov_deg)

    def _camera(self, hfov_deg: float | None, alt_agl_m: float | None) -> tuple[float | None, list[float]]:
        with_foot = [f for f in self.frames if f.footprint_m is not None]
        height_m = alt_agl_m if alt_agl_m is not None else _height_m(self.height)
        if with_foot and len(with_foot) != len(self.frames):
            bad = next(f for f in self.frames if f.footprint_m is None)
            raise SequenceError(f"{bad.folder / 'GPS_info.json'}: no UAV.footprint_m, but other frames of "
                                f"{self.name} have one (all or none)")
        if with_foot:
            if hfov_deg is None:
                median_foot = statistics.median(f.footprint_m for f in self.frames)
                hfov_deg = (math.degrees(2.0 * math.atan(median_foot / (2.0 * height_m))) if height_m is not None
                            else DEFAULT_HFOV_DEG)
            k = 2.0 * math.tan(math.radians(hfov_deg) / 2.0)
            return float(hfov_deg), [f.footprint_m / k for f in self.frames]
        if height_m is None:
            raise SequenceError(f"{self.test_dir}: height folder {self.height!r} is not metres and GPS_info.json has "
                                "no UAV.footprint_m: give alt_agl_m")
        if hfov_deg is None:
            log.warning("UL14 %s: no UAV.footprint_m and no hfov_deg: the replay needs a field of view", self.name)
        return hfov_deg, [float(height_m)] * len(self.frames)

    def build_mosaic(self, out: str | Path, res_m: float | None = None, **cog_options) -> Path:
        """This sequence's place as one map at ``out`` (see :func:`build_place_mosaic`)."""
        return build_place_mosaic(self.root, self.place, out, res_m=res_m, **cog_options)

    def __iter__(self) -> Iterator[SequenceItem]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)


def build_place_mosaic(root: str | Path, place: str, out: str | Path, res_m: float | None = None,
                       **cog_options) -> Path:
    """A COG (EPSG:4326) at ``out`` from the satellite crops of every sample of ``place`` (all heights), placed by
    their ``GPS_info.json`` corners, finest on top; ``res_m`` = output resolution (default: the finest crop's)."""
    return build_from_ul14(ul14_test_dir(root), place, out, res_m=res_m, **cog_options)
