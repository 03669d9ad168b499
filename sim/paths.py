"""Flight paths for synthetic sequences: waypoints flown at constant speed, and lawn-mower patterns.

Positions are WGS84 degrees; distances and azimuths along the path are geodesic (pyproj ``Geod``, WGS84), azimuths
degrees clockwise from true north. Lawn-mower lines run east-west in a local ENU frame (:class:`maps.LocalFrame`,
transverse Mercator), stepping north to south.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np
from pyproj import Geod

from maps import LocalFrame, Mosaic

from .errors import SimConfigError

log = logging.getLogger(__name__)

_GEOD = Geod(ellps="WGS84")
VALID_GRID_PX = 256  # resolution of the validity grid a map's lawn-mower is planned on


@dataclass(frozen=True)
class PathSample:
    """The vehicle at sequence time ``t_s``: WGS84 position and the path's track (degrees from true north)."""

    t_s: float
    lat_deg: float
    lon_deg: float
    track_deg: float


def sample_path(waypoints: Sequence[tuple[float, float]], speed_mps: float, frame_rate_hz: float,
                n_frames: int | None = None) -> list[PathSample]:
    """Positions every ``1 / frame_rate_hz`` s flying ``waypoints`` ((lat, lon), at least two) at ``speed_mps``;
    at most ``n_frames`` (default: until the last waypoint)."""
    if len(waypoints) < 2:
        raise SimConfigError(f"a path needs at least two waypoints, got {len(waypoints)}")
    if not (math.isfinite(speed_mps) and speed_mps > 0):
        raise SimConfigError(f"speed must be > 0 m/s, got {speed_mps!r}")
    if not (math.isfinite(frame_rate_hz) and frame_rate_hz > 0):
        raise SimConfigError(f"frame rate must be > 0 Hz, got {frame_rate_hz!r}")
    if n_frames is not None and n_frames < 1:
        raise SimConfigError(f"number of frames must be >= 1, got {n_frames!r}")
    segments = []  # (lat0, lon0, azimuth_deg, start_m, length_m)
    start = 0.0
    for (lat0, lon0), (lat1, lon1) in zip(waypoints, waypoints[1:]):
        az, _, dist = _GEOD.inv(lon0, lat0, lon1, lat1)
        if dist > 1e-6:
            segments.append((lat0, lon0, float(az), start, float(dist)))
            start += float(dist)
    if not segments:
        raise SimConfigError(f"path waypoints are all the same point: {waypoints[0]}")
    step_m = speed_mps / frame_rate_hz
    available = int(math.floor(start / step_m + 1e-9)) + 1
    count = available if n_frames is None else min(n_frames, available)
    if n_frames is not None and n_frames > available:
        log.warning("path is %.0f m long: %d frames at %.1f m apart, not %d", start, available, step_m, n_frames)
    out, k = [], 0
    for i in range(count):
        s = i * step_m
        while k + 1 < len(segments) and s >= segments[k + 1][3]:
            k += 1
        lat0, lon0, az, s0, _ = segments[k]
        lon, lat, back = _GEOD.fwd(lon0, lat0, az, s - s0)
        out.append(PathSample(i / frame_rate_hz, float(lat), float(lon), float((back + 180.0) % 360.0)))
    return out


def _lines(rows: Sequence[tuple[float, float, float]]) -> list[tuple[float, float]]:
    """Boustrophedon order of (north, west_east, east_end) lines -> ENU waypoints."""
    points = []
    for i, (north, e0, e1) in enumerate(rows):
        a, b = ((e0, north), (e1, north)) if i % 2 == 0 else ((e1, north), (e0, north))
        points += [a, b]
    return points


def box_lawnmower(south_deg: float, west_deg: float, north_deg: float, east_deg: float,
                  spacing_m: float) -> list[tuple[float, float]]:
    """East-west lines ``spacing_m`` apart over a WGS84 box, from its north edge to its south edge, as waypoints."""
    if not (south_deg < north_deg and west_deg < east_deg):
        raise SimConfigError(f"lawn-mower box must have south < north and west < east, got "
                             f"({south_deg}, {west_deg}, {north_deg}, {east_deg})")
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise SimConfigError(f"lawn-mower line spacing must be > 0 m, got {spacing_m!r}")
    frame = LocalFrame((south_deg + north_deg) / 2, (west_deg + east_deg) / 2)
    e_w, n_s = (float(v) for v in frame.to_enu(south_deg, west_deg))
    e_e, n_n = (float(v) for v in frame.to_enu(north_deg, east_deg))
    n_lines = int(math.floor((n_n - n_s) / spacing_m)) + 1
    enu = _lines([(n_n - i * spacing_m, e_w, e_e) for i in range(n_lines)])
    return [tuple(float(v) for v in frame.to_latlon(e, n)) for e, n in enu]


def _eroded_valid(mosaic: Mosaic, margin_m: float, grid_px: int):
    """The map's valid area on a north-up grid of ``grid_px`` px, eroded by ``margin_m``: (window, valid, m/px)."""
    w, s, e, n = mosaic.bounds_enu_m
    side_m = 1.02 * max(e - w, n - s)
    lat_c, lon_c = (float(v) for v in mosaic.frame.to_latlon((w + e) / 2, (s + n) / 2))
    window = mosaic.crop(lat_c, lon_c, side_m, grid_px, resampling="nearest")
    gsd = side_m / grid_px
    radius = int(math.ceil(margin_m / gsd))
    valid = window.valid.astype(np.uint8)
    if radius > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
        valid = cv2.erode(valid, kernel, borderValue=0)
    return window, valid, gsd


def _longest_run(line: np.ndarray) -> np.ndarray:
    cols = np.flatnonzero(line)
    if cols.size == 0:
        return cols
    runs = np.split(cols, np.flatnonzero(np.diff(cols) > 1) + 1)
    return max(runs, key=len)


def map_lawnmower(mosaic: Mosaic, spacing_m: float, margin_m: float,
                  grid_px: int = VALID_GRID_PX) -> list[tuple[float, float]]:
    """East-west lines ``spacing_m`` apart over the map's valid area, kept ``margin_m`` inside it (so a frame
    centred anywhere on them sees only map data), each line the longest valid run of its row, as waypoints."""
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise SimConfigError(f"lawn-mower line spacing must be > 0 m, got {spacing_m!r}")
    window, valid, gsd = _eroded_valid(mosaic, margin_m, grid_px)
    rows = np.flatnonzero(valid.any(axis=1))
    if rows.size == 0:
        raise SimConfigError(f"{mosaic.label}: no valid area left {margin_m:.0f} m inside the map for a lawn-mower")
    step = max(1, int(round(spacing_m / gsd)))
    lines = []
    for r in range(int(rows[0]), int(rows[-1]) + 1, step):
        best = _longest_run(valid[r])
        if len(best) >= 2:
            lines.append((r, int(best[0]), int(best[-1])))
    if not lines:
        raise SimConfigError(f"{mosaic.label}: the valid area {margin_m:.0f} m inside the map is too narrow")
    points = []
    for i, (r, c0, c1) in enumerate(lines):
        ends = [(r + 0.5, c0 + 0.5), (r + 0.5, c1 + 0.5)]
        for row, col in ends if i % 2 == 0 else ends[::-1]:
            points.append(window.pixel_to_latlon(row, col))
    return points


def map_transit(mosaic: Mosaic, margin_m: float, grid_px: int = VALID_GRID_PX) -> list[tuple[float, float]]:
    """A straight line across the map's valid area, ``margin_m`` inside it: the longest valid run of the middle
    row (west to east) or, on a map taller than wide, of the middle column (north to south); two waypoints."""
    window, valid, _ = _eroded_valid(mosaic, margin_m, grid_px)
    rows, cols = np.flatnonzero(valid.any(axis=1)), np.flatnonzero(valid.any(axis=0))
    if rows.size == 0:
        raise SimConfigError(f"{mosaic.label}: no valid area left {margin_m:.0f} m inside the map for a transit")
    if rows[-1] - rows[0] > cols[-1] - cols[0]:  # taller than wide: north to south along the middle column
        c = int((cols[0] + cols[-1]) // 2)
        run = _longest_run(valid[:, c])
        ends = [(run[0] + 0.5, c + 0.5), (run[-1] + 0.5, c + 0.5)] if len(run) >= 2 else []
    else:
        r = int((rows[0] + rows[-1]) // 2)
        run = _longest_run(valid[r])
        ends = [(r + 0.5, run[0] + 0.5), (r + 0.5, run[-1] + 0.5)] if len(run) >= 2 else []
    if not ends:
        raise SimConfigError(f"{mosaic.label}: the valid area {margin_m:.0f} m inside the map is too narrow")
    return [window.pixel_to_latlon(row, col) for row, col in ends]


def path_length_m(waypoints: Sequence[tuple[float, float]]) -> float:
    """Geodesic length of the path through ``waypoints`` ((lat, lon)), metres."""
    return float(sum(_GEOD.inv(a[1], a[0], b[1], b[0])[2] for a, b in zip(waypoints, waypoints[1:])))


def repeat_path(waypoints: Sequence[tuple[float, float]], min_length_m: float) -> list[tuple[float, float]]:
    """The path flown forth and back (turning at its ends: the map's edge) until it is at least ``min_length_m``
    long; the waypoints unchanged if they already are."""
    once = path_length_m(waypoints)
    if once <= 0:
        raise SimConfigError(f"a path to repeat must have a length, got {len(waypoints)} waypoint(s) of 0 m")
    out = [tuple(p) for p in waypoints]
    forward = False
    while path_length_m(out) < min_length_m:
        leg = list(waypoints) if forward else list(waypoints)[::-1]
        out += [tuple(p) for p in leg[1:]]
        forward = not forward
    return out
