"""Camera frames rendered from a map for the sequence tests: what a nadir camera with its image top facing
``yaw_deg`` (clockwise from north) sees around a WGS84 position, from :meth:`maps.Mosaic.crop`."""

from __future__ import annotations

from pathlib import Path

import cv2
from pyproj import Transformer

from maps import Mosaic

_UTM17_TO_WGS84 = Transformer.from_crs("EPSG:32617", "EPSG:4326", always_xy=True)


def utm17_to_latlon(east_m: float, north_m: float) -> tuple[float, float]:
    lon, lat = _UTM17_TO_WGS84.transform(east_m, north_m)
    return float(lat), float(lon)


def render_photo(mosaic: Mosaic, lat_deg: float, lon_deg: float, yaw_deg: float, width_m: float, path: Path,
                 width_px: int = 320, height_px: int = 240) -> Path:
    """A ``width_px`` x ``height_px`` JPEG covering ``width_m`` of ground across, centred on (lat, lon)."""
    window = mosaic.crop(lat_deg, lon_deg, width_m, width_px, rotation_deg=yaw_deg)
    top = (width_px - height_px) // 2
    image = window.image[top:top + height_px]
    if not cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95]):
        raise OSError(f"{path}: cannot write")
    return path
