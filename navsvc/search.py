"""Search windows fitted to the map: how wide a window may be, where it goes, and whether what comes back is searched.

Window sides are ground metres. The estimator's window for a frame is ``2 n_sigma_window sigma + footprint``
(:func:`navsvc.tracking.single_window`), or when LOST a grid of windows of the upper bound
(:func:`navsvc.tracking.coarse_grid`), with the bounds ``[lo_m, hi_m]`` from :func:`side_bounds`:

1. ``[search_side_m, max_search_side_m]`` of ``[estimator]``;
2. clamped into the localizer's ``window_side_range_m`` (the sides it was trained on), when it has one;
3. capped at the map's valid extent (:func:`map_extent`): no window is wider than the longer side of the box around
   the map's valid pixels, since such a window, centred on the map, already shows all of it; the cap never goes
   below the localizer's range (that window is then partly off the map, see below).

Per frame the side is raised to at least ``MIN_SIDE_PER_VIEW`` times the view's footprint (:func:`fit_to_view`), so
that the view has placements to slide over even on a map about as small as the view.

Placement (:func:`centre_on_map`): the window stays centred on the prior, moved only as far as needed to lie inside
the raster's box along each axis where the map's valid box is wider than the window; along an axis where it is not,
the window is centred on the valid box, so that a map smaller than the window is searched whole. What still lies off
the map comes back from :meth:`maps.Mosaic.crop` as invalid pixels, which the localizers never match on. Such a window is searched (:func:`refusal`) unless its valid pixels cannot hold one view (less valid area than the
footprint's square), or less than ``min_valid_fraction`` of its part inside the map's valid box is valid (a window
over a hole in the map: nodata or masked pixels among valid ones).

Frames: the mosaic's local ENU frame (:attr:`maps.Mosaic.frame`), metres east and north; a box is
``(east0_m, north0_m, east1_m, north1_m)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from maps import MapError, Mosaic, Window

#: a window is at least this many times as wide as the view (room for the view to slide)
MIN_SIDE_PER_VIEW = 1.25
#: pixels a side of the coarse whole-map crop that measures the valid extent
EXTENT_GRID_PX = 512
#: a map wider than this (m) is not scanned for its valid extent: its raster box is used (windows are far smaller)
EXTENT_SCAN_MAX_M = 3000.0
#: pixels a side of the coarse valid mask that measures a window's view placements
PLACEMENT_GRID_PX = 128


@dataclass(frozen=True)
class MapExtent:
    """A box in the mosaic's local ENU frame (metres) around the map's valid pixels, and ``raster_enu_m`` the box
    around the whole raster (:attr:`maps.Mosaic.bounds_enu_m`; default: the same box)."""

    east0_m: float
    north0_m: float
    east1_m: float
    north1_m: float
    raster_enu_m: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.raster_enu_m is None:
            object.__setattr__(self, "raster_enu_m", (self.east0_m, self.north0_m, self.east1_m, self.north1_m))

    @property
    def width_m(self) -> float:
        return self.east1_m - self.east0_m

    @property
    def height_m(self) -> float:
        return self.north1_m - self.north0_m

    @property
    def longest_m(self) -> float:
        return max(self.width_m, self.height_m)

    @property
    def shortest_m(self) -> float:
        return min(self.width_m, self.height_m)

    def distance_m(self, east_m: float, north_m: float) -> float:
        """Distance (m) from local ENU (east_m, north_m) to the box; 0 inside it."""
        de = max(self.east0_m - east_m, 0.0, east_m - self.east1_m)
        dn = max(self.north0_m - north_m, 0.0, north_m - self.north1_m)
        return math.hypot(de, dn)

    def overlap_m2(self, east_m: float, north_m: float, side_m: float) -> float:
        """Area (m^2) of the square of ``side_m`` centred on local ENU (east_m, north_m) that lies inside the box."""
        half = side_m / 2.0
        w = min(self.east1_m, east_m + half) - max(self.east0_m, east_m - half)
        h = min(self.north1_m, north_m + half) - max(self.north0_m, north_m - half)
        return max(0.0, w) * max(0.0, h)

    def describe(self) -> str:
        return f"{self.width_m:.0f} x {self.height_m:.0f} m"


def map_extent(mosaic: Mosaic, grid_px: int = EXTENT_GRID_PX, max_scan_m: float = EXTENT_SCAN_MAX_M) -> MapExtent:
    """The box around the map's valid pixels in the mosaic's local ENU frame: the raster's box
    (:attr:`maps.Mosaic.bounds_enu_m`) narrowed to the valid pixels of one north-up ``grid_px`` crop covering the
    whole map (nearest resampling, so up to one coarse pixel wider than exact). A map wider than ``max_scan_m``, or
    whose crop fails, keeps the raster's box."""
    e0, n0, e1, n1 = (float(v) for v in mosaic.bounds_enu_m)
    box = MapExtent(e0, n0, e1, n1, (e0, n0, e1, n1))
    if box.longest_m > max_scan_m:
        return box
    lat, lon = mosaic.frame.to_latlon(0.5 * (e0 + e1), 0.5 * (n0 + n1))
    try:
        window = mosaic.crop(float(lat), float(lon), 1.02 * box.longest_m, grid_px, resampling="nearest")
    except MapError:
        return box
    rows, cols = np.flatnonzero(window.valid.any(axis=1)), np.flatnonzero(window.valid.any(axis=0))
    if rows.size == 0:
        return box
    r = np.array([rows[0], rows[0], rows[-1] + 1, rows[-1] + 1], float)
    c = np.array([cols[0], cols[-1] + 1, cols[0], cols[-1] + 1], float)
    east, north = window.georef.pixel_to_enu(r, c)
    return MapExtent(max(e0, float(east.min())), max(n0, float(north.min())), min(e1, float(east.max())),
                     min(n1, float(north.max())), (e0, n0, e1, n1))


@dataclass(frozen=True)
class SideBounds:
    """The estimator's window side bounds ``[lo_m, hi_m]`` (ground metres) and what set them: the configured
    ``[config_lo_m, config_hi_m]``, the localizer's trained ``localizer_range_m`` (or ``None``) and the map's valid
    extent ``extent``."""

    lo_m: float
    hi_m: float
    config_lo_m: float
    config_hi_m: float
    localizer_range_m: tuple[float, float] | None
    extent: MapExtent

    @property
    def map_capped(self) -> bool:
        """Whether the map's valid extent narrowed the bounds below the configured and localizer ones."""
        lo, hi = _localizer_clamp(self.config_lo_m, self.config_hi_m, self.localizer_range_m)
        return self.lo_m < lo or self.hi_m < hi

    def describe(self) -> str:
        """One line: the effective bounds and where they come from."""
        rng = self.localizer_range_m
        text = (f"search window side {self.lo_m:.0f}-{self.hi_m:.0f} m (configured search_side_m "
                f"{self.config_lo_m:.0f}, max_search_side_m {self.config_hi_m:.0f}; localizer range "
                f"{'none' if rng is None else f'{rng[0]:.0f}-{rng[1]:.0f} m'}; map valid extent "
                f"{self.extent.describe()}")
        return text + (", which caps the windows)" if self.map_capped else ")")


def _localizer_clamp(lo_m: float, hi_m: float, rng: tuple[float, float] | None) -> tuple[float, float]:
    if rng is None:
        return lo_m, hi_m
    return min(rng[1], max(rng[0], lo_m)), min(rng[1], max(rng[0], hi_m))


def side_bounds(config_lo_m: float, config_hi_m: float, localizer_range_m: tuple[float, float] | None,
                extent: MapExtent) -> SideBounds:
    """The window side bounds: configured, clamped into the localizer's range, capped at the map's valid extent
    (but not below the localizer's range)."""
    rng = None if localizer_range_m is None else (float(localizer_range_m[0]), float(localizer_range_m[1]))
    lo, hi = _localizer_clamp(float(config_lo_m), float(config_hi_m), rng)
    cap = max(extent.longest_m, 0.0 if rng is None else rng[0])
    return SideBounds(min(lo, cap), min(hi, cap), float(config_lo_m), float(config_hi_m), rng, extent)


def fit_to_view(side_m: float, footprint_m: float, bounds: SideBounds) -> float:
    """``side_m`` raised to at least ``MIN_SIDE_PER_VIEW`` x the view's footprint (within the localizer's range)."""
    side = max(side_m, MIN_SIDE_PER_VIEW * footprint_m)
    rng = bounds.localizer_range_m
    return side if rng is None else min(side, max(side_m, rng[1]))


def centre_on_map(east_m: float, north_m: float, side_m: float, extent: MapExtent) -> tuple[float, float]:
    """A window centre (local ENU metres) for a window of ``side_m``: along each axis where the map's valid box is
    wider than the window, moved only as far as needed for the window to lie inside the raster's box; along an axis
    where it is not, the centre of the valid box."""
    half = side_m / 2.0
    r_e0, r_n0, r_e1, r_n1 = extent.raster_enu_m
    east_m = min(r_e1 - half, max(r_e0 + half, east_m)) if extent.width_m > side_m \
        else 0.5 * (extent.east0_m + extent.east1_m)
    north_m = min(r_n1 - half, max(r_n0 + half, north_m)) if extent.height_m > side_m \
        else 0.5 * (extent.north0_m + extent.north1_m)
    return east_m, north_m


def refusal(valid_fraction: float, east_m: float, north_m: float, side_m: float, footprint_m: float,
            extent: MapExtent, min_valid_fraction: float) -> str | None:
    """Why a window (centre in local ENU metres, ground side ``side_m``, ``valid_fraction`` of its pixels valid)
    is not searched, or ``None`` when it is: its valid area cannot hold a view of ``footprint_m``, or its part inside
    the map's valid box is less than ``min_valid_fraction`` valid."""
    valid_m2 = valid_fraction * side_m * side_m
    if valid_m2 < footprint_m * footprint_m:
        return f"only {valid_m2:.0f} m^2 of the window is on the map, less than the {footprint_m:.0f} m view"
    inside_m2 = extent.overlap_m2(east_m, north_m, side_m)
    if inside_m2 > 0 and valid_m2 < min_valid_fraction * inside_m2:
        return (f"only {100 * valid_m2 / inside_m2:.0f} % of the window's part on the map is valid "
                f"(min_valid_fraction {min_valid_fraction:g})")
    return None


def placement_area_m2(window: Window, footprint_m: float, grid_px: int = PLACEMENT_GRID_PX) -> float:
    """The ground area (m^2) of the view centres at which a square view of ``footprint_m`` lies wholly on valid
    pixels of ``window`` (where a match can be placed): ``(side - footprint)^2`` for a window wholly on the map, less
    where it is partly off the map or over a hole (the valid mask eroded by the view, on a ``grid_px`` grid)."""
    side_m = window.size_px * window.m_per_px
    reach_m = max(0.0, side_m - footprint_m)
    valid = window.valid
    if bool(valid.all()):
        return reach_m * reach_m
    n = max(8, min(int(grid_px), valid.shape[0]))
    coarse = cv2.resize(valid.astype(np.uint8), (n, n), interpolation=cv2.INTER_NEAREST)
    cell_m = side_m / n
    k = int(math.ceil(footprint_m / cell_m))
    if k >= n:
        return 0.0
    inner = cv2.erode(coarse, np.ones((k, k), np.uint8), anchor=(0, 0), borderType=cv2.BORDER_CONSTANT,
                      borderValue=0)[: n - k + 1, : n - k + 1]
    return float(inner.mean()) * reach_m * reach_m


def extent_coverage(extent: MapExtent, centres_enu_m: list[tuple[float, float]], side_m: float,
                    grid: int = 12) -> float:
    """The share of the map's valid box (``grid`` x ``grid`` sample points) inside at least one of the squares of
    ``side_m`` centred on ``centres_enu_m`` (local ENU metres)."""
    if not centres_enu_m or extent.width_m <= 0 or extent.height_m <= 0:
        return 0.0
    f = (np.arange(grid) + 0.5) / grid
    pe, pn = np.meshgrid(extent.east0_m + f * extent.width_m, extent.north0_m + f * extent.height_m)
    inside = np.zeros(pe.shape, bool)
    half = side_m / 2.0
    for e, n in centres_enu_m:
        inside |= (np.abs(pe - e) <= half) & (np.abs(pn - n) <= half)
    return float(inside.mean())


def start_position_problem(mosaic: Mosaic, extent: MapExtent, lat_deg: float, lon_deg: float) -> str | None:
    """Why a start position (WGS84 degrees) is off the map, or ``None``: outside the map's valid box, or on no map
    data (no valid pixel of a 10 m crop around it)."""
    where = f"start position lat={lat_deg:.7f} lon={lon_deg:.7f}"
    try:
        east, north = (float(v) for v in mosaic.frame.to_enu(lat_deg, lon_deg))
    except Exception as exc:  # pyproj cannot project a point this far from the map's local frame
        return f"{where} cannot be placed in the map's local frame ({exc})"
    off_m = extent.distance_m(east, north)
    if off_m > 0:
        return f"{where} is {off_m:.0f} m outside the map's valid extent ({extent.describe()})"
    try:
        on_map = bool(mosaic.crop(lat_deg, lon_deg, 10.0, 8, resampling="nearest").valid.any())
    except MapError:
        on_map = False
    return None if on_map else f"{where} is on no map data (inside the extent {extent.describe()}, over nodata)"


def footprint_problem(extent: MapExtent, ground_width_m: float) -> str | None:
    """Why a map is too small for a camera that sees ``ground_width_m`` across, or ``None``: the map's valid extent
    is narrower than that along one axis, so no view lies wholly on it."""
    if ground_width_m < extent.shortest_m:
        return None
    return (f"the map's valid extent ({extent.describe()}) is smaller than the camera's footprint "
            f"({ground_width_m:.0f} m across): no view fits on the map, expect few or no fixes")
