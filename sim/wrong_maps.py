"""Wrong maps and look-alikes for a flight: GeoTIFFs that share the flight map's georeference but not its content,
or its content but not its georeference.

Each writer keeps the flight map's raster size, CRS and transform (rasterio), unless it says otherwise:

- :func:`write_other_on_grid`: another map's pixels (bands 1-3) resampled to the flight map's width and height
  (the whole other map, its aspect stretched), valid where both the other map and the flight map are valid: the
  right place's georeference, another place's content;
- :func:`write_shifted`: the flight map's pixels and mask with the transform moved ``east_m`` / ``north_m`` ground
  metres (measured in the map's local ENU frame at its centre, converted into the CRS with pyproj): the right
  content, georeferenced 50-200 m off;
- :func:`write_mirrored`: the flight map's pixels and mask flipped left-right, the same transform: the right place's
  layout of fields and roads, mirrored (a look-alike with the right texture statistics).

:func:`wrong_map_cases` writes every case for one flight map into a folder; :mod:`sim.wrong_map_suite` replays
them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rasterio
from affine import Affine
from pyproj import Transformer
from rasterio.enums import Resampling

from maps import Mosaic

from .errors import SimConfigError

#: the default map shifts (east_m, north_m): 50 m east, 100 m north, 200 m south-west
DEFAULT_SHIFTS_M = ((50.0, 0.0), (0.0, 100.0), (-141.4, -141.4))


@dataclass(frozen=True)
class WrongMapCase:
    """One wrong map for a flight: ``kind`` ``other`` / ``shifted`` / ``mirrored``, a short name and its GeoTIFF."""

    name: str
    kind: str
    path: Path


def _template(template: Path) -> tuple[dict, np.ndarray, np.ndarray]:
    with rasterio.open(template) as ds:
        profile = ds.profile.copy()
        data = ds.read((1, 2, 3)) if ds.count >= 3 else None
        mask = ds.dataset_mask()
    if data is None:
        raise SimConfigError(f"{template}: need an RGB map (3 bands)")
    profile.update(count=3, dtype="uint8", compress="deflate", photometric="rgb", nodata=None)
    return profile, data, mask


def _write(dst: Path, profile: dict, data: np.ndarray, mask: np.ndarray) -> Path:
    dst.parent.mkdir(parents=True, exist_ok=True)
    with rasterio.open(dst, "w", **profile) as out:
        out.write(np.ascontiguousarray(data))
        if (mask == 0).any():
            out.write_mask(np.ascontiguousarray(mask))
    return dst


def write_other_on_grid(other: Path, template: Path, dst: Path) -> Path:
    """``other``'s pixels resampled (average) to ``template``'s width and height, written with ``template``'s CRS
    and transform; valid where both maps are valid."""
    profile, _, mask = _template(template)
    h, w = mask.shape
    with rasterio.open(other) as ds:
        if ds.count < 3:
            raise SimConfigError(f"{other}: need an RGB map (3 bands), got {ds.count}")
        data = ds.read((1, 2, 3), out_shape=(3, h, w), resampling=Resampling.average)
        other_mask = ds.read_masks(1, out_shape=(h, w), resampling=Resampling.nearest)
    valid = np.where((mask > 0) & (other_mask > 0), 255, 0).astype(np.uint8)
    return _write(dst, profile, data.astype(np.uint8), valid)


def shifted_transform(template: Path, east_m: float, north_m: float) -> Affine:
    """``template``'s transform moved ``east_m`` / ``north_m`` ground metres (local ENU at the map's centre)."""
    with Mosaic(template) as mosaic:
        lat0, lon0 = mosaic.center_latlon_deg
        e0, n0 = (float(v) for v in mosaic.frame.to_enu(lat0, lon0))
        lat1, lon1 = (float(v) for v in mosaic.frame.to_latlon(e0 + east_m, n0 + north_m))
    with rasterio.open(template) as ds:
        crs, transform = ds.crs, ds.transform
    to_crs = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    x0, y0 = to_crs.transform(lon0, lat0)
    x1, y1 = to_crs.transform(lon1, lat1)
    return Affine.translation(x1 - x0, y1 - y0) * transform


def write_shifted(template: Path, dst: Path, east_m: float, north_m: float) -> Path:
    """``template``'s pixels and mask with its transform moved ``east_m`` / ``north_m`` ground metres."""
    if not (math.isfinite(east_m) and math.isfinite(north_m)):
        raise SimConfigError(f"map shift must be finite metres, got {east_m!r}, {north_m!r}")
    profile, data, mask = _template(template)
    profile.update(transform=shifted_transform(template, east_m, north_m))
    return _write(dst, profile, data, mask)


def write_mirrored(template: Path, dst: Path) -> Path:
    """``template``'s pixels and mask flipped left-right, with its own transform."""
    profile, data, mask = _template(template)
    return _write(dst, profile, data[:, :, ::-1], mask[:, ::-1])


def wrong_map_cases(flight_map: Path, others: list[Path], folder: Path,
                    shifts_m: tuple[tuple[float, float], ...] = DEFAULT_SHIFTS_M,
                    mirrored: bool = True) -> list[WrongMapCase]:
    """Every wrong map of ``flight_map`` written into ``folder``: each of ``others`` (skipping the flight map itself)
    on its grid, each shift, and the mirror."""
    folder.mkdir(parents=True, exist_ok=True)
    cases = []
    own = Path(flight_map).resolve()
    for other in others:
        if Path(other).resolve() == own:
            continue
        name = f"other:{Path(other).parent.name}/{Path(other).stem}" if Path(other).stem.startswith("ortho") \
            else f"other:{Path(other).stem}"
        dst = folder / f"{name.replace(':', '_').replace('/', '_')}.tif"
        cases.append(WrongMapCase(name, "other", write_other_on_grid(Path(other), flight_map, dst)))
    for east, north in shifts_m:
        name = f"shifted:{east:+.0f}E{north:+.0f}N"
        dst = folder / f"shifted_{east:+.0f}E{north:+.0f}N.tif"
        cases.append(WrongMapCase(name, "shifted", write_shifted(flight_map, dst, east, north)))
    if mirrored:
        cases.append(WrongMapCase("mirrored", "mirrored", write_mirrored(flight_map, folder / "mirrored.tif")))
    return cases
