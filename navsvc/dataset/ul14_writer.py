"""Write a UL14-layout dataset (the authors' on-disk layout, read by :mod:`model.data.ul14`) from any
georeferenced orthophoto.

UAV images are either
- *rendered* from the map (``model.data`` rendering): a nadir view of a ``footprint_m`` square (60-140 m) around a
  position drawn uniformly over the map's valid area at least ``edge_margin_m`` (90 m) inside its edges, with the
  shift profile's geometric error (yaw, scale, tilt) and photometric shift; the UAV position is the ground point
  under the view's centre pixel; or
- *real photos* (``photos_dir`` + ``gps_csv`` in the Seneca ``flight.csv`` format: ``file``, ``center_lat``,
  ``center_lon``, ``image_up_azimuth_deg``, ``agl_m``), rotated north-up and cut to the inscribed square by
  :func:`navsvc.preprocess.to_north_up`; the position is (``center_lat``, ``center_lon``), the footprint the view's.

Satellite crops are cut with :meth:`maps.Mosaic.crop` (exact georeference, north-up, square in metres), parts off
the map or over no-data filled with the crop's mean colour (the authors' padding):
- test/val: 12 scales, side ``180 + (463 - 180) * i / 11`` m (UL14's 700 + 100 i half-resolution campus pixels
  cover ~180-463 m; ``scales_m`` chooses others, e.g. a range that fits a small map), each centre drawn uniformly
  within +-0.475 side of the UAV (per axis); with ``min_valid_frac`` > 0 a crop whose share of valid map pixels is
  below it is skipped (logged, counted per scale in the record; a sample left without crops is not written), so
  that no crop is mostly padding; the default 0 keeps every crop;
- train: one crop of ``TRAIN_SAT_SIDE_M`` centred exactly on the UAV.

JSON, all from the window's georeference (pixel corner convention: (0, 0) is the top-left corner of the top-left
pixel, the centre of pixel (r, c) is (r + 0.5, c + 0.5)):
- ``labels.json`` {"k.jpg": [row, col]}: the UAV position in crop k, exact floats, so that the reader's formula
  ``lon = tl_E + (br_E - tl_E) * col / W``, ``lat = tl_N - (tl_N - br_N) * row / H`` returns the UAV position;
- ``GPS_info.json`` "UAV": {"E", "N", "footprint_m"} (+ "photo", "agl_m" for real photos); "Satellite": per crop
  ``tl_E/tl_N`` = lon/lat of corner (0, 0), ``br_E/br_N`` = of corner (H, W), ``map_size`` = side in source-map
  pixels (ground resolution at the map centre), ``center_distribute_X/Y`` = the crop centre's offset from the UAV
  as the authors' generator defines it: (crop centre - UAV) / (map_size / 2), X along columns (east), Y along
  rows (south); so in [-0.95, 0.95].
The train split also gets a ``GPS_info.json`` (the real UL14 train has none; readers of that layout ignore it).
A record of the generation (inputs, sizes, scales, counts) is written to ``<out>/navsvc_ul14_<split>.json``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import math
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import cv2
import numpy as np
from pyproj import Transformer

from maps import Mosaic, WindowOutsideMapError
from model.data.augment import ShiftProfile, apply_shift, get_profile
from model.data.pairs import _Pyramid, _warp, square_corners
from model.data.raster import load_ground_raster

from ..camera import read_image
from ..errors import NavsvcError
from ..preprocess import to_north_up

log = logging.getLogger(__name__)

N_SCALES = 12
SCALE_RANGE_M = (180.0, 463.0)
OFFSET_FRAC = 0.475  # test crop centre within +-OFFSET_FRAC * side of the UAV, per axis
TRAIN_SAT_SIDE_M = 640.0  # 1280 px at 0.5 m/px: windows up to 463 m around the UAV can be cut from it
SPLIT_SIZES = {"test": (256, 768), "val": (256, 768), "train": (512, 1280)}
CSV_COLUMNS = ("file", "center_lat", "center_lon", "image_up_azimuth_deg", "agl_m")
RENDER_HEIGHT_DIR = "150"
MAX_RASTER_PX = 12_000  # cap on the side of the in-memory raster used to render UAV views
EDGE_MARGIN_M = 90.0  # rendered positions lie this far inside the valid map area (half the smallest scale)
BLUR_REF_PX = 96  # the shift profiles' blur sigmas are in pixels of a 96 px view


class DatasetError(NavsvcError):
    """A dataset cannot be written: bad arguments, unreadable inputs, a CSV without the needed columns."""


def ul14_scales_m(n: int = N_SCALES, lo: float = SCALE_RANGE_M[0], hi: float = SCALE_RANGE_M[1]) -> tuple[float, ...]:
    """The test scales in metres: side i = lo + (hi - lo) * i / (n - 1)."""
    return tuple(lo + (hi - lo) * i / (n - 1) for i in range(n)) if n > 1 else (lo,)


@dataclass(frozen=True)
class UL14WriteSummary:
    root: Path  # dataset root (holds <split>/)
    split_dir: Path
    written: int
    skipped: int
    crops_per_sample: int
    seconds: float
    bytes_written: int
    crops_skipped: int = 0  # crops under ``min_valid_frac`` (not written)


@dataclass(frozen=True)
class _UavItem:
    imgname: str
    height_dir: str
    image: np.ndarray  # RGB uint8, uav_px square
    lat_deg: float
    lon_deg: float
    footprint_m: float
    extra: dict


# -- inputs --------------------------------------------------------------------------------------------------------
def ground_m_per_px(map_path: Path, mosaic: Mosaic) -> float:
    """The map's ground sampling distance in true metres at its centre (EPSG:3857 pixels are 1/cos(lat) too
    small on the ground; the mosaic's ``m_per_px`` is in CRS units)."""
    import rasterio

    with rasterio.open(map_path) as ds:
        t, w, h = ds.transform, ds.width, ds.height
        to_wgs = Transformer.from_crs(ds.crs, "EPSG:4326", always_xy=True)
        cols, rows = np.array([w / 2, w / 2 + 1, w / 2]), np.array([h / 2, h / 2, h / 2 + 1])
        xs, ys = t * (cols, rows)
        lon, lat = to_wgs.transform(np.asarray(xs), np.asarray(ys), errcheck=True)
    e, n = mosaic.frame.to_enu(np.asarray(lat), np.asarray(lon))
    v1 = np.array([e[1] - e[0], n[1] - n[0]])
    v2 = np.array([e[2] - e[0], n[2] - n[0]])
    return float(math.sqrt(abs(v1[0] * v2[1] - v1[1] * v2[0])))


def read_gps_csv(path: str | Path) -> list[dict]:
    """Rows of a flight CSV (Seneca ``flight.csv`` format) with the columns the writer needs, as floats."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: GPS CSV does not exist")
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in CSV_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise DatasetError(f"{path}: missing column(s) {', '.join(missing)}")
        rows = list(reader)
    if not rows:
        raise DatasetError(f"{path}: no rows")
    out = []
    for i, row in enumerate(rows):
        item = {"file": row["file"], "row": i}
        for col in CSV_COLUMNS[1:]:
            try:
                v = float(row[col])
            except (TypeError, ValueError):
                raise DatasetError(f"{path}:{i + 2}: column {col!r} is not a number: {row[col]!r}") from None
            if not math.isfinite(v):
                raise DatasetError(f"{path}:{i + 2}: column {col!r} is not finite: {row[col]!r}")
            item[col] = v
        if not row["file"]:
            raise DatasetError(f"{path}:{i + 2}: empty 'file'")
        out.append(item)
    return out


def _camera_hfov(gps_csv: Path) -> float | None:
    path = gps_csv.parent / "camera.json"
    if not path.is_file():
        return None
    try:
        return float(json.loads(path.read_text(encoding="utf-8"))["hfov_deg"])
    except (ValueError, KeyError, TypeError) as exc:
        raise DatasetError(f"{path}: needs a numeric 'hfov_deg': {exc}") from None


def _subset(n_total: int, n: int | None) -> list[int]:
    if n is None or n >= n_total:
        return list(range(n_total))
    return sorted(set(np.linspace(0, n_total - 1, n).round().astype(int).tolist()))


# -- UAV images ----------------------------------------------------------------------------------------------------
def _rendered_uavs(map_path: Path, m_native: float, n: int, profile: ShiftProfile, uav_px: int,
                   footprint_m: tuple[float, float], rng: np.random.Generator, height_dir: str,
                   edge_margin_m: float) -> Iterator[_UavItem]:
    m = m_native
    raster = load_ground_raster(map_path, m)
    side = max(raster.shape)
    if side > MAX_RASTER_PX:
        raster = load_ground_raster(map_path, m * side / MAX_RASTER_PX)
    pyr = _Pyramid(raster)
    m = raster.m_per_px
    eligible = raster.valid
    k = int(round(edge_margin_m / m))
    if k > 0:  # at least 95 % of the (2 margin)^2 square around the position carries map data
        box = cv2.blur(raster.valid.astype(np.float32), (2 * k + 1, 2 * k + 1), borderType=cv2.BORDER_CONSTANT)
        eligible = raster.valid & (box >= 0.95)
    valid_idx = np.flatnonzero(eligible.ravel())
    if valid_idx.size == 0:
        raise DatasetError(f"{map_path}: no map position is {edge_margin_m:g} m inside the map's valid area "
                           "(map too small? lower the edge margin)")
    s = uav_px / BLUR_REF_PX
    photometric = dataclasses.replace(profile, blur_sigma=(profile.blur_sigma[0] * s, profile.blur_sigma[1] * s))
    n_out = uav_px - 1
    unit = np.float32([[0, 0], [n_out, 0], [n_out, n_out], [0, n_out]])
    h, w = raster.shape
    for k in range(n):
        for _ in range(200):
            row, col = divmod(int(valid_idx[rng.integers(valid_idx.size)]), w)
            centre = (row + rng.uniform(-0.5, 0.5), col + rng.uniform(-0.5, 0.5))
            foot = rng.uniform(*footprint_m)
            foot_px = foot / m
            corners = square_corners(centre, foot_px, uav_px, yaw_deg=rng.uniform(-profile.yaw_deg, profile.yaw_deg),
                                     scale=1.0 + rng.uniform(-profile.scale_frac, profile.scale_frac))
            corners = corners + rng.uniform(-1, 1, corners.shape) * math.tan(math.radians(profile.tilt_deg)) \
                * foot_px / 2
            image, ok = _warp(pyr, corners, uav_px, foot_px / uav_px)
            if ok.mean() < 0.98:
                continue
            # the ground point under the view's centre pixel is the UAV position (exact under the homography)
            hom = cv2.getPerspectiveTransform(unit, corners.astype(np.float32))
            cx, cy = cv2.perspectiveTransform(np.float32([[[n_out / 2.0, n_out / 2.0]]]), hom)[0, 0]
            ri, ci = int(round(float(cy))), int(round(float(cx)))
            if not (0 <= ri < h and 0 <= ci < w and raster.valid[ri, ci]):
                continue
            lat, lon = raster.window.pixel_to_latlon(float(cy) + 0.5, float(cx) + 0.5)  # index -> corner coords
            image = apply_shift(image, photometric, rng)
            yield _UavItem(f"{k + 1:04d}", height_dir, image, lat, lon, float(foot), {})
            break
        else:
            raise DatasetError(f"{map_path}: could not place a UAV view of {footprint_m[0]}-{footprint_m[1]} m "
                               "on valid map pixels in 200 tries (map too small or mostly no-data?)")


def _photo_uavs(photos_dir: Path, rows: Sequence[dict], hfov_deg: float, uav_px: int) -> Iterator[_UavItem]:
    for r in rows:
        image = read_image(photos_dir / r["file"])
        view = to_north_up(image, r["image_up_azimuth_deg"], r["agl_m"], hfov_deg, out_px=uav_px)
        height_dir = str(int(round(r["agl_m"] / 10.0)) * 10)
        yield _UavItem(f"{r['row'] + 1:04d}", height_dir, view.image, r["center_lat"], r["center_lon"],
                       float(view.footprint_m), {"photo": r["file"], "agl_m": r["agl_m"]})


# -- output --------------------------------------------------------------------------------------------------------
def _imwrite(path: Path, rgb: np.ndarray, quality: int) -> int:
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if path.suffix.lower() in (".jpg", ".jpeg") else []
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params):
        raise DatasetError(f"{path}: cannot write image")
    return path.stat().st_size


def _write_json(path: Path, data: dict) -> int:
    path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    return path.stat().st_size


def _on_map(mosaic: Mosaic, lat: float, lon: float, m: float) -> bool:
    try:
        win = mosaic.crop(lat, lon, 4 * m, 4)
    except WindowOutsideMapError:
        return False
    return bool(win.valid[1:3, 1:3].all())


def _crop(mosaic: Mosaic, lat: float, lon: float, side_m: float, sat_px: int, offset_frac: float,
          rng: np.random.Generator) -> tuple[np.ndarray, tuple[float, float], dict, tuple[float, float], float]:
    """One satellite crop of ``side_m`` whose centre is offset from the UAV by up to ``offset_frac`` of the side
    per axis: (image, label (row, col), GPS fields, offset (east, north) in metres, share of valid map pixels)."""
    e_u, n_u = mosaic.frame.to_enu(lat, lon)
    de, dn = (rng.uniform(-offset_frac, offset_frac, 2) * side_m) if offset_frac > 0 else (0.0, 0.0)
    c_lat, c_lon = mosaic.frame.to_latlon(float(e_u) + de, float(n_u) + dn)
    win = mosaic.crop(float(c_lat), float(c_lon), side_m, sat_px)
    image = win.image
    if not win.valid.all():
        image = image.copy()
        image[~win.valid] = np.round(image[win.valid].mean(axis=0)).astype(np.uint8)
    row, col = win.latlon_to_pixel(lat, lon)
    tl_lat, tl_lon = win.pixel_to_latlon(0.0, 0.0)
    br_lat, br_lon = win.pixel_to_latlon(float(sat_px), float(sat_px))
    return (image, (row, col), {"tl_E": tl_lon, "tl_N": tl_lat, "br_E": br_lon, "br_N": br_lat}, (de, dn),
            win.valid_fraction)


def _prepare_dir(split_dir: Path, overwrite: bool) -> None:
    if split_dir.exists() and any(split_dir.iterdir()):
        if not overwrite:
            raise DatasetError(f"{split_dir}: already holds files (use --overwrite to replace them)")
        stray = [p.name for p in split_dir.iterdir() if not (p.is_dir() and (p / "UAV").is_dir())]
        if stray:
            raise DatasetError(f"{split_dir}: will not overwrite a folder that is not a UL14 split "
                               f"(holds {', '.join(sorted(stray)[:3])})")
        shutil.rmtree(split_dir)
    split_dir.mkdir(parents=True, exist_ok=True)


def generate_ul14(map_path: str | Path, out_dir: str | Path, *, n_positions: int | None = 200,
                  profile: str = "hard", photos_dir: str | Path | None = None, gps_csv: str | Path | None = None,
                  hfov_deg: float | None = None, seed: int = 0, split: str = "test", uav_px: int | None = None,
                  sat_px: int | None = None, scales_m: Sequence[float] | None = None, place: str | None = None,
                  footprint_m: tuple[float, float] = (60.0, 140.0), edge_margin_m: float = EDGE_MARGIN_M,
                  min_valid_frac: float = 0.0, overwrite: bool = False, jpeg_quality: int = 95) -> UL14WriteSummary:
    """:func:`write_ul14` returning a summary (counts, time, bytes)."""
    t0 = time.monotonic()
    map_path, out_dir = Path(map_path), Path(out_dir)
    if split not in SPLIT_SIZES:
        raise DatasetError(f"unknown split {split!r}; known: {', '.join(SPLIT_SIZES)}")
    if (photos_dir is None) != (gps_csv is None):
        raise DatasetError("real-photo mode needs both a photo folder (--photos) and a GPS CSV (--gps)")
    uav_px = int(uav_px or SPLIT_SIZES[split][0])
    sat_px = int(sat_px or SPLIT_SIZES[split][1])
    if uav_px < 8 or sat_px < 8:
        raise DatasetError(f"image sizes must be at least 8 px, got uav {uav_px}, satellite {sat_px}")
    if n_positions is not None and n_positions < 1:
        raise DatasetError(f"number of positions must be >= 1, got {n_positions}")
    train = split == "train"
    if scales_m is None:
        scales_m = (TRAIN_SAT_SIDE_M,) if train else ul14_scales_m()
    scales_m = tuple(float(s) for s in scales_m)
    if not scales_m or not all(math.isfinite(s) and s > 0 for s in scales_m):
        raise DatasetError(f"satellite scales must be positive metres, got {scales_m!r}")
    if isinstance(min_valid_frac, bool) or not (isinstance(min_valid_frac, (int, float)) and 0 <= min_valid_frac <= 1):
        raise DatasetError(f"minimum valid fraction of a crop must be in [0, 1], got {min_valid_frac!r}")
    if not (math.isfinite(edge_margin_m) and edge_margin_m >= 0):
        raise DatasetError(f"edge margin must be >= 0 m, got {edge_margin_m!r}")
    if not (len(footprint_m) == 2 and 0 < footprint_m[0] <= footprint_m[1]):
        raise DatasetError(f"footprint range must be (lo, hi) metres with 0 < lo <= hi, got {footprint_m!r}")
    shift = get_profile(profile)
    place = place or map_path.stem
    place = "".join(ch for ch in place if ch.isalnum()) or "map"

    rows = hfov = None
    if photos_dir is not None:
        photos_dir, gps_csv = Path(photos_dir), Path(gps_csv)
        if not photos_dir.is_dir():
            raise DatasetError(f"{photos_dir}: photo folder does not exist")
        all_rows = read_gps_csv(gps_csv)
        hfov = hfov_deg if hfov_deg is not None else _camera_hfov(gps_csv)
        if hfov is None:
            raise DatasetError(f"{gps_csv}: camera field of view unknown: give --hfov-deg or a camera.json "
                               "beside the CSV")
        rows = [all_rows[i] for i in _subset(len(all_rows), n_positions)]

    rng = np.random.default_rng(seed)
    written = skipped = 0
    kept_per_scale, cut_per_scale = [0] * len(scales_m), [0] * len(scales_m)
    nbytes = 0
    with Mosaic(map_path) as mosaic:
        m_native = ground_m_per_px(map_path, mosaic)
        split_dir = out_dir / split
        _prepare_dir(split_dir, overwrite)
        if rows is not None:
            items = _photo_uavs(photos_dir, rows, float(hfov), uav_px)
        else:
            items = _rendered_uavs(map_path, m_native, int(n_positions or 200), shift, uav_px, footprint_m, rng,
                                   RENDER_HEIGHT_DIR, float(edge_margin_m))
        for item in items:
            if not _on_map(mosaic, item.lat_deg, item.lon_deg, m_native):
                log.warning("%s: position %s (%.7f, %.7f) is off the map; skipped", map_path.name,
                            item.extra.get("photo", item.imgname), item.lat_deg, item.lon_deg)
                skipped += 1
                continue
            crops = []
            for k, side in enumerate(scales_m):  # every offset is drawn, kept or not: the same stream either way
                *crop, valid_frac = _crop(mosaic, item.lat_deg, item.lon_deg, side, sat_px,
                                          0.0 if train else OFFSET_FRAC, rng)
                if valid_frac < min_valid_frac:
                    log.info("%s: crop %d (%.0f m) of %s is %.0f %% on the map (< %g %%); skipped", map_path.name,
                             k, side, item.extra.get("photo", item.imgname), 100 * valid_frac, 100 * min_valid_frac)
                    cut_per_scale[k] += 1
                    continue
                kept_per_scale[k] += 1
                crops.append((k, side, *crop))
            if not crops:
                log.warning("%s: no crop of %s is at least %g %% on the map; sample skipped", map_path.name,
                            item.extra.get("photo", item.imgname), 100 * min_valid_frac)
                skipped += 1
                continue
            folder = split_dir / (f"{place}_{written + 1:04d}" if train else
                                  f"{place}_{item.height_dir}_{item.imgname}")
            (folder / "UAV").mkdir(parents=True)
            (folder / "Satellite").mkdir()
            nbytes += _imwrite(folder / "UAV" / "0.JPG", item.image, jpeg_quality)
            labels, sats = {}, {}
            for k, side, image, rc, gps, (de, dn) in crops:
                name = "0.tif" if train else f"{k}.jpg"
                nbytes += _imwrite(folder / "Satellite" / name, image, jpeg_quality)
                labels[name] = [rc[0], rc[1]]
                sats[name] = {**gps, "center_distribute_X": de / (side / 2.0),
                              "center_distribute_Y": -dn / (side / 2.0), "map_size": side / m_native}
            uav = {"E": item.lon_deg, "N": item.lat_deg, "footprint_m": item.footprint_m, **item.extra}
            if not train:
                nbytes += _write_json(folder / "labels.json", labels)
            nbytes += _write_json(folder / "GPS_info.json", {"UAV": uav, "Satellite": sats})
            written += 1
        if written == 0:
            raise DatasetError(f"{map_path}: no UAV position lies on the map; nothing written")
        record = {
            "format": "UL14", "split": split, "map": str(map_path), "place": place,
            "mode": "photos" if rows is not None else "rendered",
            "photos": None if photos_dir is None else str(photos_dir), "gps_csv": None if gps_csv is None
            else str(gps_csv), "hfov_deg": hfov, "profile": None if rows is not None else profile,
            "footprint_m": None if rows is not None else list(footprint_m),
            "edge_margin_m": None if rows is not None else edge_margin_m, "seed": seed, "uav_px": uav_px,
            "sat_px": sat_px, "scales_m": list(scales_m), "offset_frac": 0.0 if train else OFFSET_FRAC,
            "map_m_per_px": m_native, "samples": written, "skipped": skipped,
            "seconds": round(time.monotonic() - t0, 2),
        }
        if min_valid_frac > 0:  # only then can crops be missing (the default record keeps its keys)
            record.update({"min_valid_frac": min_valid_frac, "crops_per_scale": kept_per_scale,
                           "crops_skipped_per_scale": cut_per_scale,
                           "note": f"crops with less than {100 * min_valid_frac:g} % of their area on valid map "
                                   "pixels were skipped (scales_m lists the sides; crops_per_scale counts the kept "
                                   "ones); samples left without a crop count as skipped"})
            log.warning("%s: crops kept per scale (>= %g %% on the map): %s", map_path.name, 100 * min_valid_frac,
                        ", ".join(f"{s:.0f} m {n}" for s, n in zip(scales_m, kept_per_scale)))
        nbytes += _write_json(out_dir / f"navsvc_ul14_{split}.json", record)
    return UL14WriteSummary(root=out_dir, split_dir=split_dir, written=written, skipped=skipped,
                            crops_per_sample=len(scales_m), seconds=time.monotonic() - t0, bytes_written=nbytes,
                            crops_skipped=sum(cut_per_scale))


def write_ul14(map_path: str | Path, out_dir: str | Path, *, n_positions: int | None = 200, profile: str = "hard",
               photos_dir: str | Path | None = None, gps_csv: str | Path | None = None,
               hfov_deg: float | None = None, seed: int = 0, split: str = "test", uav_px: int | None = None,
               sat_px: int | None = None, scales_m: Sequence[float] | None = None, place: str | None = None,
               **options) -> Path:
    """Write a UL14-layout ``split`` (``test``, ``val`` or ``train``) under ``out_dir`` and return ``out_dir``.

    Rendered mode (no ``photos_dir``): ``n_positions`` UAV positions on the map, views rendered with shift
    ``profile``. Photo mode: at most ``n_positions`` photos of ``gps_csv`` (evenly spaced in flight order; None =
    all), ``hfov_deg`` from the argument or ``camera.json`` beside the CSV. ``uav_px``/``sat_px`` default to the
    split's UL14 sizes (test 256/768, train 512/1280); ``scales_m`` to the 12 test scales (train: one 640 m crop).
    Folders: test ``<place>_<HeightDir>_<imgname>`` (HeightDir "150" for rendered views, the photo's height above
    ground rounded to 10 m for photos; imgname the 1-based position or CSV row, 4 digits), train
    ``<place>_<idx>``. ``place`` defaults to the map's file stem without underscores. Other keyword options:
    ``footprint_m`` (rendered footprint range, m), ``edge_margin_m`` (rendered positions lie at least this far
    inside the map's valid area, default 90 m = half the smallest scale, so no crop is mostly padding),
    ``min_valid_frac`` (skip crops with a smaller share of valid map pixels; default 0: keep all, padded),
    ``overwrite`` (replace an existing split folder), ``jpeg_quality``.
    """
    return generate_ul14(map_path, out_dir, n_positions=n_positions, profile=profile, photos_dir=photos_dir,
                         gps_csv=gps_csv, hfov_deg=hfov_deg, seed=seed, split=split, uav_px=uav_px, sat_px=sat_px,
                         scales_m=scales_m, place=place, **options).root
