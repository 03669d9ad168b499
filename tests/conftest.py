"""Shared fixtures: small GeoTIFFs written in the test, and the embedded Seneca data."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin

REPO = Path(__file__).resolve().parents[1]
SENECA = REPO / "data" / "seneca"

# the osfpi localizer's ``auto`` probe (model/path_select.py) is off unless a test turns it on (its own tests do):
# every tiny weights file would otherwise be timed for seconds; and its cache lives in a folder of this session's,
# never the user's ~/.cache/navsvc (subprocesses inherit both)
os.environ.setdefault("NAVSVC_PROBE_S", "0")
os.environ.setdefault("NAVSVC_CACHE_DIR", tempfile.mkdtemp(prefix="navsvc-test-cache-"))

# a UTM zone 17N origin near the Seneca field
UTM17_EPSG = 32617
ORIGIN_E, ORIGIN_N = 306_000.0, 4_545_500.0


def write_geotiff(path: Path, image: np.ndarray, west: float, north: float, res_m: float, epsg: int,
                  mask: np.ndarray | None = None) -> Path:
    """Write an RGB uint8 H x W x 3 image as a north-up GeoTIFF with an optional validity mask."""
    h, w = image.shape[:2]
    with rasterio.open(path, "w", driver="GTiff", width=w, height=h, count=3, dtype="uint8",
                       crs=f"EPSG:{epsg}", transform=from_origin(west, north, res_m, res_m)) as ds:
        ds.write(np.moveaxis(image, -1, 0))
        if mask is not None:
            ds.write_mask((mask > 0).astype(np.uint8) * 255)
    return path


def texture(h: int, w: int, seed: int = 0) -> np.ndarray:
    """A smooth random RGB texture with structure at several scales (so correlation has a unique peak)."""
    import cv2

    rng = np.random.default_rng(seed)
    out = np.zeros((h, w, 3), np.float32)
    for sigma in (2.0, 6.0, 15.0):
        noise = rng.normal(size=(h, w, 3)).astype(np.float32)
        out += cv2.GaussianBlur(noise, (0, 0), sigma) * sigma
    out = (out - out.min()) / (out.max() - out.min()) * 255
    return out.astype(np.uint8)


@pytest.fixture
def textured_map(tmp_path: Path) -> Path:
    """400 x 400 px at 0.5 m/px (200 m x 200 m) in UTM 17N."""
    return write_geotiff(tmp_path / "map.tif", texture(400, 400), ORIGIN_E, ORIGIN_N, 0.5, UTM17_EPSG)


def copy_seneca_subset(folder: Path, n_frames: int, corrupt_index: int | None = None, start: int = 0) -> Path:
    """``n_frames`` of the embedded Seneca flight from frame ``start`` on (default: the first) as a sequence folder
    (flight.csv, photos/, camera.json); the photo at ``corrupt_index`` (of the subset) is replaced by a truncated
    JPEG."""
    import csv
    import shutil

    (folder / "photos").mkdir(parents=True)
    with open(SENECA / "flight.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)[start:start + n_frames]
        header = reader.fieldnames
    with open(folder / "flight.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=header)
        w.writeheader()
        w.writerows(rows)
    for i, row in enumerate(rows):
        dst = folder / "photos" / row["file"]
        if i == corrupt_index:
            dst.write_bytes(b"\xff\xd8\xff\xe0 this is not a complete JPEG")
        else:
            shutil.copy(SENECA / "photos" / row["file"], dst)
    shutil.copy(SENECA / "camera.json", folder / "camera.json")
    return folder
