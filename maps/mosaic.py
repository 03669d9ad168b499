"""Open a georeferenced raster (or several as one mosaic) and cut exact, metric, square windows out of it.

Frames. The mosaic has a :class:`LocalFrame` (transverse Mercator tangent at the mosaic centre, ENU metres). A
window is a square of ``side_m`` metres in that frame, centred on the requested WGS84 point and rotated so that
true north (not grid north) is exactly up at its centre, or the requested heading with ``rotation_deg``. Its
:class:`GeoTransform` (window pixel (row, col) <-> local ENU <-> WGS84) is exact by construction.

How a crop is read (no GDAL warper; no whole-mosaic read, except of a small map held in memory once):
1. The window pixel -> source pixel mapping (window affine -> local TM -> source CRS via one pyproj Transformer,
   built once -> inverse source geotransform) is evaluated exactly on a 5 x 5 grid and fitted by an affine. Where
   the fit is off by more than 0.02 output pixels (very large windows in strongly curved projections) the window is
   split into quadrants, each with its own affine, recursively.
2. A source resolution level is chosen: the overview nearest the output resolution in log scale, then, when the
   output is still >= 1.5x coarser, GDAL's box-averaged (``average``) decimation by an integer factor on top of
   it, so the final bilinear step resamples by a factor between 1/sqrt(2) and sqrt(2) (little aliasing or blur). Overviews are read through their own dataset
   handles (exact geotransform per level), opened once and kept.
3. One rasterio windowed read of the bounding box (RGB + GDAL's mask band) at that level. A small map (decoded
   RGB + mask at full resolution at most ``in_memory_mb``) is instead read whole, once per (level, decimation), on
   first use, and the bounding box is sliced out of that array: the decimation blocks are aligned to the same
   global grid either way, so the pixels are identical (tested) — but a crop no longer decodes JPEG tiles and
   box-averages them on every frame.
4. :func:`maps.resample.warp_affine` (bilinear or nearest, OpenCV) resamples it onto the window grid.

Edge policy: a window partly off the mosaic (or over no-data) is returned filled with zeros plus a validity mask
and ``valid_fraction``; a window with no valid pixel at all raises :class:`WindowOutsideMapError`.

Caches: the last ``cache_size`` windows (keyed by the exact request) are kept; a repeat returns copies of them.

Thread safety: one dataset handle per resolution level, all guarded by one lock that is held only while GDAL
opens or reads; the resampling runs outside it, so concurrent crops overlap their CPU work. The cache has its own
lock. A :class:`Mosaic` may be shared between threads; :meth:`close` must not race with crops.
"""

from __future__ import annotations

import logging
import math
import numbers
import os
import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from affine import Affine
from pyproj import Transformer
from rasterio.enums import MaskFlags, Resampling
from rasterio.errors import RasterioError
from rasterio.windows import Window as RioWindow

from .errors import MapOpenError, MapReadError, WindowError, WindowOutsideMapError
from .georef import WGS84, GeoTransform, LocalFrame, window_affine
from .resample import KERNELS, warp_affine
from .source import PathLike, describe_inputs, mosaic_vrt_xml, open_checked, rgb_indexes
from .window import Window

log = logging.getLogger(__name__)

FIT_TOL_PX = 0.02  # largest allowed affine-fit error, output pixels
_MIN_BLOCK_PX = 16


@dataclass(frozen=True)
class _Block:
    """A rectangle of output pixels [r0, r1) x [c0, c1) with its affine: output (col, row) -> full-res source px."""

    r0: int
    r1: int
    c0: int
    c1: int
    to_src: Affine


class _Level:
    """One resolution level: its dataset handle (opened on first use) and decimation factor vs full resolution."""

    def __init__(self, factor: float, opener, ds=None):
        self.factor = factor
        self._opener = opener
        self.ds = ds

    def handle(self):
        if self.ds is None:
            self.ds = self._opener()
        return self.ds


class Mosaic:
    """A read-only georeferenced raster, or several files mosaicked by a GDAL VRT.

    ``source``: one path, or a sequence of paths (same CRS; later files cover earlier ones). Use as a context
    manager or call :meth:`close`. ``cache_size``: windows kept for repeated requests (0 disables).
    ``in_memory_mb``: a map whose full-resolution RGB + mask decode to at most this many MB is held in memory, read
    whole on the first crop that needs each (resolution level, decimation factor) — that crop waits for the whole
    decode, and so do concurrent crops, which need the same lock — and kept: each array is 1/k^2 of its level, so
    all of them together stay below ~1.65x ``in_memory_mb`` (0 disables: every crop reads its bounding box from the
    file).
    """

    def __init__(self, source: PathLike | Sequence[PathLike], *, cache_size: int = 16, in_memory_mb: float = 64.0):
        paths = [Path(source)] if isinstance(source, (str, os.PathLike)) else [Path(p) for p in source]
        if not paths:
            raise MapOpenError("no map files given")
        self.paths = tuple(paths)
        self.path = paths[0]
        for p in paths:
            if not p.exists():
                raise MapOpenError(f"{p}: map file does not exist")
        if len(paths) == 1:
            self._open_arg, self.label = str(paths[0]), str(paths[0])
        else:
            crs, placed = describe_inputs(paths)
            self._open_arg = mosaic_vrt_xml(crs, placed)
            self.label = f"mosaic of {len(paths)} files ({paths[0].name}, ...)"
        self._ds = open_checked(self._open_arg, self.label)
        self._lock = threading.Lock()
        self._cache_lock = threading.Lock()
        self._cache: OrderedDict[tuple, tuple[np.ndarray, np.ndarray, GeoTransform]] = OrderedDict()
        self.cache_size = int(cache_size)
        if (isinstance(in_memory_mb, bool) or not isinstance(in_memory_mb, numbers.Real)
                or not math.isfinite(in_memory_mb) or in_memory_mb < 0):
            raise MapOpenError(f"in_memory_mb must be a number of MB >= 0, got {in_memory_mb!r}")
        self._in_memory = self._ds.width * self._ds.height * 4 <= in_memory_mb * 1e6
        self._whole: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}  # (level, k) -> (rgb, mask)
        self._bands = rgb_indexes(self._ds)
        self._all_valid = (self._ds.nodata is None and all(
            flags == [MaskFlags.all_valid] for flags in self._ds.mask_flag_enums))
        if self._all_valid:
            try:
                black = unmasked_black_fraction(self._ds, self._bands)
            except RasterioError as exc:
                self._ds.close()
                raise MapReadError(f"{self.label}: cannot read the map's pixels: {exc}".splitlines()[0][:500]) from exc
            if black >= BLACK_WARN_FRACTION:
                log.warning("%s: no nodata value and no mask, but %.0f %% of the map is pure black (0 in every "
                            "band): the corners a reprojection leaves? They count as valid map and are searched; "
                            "mark them: gdal_edit.py -a_nodata 0, or warp with gdalwarp -dstalpha",
                            self.label, 100.0 * black)
        self._levels = [_Level(1.0, None, self._ds)] + [
            _Level(self._ds.width / math.ceil(self._ds.width / f), self._overview_opener(i))
            for i, f in enumerate(self._ds.overviews(1))]
        ds = self._ds
        to_wgs84 = Transformer.from_crs(ds.crs, WGS84, always_xy=True)
        cx, cy = ds.transform * (ds.width / 2, ds.height / 2)
        lon0, lat0 = to_wgs84.transform(cx, cy, errcheck=True)
        self.frame = LocalFrame(float(lat0), float(lon0))
        self._local_to_src = Transformer.from_crs(self.frame.crs, ds.crs, always_xy=True)
        self._src_to_local = Transformer.from_crs(ds.crs, self.frame.crs, always_xy=True)
        self._px_from_crs = ~ds.transform
        # the extent in the local frame from densified edges (edges of a 3857/4326 map are curves in it)
        t = np.linspace(0.0, 1.0, 33)
        cols = np.concatenate([t, np.ones_like(t), t[::-1], np.zeros_like(t)]) * ds.width
        rows = np.concatenate([np.zeros_like(t), t, np.ones_like(t), t[::-1]]) * ds.height
        xs, ys = ds.transform * (cols, rows)
        east, north = self._src_to_local.transform(np.asarray(xs), np.asarray(ys), errcheck=True)
        self.bounds_enu_m = (float(east.min()), float(north.min()), float(east.max()), float(north.max()))
        res_x, res_y = ds.res
        if ds.crs.is_geographic:
            res_m = res_y * 111_320.0
        else:
            res_m = math.sqrt(abs(res_x * res_y)) * ds.crs.linear_units_factor[1]
        self.m_per_px = float(res_m)  # CRS-unit resolution (legacy); info().ground_m_per_px is true metres

    def _overview_opener(self, index: int):
        return lambda: open_checked(self._open_arg, f"{self.label} (overview {index})", overview_level=index)

    # -- context manager -------------------------------------------------------------------------------------------
    def __enter__(self) -> "Mosaic":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def close(self) -> None:
        with self._lock:
            for lvl in self._levels:
                if lvl.ds is not None:
                    lvl.ds.close()
            self._whole.clear()
        with self._cache_lock:
            self._cache.clear()

    # -- queries ---------------------------------------------------------------------------------------------------
    @property
    def crs_wkt(self) -> str:
        return self._ds.crs.to_wkt()

    @property
    def center_latlon_deg(self) -> tuple[float, float]:
        return self.frame.origin_lat_deg, self.frame.origin_lon_deg

    @property
    def overview_factors(self) -> tuple[float, ...]:
        """Decimation factor of each overview level versus full resolution (e.g. (2, 4, 8))."""
        return tuple(lvl.factor for lvl in self._levels[1:])

    def info(self, footprint: bool = True):
        """A :class:`maps.info.MapInfo` summary (CRS, extents, resolution, overviews, nodata, valid footprint)."""
        from .info import map_info

        with self._lock:
            return map_info(self, self._ds, footprint=footprint)

    def north_azimuth_deg(self, lat_deg: float, lon_deg: float) -> float:
        """Direction of true north at (lat, lon), degrees clockwise from the local frame's grid north."""
        e0, n0 = self.frame.to_enu(lat_deg, lon_deg)
        step = 1e-4 if lat_deg < 89.0 else -1e-4
        e1, n1 = self.frame.to_enu(lat_deg + step, lon_deg)
        az = math.degrees(math.atan2(float(e1) - float(e0), float(n1) - float(n0)))
        return az if step > 0 else az + 180.0

    # -- crops -----------------------------------------------------------------------------------------------------
    def crop(self, center_lat: float, center_lon: float, side_m: float, out_px: int,
             resampling: str | Resampling = "bilinear", rotation_deg: float = 0.0) -> Window:
        """An ``out_px`` x ``out_px`` window of ground side ``side_m`` metres centred on WGS84 (lat, lon).

        ``rotation_deg`` = 0 gives north-up; otherwise the window's top edge faces ``rotation_deg`` clockwise from
        true north (heading-up for a vehicle with that heading). ``resampling``: "bilinear" or "nearest".
        """
        kernel = resampling.name if isinstance(resampling, Resampling) else str(resampling)
        if kernel not in KERNELS:
            raise WindowError(f"resampling must be one of {', '.join(KERNELS)}, got {resampling!r}")
        try:
            ok = math.isfinite(float(side_m)) and float(side_m) > 0
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise WindowError(f"window side must be a positive number of metres, got {side_m!r}")
        if int(out_px) != out_px or out_px < 2:
            raise WindowError(f"window size must be an integer >= 2 pixels, got {out_px!r}")
        if not (math.isfinite(center_lat) and math.isfinite(center_lon) and abs(center_lat) < 90
                and abs(center_lon) <= 360):
            raise WindowError(f"window centre is not a valid WGS84 position: lat={center_lat!r}, lon={center_lon!r}")
        if not math.isfinite(rotation_deg):
            raise WindowError(f"window rotation must be finite degrees, got {rotation_deg!r}")
        out_px = int(out_px)
        key = (float(center_lat), float(center_lon), float(side_m), out_px, float(rotation_deg), kernel)
        if self.cache_size > 0:
            with self._cache_lock:
                hit = self._cache.get(key)
                if hit is not None:
                    self._cache.move_to_end(key)
            if hit is not None:
                return self._window(key, hit[0].copy(), hit[1].copy(), hit[2])
        where = f"{self.path.name}: window at lat={center_lat:.7f}, lon={center_lon:.7f} (side {side_m} m)"
        try:
            east_c, north_c = (float(v) for v in self.frame.to_enu(center_lat, center_lon))
            up = self.north_azimuth_deg(center_lat, center_lon) + rotation_deg
        except Exception as exc:  # pyproj errcheck failures far outside the frame's domain
            raise WindowOutsideMapError(f"{where} cannot be projected near this map: {exc}") from exc
        affine = window_affine(east_c, north_c, float(side_m), out_px, up)
        image, valid = self._render(affine, out_px, kernel, where)
        georef = GeoTransform(affine, self.frame)
        if self.cache_size > 0:
            with self._cache_lock:
                self._cache[key] = (image.copy(), valid.copy(), georef)
                while len(self._cache) > self.cache_size:
                    self._cache.popitem(last=False)
        return self._window(key, image, valid, georef)

    @staticmethod
    def _window(key: tuple, image: np.ndarray, valid: np.ndarray, georef: GeoTransform) -> Window:
        return Window(image=image, valid=valid, georef=georef, center_lat_deg=key[0], center_lon_deg=key[1],
                      side_m=key[2], rotation_deg=key[4])

    def _read(self, src, level_index: int, k: int, win: RioWindow) -> tuple[np.ndarray, np.ndarray]:
        """RGB (3 x h x w) and mask (h x w, 0/255 at ``k`` = 1; GDAL's averaged mask for ``k`` > 1) of ``win``
        (full pixels of ``src``, offsets and sizes multiples of ``k``) decimated by ``k``. Call with the lock held."""
        rs = Resampling.average if k > 1 else Resampling.nearest
        if not self._in_memory:
            return self._read_window(src, k, win, rs)
        whole = self._whole.get((level_index, k))
        if whole is None:
            full = RioWindow(0, 0, src.width // k * k, src.height // k * k)
            rgb, mask = self._read_window(src, k, full, rs)
            rgb.flags.writeable = mask.flags.writeable = False
            whole = self._whole[(level_index, k)] = (rgb, mask)
            log.debug("%s: level %d decimated by %d held in memory (%.1f MB)", self.label, level_index, k,
                      (rgb.nbytes + mask.nbytes) / 1e6)
        r0, c0 = int(win.row_off) // k, int(win.col_off) // k
        r1, c1 = r0 + int(win.height) // k, c0 + int(win.width) // k
        return whole[0][:, r0:r1, c0:c1], whole[1][r0:r1, c0:c1]

    def _read_window(self, src, k: int, win: RioWindow, rs: Resampling) -> tuple[np.ndarray, np.ndarray]:
        shape = (int(win.height) // k, int(win.width) // k)
        rgb = src.read(self._bands, window=win, out_shape=(3, *shape), resampling=rs)
        if self._all_valid:  # no mask band and no nodata: GDAL's mask would be all 255 anyway
            return rgb, np.full(shape, 255, np.uint8)
        return rgb, src.dataset_mask(window=win, out_shape=shape, resampling=rs)

    def _to_src_px(self, affine: Affine, cols: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Output pixel (col, row) -> full-resolution source pixel (col, row), exactly (through pyproj)."""
        east, north = affine * (cols, rows)
        xs, ys = self._local_to_src.transform(np.asarray(east), np.asarray(north), errcheck=True)
        return self._px_from_crs * (np.asarray(xs), np.asarray(ys))

    def _blocks(self, affine: Affine, r0: int, r1: int, c0: int, c1: int) -> list[_Block]:
        """Affine pieces of the output -> source mapping over [r0, r1) x [c0, c1), each within FIT_TOL_PX."""
        gc, gr = np.meshgrid(np.linspace(c0, c1, 5), np.linspace(r0, r1, 5))
        sc, sr = self._to_src_px(affine, gc.ravel(), gr.ravel())
        design = np.column_stack([gc.ravel(), gr.ravel(), np.ones(gc.size)])
        coef_c, *_ = np.linalg.lstsq(design, sc, rcond=None)
        coef_r, *_ = np.linalg.lstsq(design, sr, rcond=None)
        fit = Affine(coef_c[0], coef_c[1], coef_c[2], coef_r[0], coef_r[1], coef_r[2])
        scale = math.sqrt(abs(fit.determinant)) or 1.0
        err = float(np.max(np.hypot(design @ coef_c - sc, design @ coef_r - sr))) / scale
        if err <= FIT_TOL_PX or min(r1 - r0, c1 - c0) < 2 * _MIN_BLOCK_PX:
            return [_Block(r0, r1, c0, c1, fit)]
        rm, cm = (r0 + r1) // 2, (c0 + c1) // 2
        return [b for (a0, a1, b0, b1) in ((r0, rm, c0, cm), (r0, rm, cm, c1), (rm, r1, c0, cm), (rm, r1, cm, c1))
                for b in self._blocks(affine, a0, a1, b0, b1)]

    def _render(self, affine: Affine, n: int, kernel: str, where: str) -> tuple[np.ndarray, np.ndarray]:
        try:
            blocks = self._blocks(affine, 0, n, 0, n)
        except Exception as exc:  # pyproj cannot project the window into the map's CRS
            raise WindowOutsideMapError(f"{where} cannot be projected into the map's CRS: {exc}") from exc
        ds = self._ds
        corners = np.array([[b.to_src * (c, r) for c in (b.c0, b.c1) for r in (b.r0, b.r1)] for b in blocks])
        corners = corners.reshape(-1, 2)
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        if hi[0] <= 0 or hi[1] <= 0 or lo[0] >= ds.width or lo[1] >= ds.height:
            raise WindowOutsideMapError(f"{where} lies entirely outside the map")
        scale = min(math.sqrt(abs(b.to_src.determinant)) for b in blocks)  # full-res source px per output px
        # the level nearest the output resolution in log scale (the final step resamples by 1/sqrt(2)..sqrt(2)),
        # then an integer box-average decimation when even the coarsest level is much finer than the output
        fits = [lvl for lvl in self._levels if lvl.factor <= scale * math.sqrt(2)]
        level = max(fits, key=lambda lv: lv.factor) if fits else self._levels[0]
        level_index = self._levels.index(level)
        k = max(1, int(round(scale / level.factor)))
        with self._lock:
            try:
                src = level.handle()
                lvl_from_full = ~src.transform * ds.transform
                lc, lr = zip(*(lvl_from_full * (float(x), float(y)) for x, y in corners))
                margin = 2 * k
                c_lo = max(0, int(math.floor(min(lc))) - margin)
                r_lo = max(0, int(math.floor(min(lr))) - margin)
                c_hi = min(src.width, int(math.ceil(max(lc))) + margin)
                r_hi = min(src.height, int(math.ceil(max(lr))) + margin)
                c_lo, r_lo = c_lo - c_lo % k, r_lo - r_lo % k
                w, h = (c_hi - c_lo) // k * k, (r_hi - r_lo) // k * k
                if w <= 0 or h <= 0:
                    raise WindowOutsideMapError(f"{where} lies entirely outside the map")
                rgb, mask = self._read(src, level_index, k, RioWindow(c_lo, r_lo, w, h))
            except RasterioError as exc:
                raise MapReadError(f"{self.label}: cannot read pixels: {exc}".splitlines()[0][:500]) from exc
        if k > 1:
            mask = np.where(mask == 255, np.uint8(255), np.uint8(0))
        to_arr = Affine.scale(1.0 / k) * Affine.translation(-c_lo, -r_lo) * lvl_from_full
        if len(blocks) == 1:
            image, valid = warp_affine(rgb, mask, to_arr * blocks[0].to_src, n, n, kernel)
        else:
            image = np.zeros((n, n, 3), np.uint8)
            valid = np.zeros((n, n), bool)
            for b in blocks:
                sub = to_arr * b.to_src * Affine.translation(b.c0, b.r0)
                img_b, val_b = warp_affine(rgb, mask, sub, b.r1 - b.r0, b.c1 - b.c0, kernel)
                image[b.r0:b.r1, b.c0:b.c1], valid[b.r0:b.r1, b.c0:b.c1] = img_b, val_b
        if not valid.any():
            raise WindowOutsideMapError(f"{where} has no valid map pixel")
        return image, valid


#: a map without nodata or mask of which at least this share is pure black gets a warning at open
BLACK_WARN_FRACTION = 0.05


def unmasked_black_fraction(ds, bands: Sequence[int], max_px: int = 512) -> float:
    """The share of pixels of ``ds`` (read decimated to at most ``max_px`` a side) that are 0 in every band of
    ``bands``: on a map with no nodata and no mask, usually no-data that nobody marked."""
    k = max(1, math.ceil(max(ds.width, ds.height) / max_px))
    shape = (len(bands), max(1, ds.height // k), max(1, ds.width // k))
    data = ds.read(list(bands), out_shape=shape, resampling=Resampling.nearest)
    return float((data == 0).all(axis=0).mean())


def open_mosaic(paths: PathLike | Sequence[PathLike], **kwargs) -> Mosaic:
    """Open one map file, or several files (same CRS) as one mosaic through a GDAL VRT."""
    return Mosaic(paths, **kwargs)
