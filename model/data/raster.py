"""A whole mosaic held in memory as a north-up metric raster, for rendering training and test pairs quickly.

The raster is the mosaic resampled into its local ENU frame (see ``maps.georef.LocalFrame``) at ``m_per_px``:
array pixel (row, col) index i has its centre at east = west_m + (col + 0.5) * m_per_px,
north = north_m - (row + 0.5) * m_per_px. Off-map and no-data pixels are False in ``valid``.

A raster read from a GeoTIFF keeps its georeference (``window``); one can be saved as a compressed ``.npz``
(``save_ground_raster``: name, m_per_px, valid and the image, raw or JPEG-encoded) and read back without
``maps``/rasterio (``load_ground_raster`` on a ``.npz`` path), with ``window = None``. Only the GeoTIFF path
imports ``maps``, so training from ``.npz`` rasters needs neither rasterio nor pyproj.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from model.errors import DataError

if TYPE_CHECKING:
    from maps import Window

NPZ_SUFFIX = ".npz"


@dataclass(frozen=True, eq=False)
class GroundRaster:
    name: str
    image: np.ndarray  # H x W x 3 uint8 RGB
    valid: np.ndarray  # H x W bool
    m_per_px: float  # ground sample distance of one array pixel
    window: Window | None = None  # georeference of the whole raster (pixel <-> WGS84); None for .npz rasters

    def __post_init__(self) -> None:
        img, ok = self.image, self.valid
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise DataError(f"raster {self.name!r}: image must be H x W x 3 uint8, got {img.shape} {img.dtype}")
        if ok.shape != img.shape[:2] or ok.dtype != np.bool_:
            raise DataError(f"raster {self.name!r}: valid must be {img.shape[:2]} bool, got {ok.shape} {ok.dtype}")
        if not (math.isfinite(self.m_per_px) and self.m_per_px > 0):
            raise DataError(f"raster {self.name!r}: m_per_px must be positive, got {self.m_per_px!r}")

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.image.shape[0]), int(self.image.shape[1])

    def mean_colour(self) -> np.ndarray:
        """Mean RGB (float64, shape (3,)) over the valid pixels; mid-grey when there is none."""
        if not self.valid.any():
            return np.full(3, 127.0)
        mask = np.ascontiguousarray(self.valid).view(np.uint8)
        return np.array(cv2.mean(np.ascontiguousarray(self.image), mask=mask)[:3])


def load_ground_raster(path: str | Path, m_per_px: float) -> GroundRaster:
    """Read the whole map at path, resampled to ``m_per_px`` (a square covering its extent for a GeoTIFF; a
    ``.npz`` written by :func:`save_ground_raster` is resampled from its stored resolution)."""
    if not m_per_px > 0:
        raise DataError(f"m_per_px must be positive, got {m_per_px!r}")
    path = Path(path)
    if path.suffix.lower() == NPZ_SUFFIX:
        return resample_raster(read_npz_raster(path), m_per_px)
    from maps import Mosaic  # GeoTIFFs only: keeps rasterio/pyproj out of the .npz path

    with Mosaic(path) as mosaic:
        e0, n0, e1, n1 = mosaic.bounds_enu_m
        side_m = max(e1 - e0, n1 - n0)
        px = int(math.ceil(side_m / m_per_px))
        lat, lon = mosaic.frame.to_latlon((e0 + e1) / 2, (n0 + n1) / 2)
        win = mosaic.crop(float(lat), float(lon), px * m_per_px, px)
    return GroundRaster(name=path.stem, image=win.image, valid=win.valid, m_per_px=win.m_per_px, window=win)


def resample_raster(raster: GroundRaster, m_per_px: float, rel_tol: float = 1e-3) -> GroundRaster:
    """``raster`` at ``m_per_px`` (area-averaged when coarser, bilinear when finer; the mask by nearest); the same
    object when the resolution already matches within ``rel_tol``. The result has no ``window``."""
    if not m_per_px > 0:
        raise DataError(f"m_per_px must be positive, got {m_per_px!r}")
    scale = raster.m_per_px / m_per_px
    if abs(scale - 1.0) <= rel_tol:
        return raster
    h, w = raster.shape
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    image = cv2.resize(raster.image, size, interpolation=interp)
    valid = cv2.resize(raster.valid.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
    return GroundRaster(name=raster.name, image=image, valid=valid, m_per_px=raster.m_per_px * w / size[0])


def save_ground_raster(raster: GroundRaster, path: str | Path, jpeg_quality: int | None = 92) -> Path:
    """Write ``raster`` as a compressed ``.npz``: ``name``, ``m_per_px``, ``valid`` and the image, JPEG-encoded at
    ``jpeg_quality`` (``image_jpeg``, about 7x smaller than deflate on photos) or raw (``image``) when None.
    Invalid pixels are stored as the mean colour (smaller, and no JPEG ringing from black into the map)."""
    path = Path(path)
    if path.suffix.lower() != NPZ_SUFFIX:
        raise DataError(f"a ground raster file must end in {NPZ_SUFFIX}, got {path}")
    arrays: dict[str, np.ndarray] = {"name": np.array(raster.name), "m_per_px": np.array(float(raster.m_per_px)),
                                     "valid": raster.valid}
    if jpeg_quality is None:
        arrays["image"] = raster.image
    else:
        if not 1 <= jpeg_quality <= 100:
            raise DataError(f"jpeg_quality must be in 1..100, got {jpeg_quality!r}")
        image = raster.image.copy()
        image[~raster.valid] = raster.mean_colour().astype(np.uint8)
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:
            raise DataError(f"raster {raster.name!r}: JPEG encoding of a {raster.image.shape} image failed")
        arrays["image_jpeg"] = buf.ravel()
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)
    return path


def read_npz_raster(path: str | Path) -> GroundRaster:
    """A raster written by :func:`save_ground_raster`, at its stored resolution."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            fields = {k: data[k] for k in data.files}
    except (OSError, ValueError) as exc:
        raise DataError(f"cannot read ground raster {path}: {exc}") from None
    missing = {"name", "m_per_px", "valid"} - set(fields)
    if missing or not {"image", "image_jpeg"} & set(fields):
        raise DataError(f"{path} is not a ground raster (has {sorted(fields)})")
    if "image" in fields:
        image = fields["image"]
    else:
        bgr = cv2.imdecode(fields["image_jpeg"], cv2.IMREAD_COLOR)
        if bgr is None:
            raise DataError(f"{path}: the JPEG image does not decode")
        image = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    return GroundRaster(name=str(fields["name"]), image=image, valid=fields["valid"].astype(bool),
                        m_per_px=float(fields["m_per_px"]))
