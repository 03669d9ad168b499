"""How a synthetic flight's camera sees the ground differently from the map: the day of the flight and the camera.

Two changes, the ones the training pairs simulate (:mod:`model.data.augment`, :mod:`model.data.timegap`), so a
synthetic frame is never the map's own pixels:

- **the time of capture** (``time_gap``, a profile with ``time_*`` fields, default ``hard_time``): the ground on the
  flight's day — another season, the sun elsewhere, changed patches, haze, another map's colours. It is drawn *once
  per flight* and applied to the ground under the flight, not per frame: a season or a new building does not
  change between two frames, and the smooth fields keep their ground size. :func:`flight_ground` writes that ground
  as a GeoTIFF (the map's CRS and pixels, cropped to ``bounds`` of the flight) which the frames are rendered from,
  while the daemon keeps localizing on the unchanged map (the older record of the ground). The colour transfer
  takes its target from the map's own statistics, jittered (as a single-map ``TimeGapPool``).
- **the camera** (``camera``, default ``hard``): exposure, white balance, gamma, saturation, haze, blur, noise and a
  JPEG round trip, drawn for every frame: :func:`model.data.augment.apply_shift`'s draws and operations, computed by
  :func:`sim.camera_shift.camera_shift` (tables and one colour matrix instead of per-pixel float passes, OpenCV's
  noise generator; about 5 times faster, the same change statistically).

Both draw from ``seed``; the same seed gives the same flight.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rasterio
from rasterio.windows import Window as RioWindow

from model.data.augment import PROFILES
from model.data.timegap import TimeGapPool

from .camera_shift import camera_shift
from .errors import SimConfigError

log = logging.getLogger(__name__)

MAX_GROUND_PX = 4096  # side of the largest ground raster the time gap is applied to (memory: ~12 float copies)


@dataclass(frozen=True)
class Appearance:
    """``camera``: profile of the per-frame camera shift (``None``: none); ``time_gap``: profile whose ``time_*``
    fields change the flight's ground (``None``: the map's pixels); ``seed`` for both."""

    camera: str | None = "hard"
    time_gap: str | None = "hard_time"
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("camera", "time_gap"):
            value = getattr(self, name)
            if value is not None and value not in PROFILES:
                raise SimConfigError(f"appearance {name} profile must be one of {', '.join(PROFILES)}, got {value!r}")
        if self.time_gap is not None and not PROFILES[self.time_gap].has_time_gap:
            raise SimConfigError(f"appearance time_gap profile {self.time_gap!r} has no time_* changes; use one that "
                                 f"has ({', '.join(k for k, p in PROFILES.items() if p.has_time_gap)})")

    @property
    def label(self) -> str:
        return f"camera {self.camera or 'none'}, time gap {self.time_gap or 'none'}"

    def shift_frame(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The camera shift of one RGB uint8 frame (``image`` unchanged when ``camera`` is None)."""
        return image if self.camera is None else camera_shift(image, PROFILES[self.camera], rng)


def flight_ground(map_path: str | Path, bounds_latlon: tuple[float, float, float, float], appearance: Appearance,
                  out_path: str | Path, margin_m: float = 0.0) -> Path:
    """Write the flight day's ground under the WGS84 box ``bounds_latlon`` (south, west, north, east; grown by
    ``margin_m``) to ``out_path``: the map's pixels there with ``appearance.time_gap`` applied, in the map's CRS and
    resolution, no-data kept as no-data (the mask). Returns ``out_path``."""
    if appearance.time_gap is None:
        raise SimConfigError("flight_ground needs an appearance with a time_gap profile")
    out_path = Path(out_path)
    with rasterio.open(map_path) as src:
        window = _pixel_window(src, bounds_latlon, margin_m)
        if window.width * window.height > MAX_GROUND_PX ** 2:
            raise SimConfigError(f"{map_path}: the flight's ground is {int(window.width)} x {int(window.height)} px, "
                                 f"more than {MAX_GROUND_PX}^2; fly a smaller box")
        rgb = np.moveaxis(src.read((1, 2, 3), window=window), 0, -1)
        valid = src.dataset_mask(window=window) > 0
        profile = src.profile.copy()
        transform = src.window_transform(window)
    if not valid.any():
        raise SimConfigError(f"{map_path}: no map data under the flight box {bounds_latlon}")
    rng = np.random.default_rng(appearance.seed)
    pool = TimeGapPool([rgb], [valid])
    changed = pool.apply(np.ascontiguousarray(rgb), 0, PROFILES[appearance.time_gap], rng)
    changed = np.where(valid[..., None], changed, 0).astype(np.uint8)
    profile.update(driver="GTiff", width=rgb.shape[1], height=rgb.shape[0], count=3, dtype="uint8",
                   transform=transform, nodata=None, compress="deflate", tiled=False)
    for key in ("blockxsize", "blockysize", "photometric", "interleave"):
        profile.pop(key, None)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with rasterio.Env(GDAL_TIFF_INTERNAL_MASK=True), rasterio.open(out_path, "w", **profile) as dst:
        dst.write(np.moveaxis(changed, -1, 0))
        dst.write_mask(valid.astype(np.uint8) * 255)
    log.info("flight ground (%s): %d x %d px -> %s", appearance.time_gap, rgb.shape[1], rgb.shape[0], out_path)
    return out_path


def _pixel_window(src, bounds_latlon: tuple[float, float, float, float], margin_m: float) -> RioWindow:
    """The map pixels covering the WGS84 box grown by ``margin_m``, clipped to the raster."""
    from pyproj import Transformer

    south, west, north, east = bounds_latlon
    pad_lat = margin_m / 111_320.0
    pad_lon = margin_m / (111_320.0 * max(math.cos(math.radians((south + north) / 2)), 1e-6))
    lats = np.array([south - pad_lat, south - pad_lat, north + pad_lat, north + pad_lat])
    lons = np.array([west - pad_lon, east + pad_lon, west - pad_lon, east + pad_lon])
    xs, ys = Transformer.from_crs("EPSG:4326", src.crs, always_xy=True).transform(lons, lats)
    cols, rows = ~src.transform * (np.asarray(xs), np.asarray(ys))
    c0, c1 = max(0, int(math.floor(np.min(cols)))), min(src.width, int(math.ceil(np.max(cols))))
    r0, r1 = max(0, int(math.floor(np.min(rows)))), min(src.height, int(math.ceil(np.max(rows))))
    if c1 <= c0 or r1 <= r0:
        raise SimConfigError(f"flight box {bounds_latlon} lies off the map")
    return RioWindow(c0, r0, c1 - c0, r1 - r0)
