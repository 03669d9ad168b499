"""Map preparation: tiled Cloud-Optimised GeoTIFFs with overviews from GeoTIFFs, XYZ tiles or UL14 crops.

Every path goes through one GDAL VRT (:func:`maps.source.mosaic_vrt_xml`: GDAL composites, we only place the inputs
by their georeference) and GDAL's COG driver (tiling, overviews by ``average``, internal mask from the VRT's mask
band, JPEG (YCbCr) compression by default).

- :func:`build_from_inputs`: several georeferenced rasters in one CRS (later ones on top).
- :func:`build_from_xyz`: a ``DIR/{z}/{x}/{y}.jpg|png`` tile folder in the Google/OSM scheme (``tms=True`` for
  the TMS scheme, y counted from the south), EPSG:3857. Tile (x, y) at zoom z covers, in EPSG:3857 metres,
  west = -pi*R + x*T, north = pi*R - y*T with T = 2*pi*R / 2**z and R = 6378137 m.
- :func:`build_from_ul14`: the satellite crops of a UL14 test folder for one place, each placed by the corner
  coordinates of its ``GPS_info.json`` entry (``lon = tl_E + (br_E - tl_E) * col / W``,
  ``lat = tl_N - (tl_N - br_N) * row / H``: linear in lon/lat, so the mosaic is built in EPSG:4326 with no
  reprojection at all). Coarse crops are drawn first and the finest on top.
- :func:`build_overviews`: add overviews to an existing map (internal for GeoTIFF, else an external ``.ovr``).
"""

from __future__ import annotations

import json
import logging
import math
import re
import tempfile
import warnings
from collections.abc import Sequence
from pathlib import Path

import rasterio
import rasterio.shutil
from rasterio.crs import CRS
from rasterio.enums import Resampling
from rasterio.errors import NotGeoreferencedWarning, RasterioError
from rasterio.transform import from_bounds

from .errors import MapBuildError, MapError
from .progress import watching_files
from .source import PathLike, Placed, describe_inputs, mosaic_vrt_xml

log = logging.getLogger(__name__)

EARTH_RADIUS_3857_M = 6_378_137.0
TILE_EXTS = (".jpg", ".jpeg", ".png", ".webp", ".tif")
MAX_SIDE_PX = 200_000


def write_cog(vrt_xml: str, out: PathLike, *, compress: str = "JPEG", quality: int = 90, blocksize: int = 128,
              overview_resampling: str = "average") -> Path:
    """Write the raster described by ``vrt_xml`` as a tiled COG with overviews at ``out``.

    128 px blocks (GDAL's COG default is 512): a crop reads a few hundred pixels square at its level, and smaller
    blocks decode less outside it — on ``python -m maps.bench`` cold crops took 7.9 ms with 256 px blocks and
    5.9 ms with 128 px blocks (same pixels, machine busy with one training core)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    opts = {"COMPRESS": compress.upper(), "BLOCKSIZE": int(blocksize), "OVERVIEWS": "AUTO",
            "OVERVIEW_RESAMPLING": overview_resampling.upper(), "BIGTIFF": "IF_SAFER"}
    if opts["COMPRESS"] in ("JPEG", "WEBP"):
        opts["QUALITY"] = int(quality)
    with tempfile.TemporaryDirectory(prefix="navsvc-map-") as tmp:
        vrt = Path(tmp) / "mosaic.vrt"
        vrt.write_text(vrt_xml, encoding="utf-8")
        try:
            with watching_files(f"map build {out.name}", out):
                rasterio.shutil.copy(str(vrt), str(out), driver="COG", **opts)
        except (RasterioError, OSError) as exc:
            raise MapBuildError(f"{out}: cannot write COG: {exc}".splitlines()[0][:500]) from exc
    log.info("wrote %s", out)
    return out


def build_from_inputs(paths: Sequence[PathLike], out: PathLike, **cog_options) -> Path:
    """A COG mosaicking ``paths`` (same CRS, north-up; later files cover earlier ones)."""
    try:
        crs, placed = describe_inputs(paths)
    except MapError as exc:
        raise MapBuildError(str(exc)) from exc
    return write_cog(mosaic_vrt_xml(crs, placed), out, **cog_options)


# -- XYZ tiles -----------------------------------------------------------------------------------------------------
def xyz_tile_bounds_3857(x: int, y: int, zoom: int) -> tuple[float, float, float, float]:
    """(west, south, east, north) of Google/OSM tile (x, y) at ``zoom`` in EPSG:3857 metres."""
    half = math.pi * EARTH_RADIUS_3857_M
    size = 2 * half / (1 << zoom)
    west, north = -half + x * size, half - y * size
    return west, north - size, west + size, north


def _scan_tiles(root: Path, zoom: int | None) -> tuple[int, dict[tuple[int, int], Path]]:
    if not root.is_dir():
        raise MapBuildError(f"{root}: XYZ tile folder does not exist")
    zooms = sorted(int(p.name) for p in root.iterdir() if p.is_dir() and p.name.isdigit())
    if zoom is None:
        if not zooms:
            raise MapBuildError(f"{root}: no zoom folders (expected {root}/<z>/<x>/<y>.jpg)")
        zoom = zooms[-1]
    zdir = root / str(zoom)
    if not zdir.is_dir():
        raise MapBuildError(f"{root}: no tiles at zoom {zoom} (zooms present: {zooms or 'none'})")
    tiles: dict[tuple[int, int], Path] = {}
    for xdir in zdir.iterdir():
        if not (xdir.is_dir() and xdir.name.isdigit()):
            continue
        for f in xdir.iterdir():
            if f.suffix.lower() in TILE_EXTS and f.stem.isdigit():
                tiles[(int(xdir.name), int(f.stem))] = f
    if not tiles:
        raise MapBuildError(f"{zdir}: no tiles named <x>/<y>.jpg|png")
    return zoom, tiles


def xyz_vrt_xml(root: PathLike, zoom: int | None = None, tms: bool = False) -> tuple[str, int, int]:
    """The VRT of an XYZ tile folder: (xml, zoom, tile count)."""
    zoom, tiles = _scan_tiles(Path(root), zoom)
    placed = []
    for (x, y), path in sorted(tiles.items()):
        y_xyz = (1 << zoom) - 1 - y if tms else y
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            try:
                with rasterio.open(path) as t:
                    w, h, count, dtype = t.width, t.height, t.count, t.dtypes[0]
            except RasterioError as exc:
                raise MapBuildError(f"{path}: unreadable tile: {exc}".splitlines()[0][:300]) from exc
        if dtype != "uint8" or count not in (1, 2, 3, 4):
            raise MapBuildError(f"{path}: tile has {count} band(s) of {dtype}; 8-bit grey/RGB(A) needed")
        west, south, east, north = xyz_tile_bounds_3857(x, y_xyz, zoom)
        placed.append(Placed(str(path.resolve()), w, h, from_bounds(west, south, east, north, w, h), count))
    return mosaic_vrt_xml(CRS.from_epsg(3857), placed), zoom, len(placed)


def build_from_xyz(root: PathLike, out: PathLike, zoom: int | None = None, tms: bool = False,
                   **cog_options) -> Path:
    """A COG (EPSG:3857) from the XYZ tiles of ``root`` at ``zoom`` (default: the deepest zoom present)."""
    xml, zoom, n = xyz_vrt_xml(root, zoom, tms)
    log.info("%s: %d tiles at zoom %d", root, n, zoom)
    return write_cog(xml, out, **cog_options)


# -- UL14 ----------------------------------------------------------------------------------------------------------
def _natural(name: str) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def read_ul14_crop_corners(sample_dir: PathLike) -> list[tuple[Path, float, float, float, float]]:
    """The satellite crops of one UL14 test sample: (image path, tl_E, tl_N, br_E, br_N) in WGS84 degrees
    (lon, lat of the crop's top-left and bottom-right pixel *corners*), read from its ``GPS_info.json``."""
    sample_dir = Path(sample_dir)
    gps_path = sample_dir / "GPS_info.json"
    try:
        gps = json.loads(gps_path.read_text(encoding="utf-8"))
        sats = gps["Satellite"]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise MapBuildError(f"{gps_path}: not a UL14 GPS_info.json ({type(exc).__name__}: {exc})") from None
    out = []
    for name in sorted(sats, key=_natural):
        info = sats[name]
        try:
            tl_e, tl_n, br_e, br_n = (float(info[k]) for k in ("tl_E", "tl_N", "br_E", "br_N"))
        except (KeyError, TypeError, ValueError) as exc:
            raise MapBuildError(f"{gps_path}: Satellite.{name}: bad corner ({exc})") from None
        if not all(math.isfinite(v) for v in (tl_e, tl_n, br_e, br_n)) or br_e <= tl_e or tl_n <= br_n:
            raise MapBuildError(f"{gps_path}: Satellite.{name}: degenerate corners tl=({tl_e}, {tl_n}) "
                                f"br=({br_e}, {br_n})")
        img = sample_dir / "Satellite" / name
        if not img.is_file():
            raise MapBuildError(f"{img}: satellite crop listed in {gps_path.name} is missing")
        out.append((img, tl_e, tl_n, br_e, br_n))
    return out


def ul14_vrt_xml(test_dir: PathLike, place: str, res_m: float | None = None) -> tuple[str, int]:
    """The EPSG:4326 VRT of every satellite crop of ``place`` in a UL14 test folder: (xml, crop count).
    ``res_m``: output ground resolution (default: the finest crop's)."""
    root = Path(test_dir)
    if not root.is_dir():
        raise MapBuildError(f"{root}: UL14 folder does not exist")
    if (root / "test").is_dir():
        root = root / "test"
    samples = sorted((d for d in root.iterdir() if d.is_dir() and d.name.split("_", 1)[0] == place),
                     key=lambda d: _natural(d.name))
    if not samples:
        places = sorted({d.name.split("_", 1)[0] for d in root.iterdir() if d.is_dir()})
        raise MapBuildError(f"{root}: no samples of place {place!r} (places: {', '.join(places) or 'none'})")
    placed = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        for d in samples:
            for img, tl_e, tl_n, br_e, br_n in read_ul14_crop_corners(d):
                try:
                    with rasterio.open(img) as t:
                        w, h, count = t.width, t.height, t.count
                except RasterioError as exc:
                    raise MapBuildError(f"{img}: unreadable crop: {exc}".splitlines()[0][:300]) from exc
                placed.append(Placed(str(img.resolve()), w, h, from_bounds(tl_e, br_n, br_e, tl_n, w, h), count))
    placed.sort(key=lambda p: -p.transform.a)  # coarse first, finest last (on top)
    lat_c = sum(p.transform.f for p in placed) / len(placed)
    if res_m is not None:
        if not res_m > 0:
            raise MapBuildError(f"output resolution must be positive metres, got {res_m!r}")
        deg_y = res_m / 111_320.0
        res = (deg_y / math.cos(math.radians(lat_c)), deg_y)
    else:
        res = None
    xml = mosaic_vrt_xml(CRS.from_epsg(4326), placed, res=res)
    m = re.search(r'rasterXSize="(\d+)" rasterYSize="(\d+)"', xml)
    if m and max(int(m.group(1)), int(m.group(2))) > MAX_SIDE_PX:
        raise MapBuildError(f"{root}: place {place!r} would be {m.group(1)} x {m.group(2)} px at the finest crop "
                            "resolution; pass a coarser res_m (--res-m)")
    return xml, len(placed)


def build_from_ul14(test_dir: PathLike, place: str, out: PathLike, res_m: float | None = None,
                    **cog_options) -> Path:
    """A COG (EPSG:4326) of one place of a UL14 test folder."""
    xml, n = ul14_vrt_xml(test_dir, place, res_m)
    log.info("%s: %d satellite crops of %s", test_dir, n, place)
    return write_cog(xml, out, **cog_options)


# -- overviews -----------------------------------------------------------------------------------------------------
def default_overview_factors(width: int, height: int, min_px: int = 256) -> list[int]:
    """2, 4, 8, ... until the overview fits in ``min_px``."""
    factors, f = [], 2
    while max(width, height) / f >= min_px / 2 and f <= 4096:
        factors.append(f)
        if max(width, height) / f <= min_px:
            break
        f *= 2
    return factors


def build_overviews(path: PathLike, factors: Sequence[int] | None = None, resampling: str = "average") -> list[int]:
    """Add overviews to ``path``: internal for GeoTIFF (the file is rewritten in place), else an external
    ``.ovr``. Returns the factors built."""
    path = Path(path)
    if not path.is_file():
        raise MapBuildError(f"{path}: map file does not exist")
    try:
        rs = Resampling[resampling]
    except KeyError:
        raise MapBuildError(f"unknown overview resampling {resampling!r}") from None
    try:
        with rasterio.open(path) as ds:
            driver, w, h = ds.driver, ds.width, ds.height
        mode = "r+" if driver == "GTiff" else "r"
        facs = list(factors) if factors else default_overview_factors(w, h)
        if not facs:
            return []
        with rasterio.open(path, mode) as ds:
            ds.build_overviews(facs, rs)
            if mode == "r+":
                ds.update_tags(ns="rio_overview", resampling=rs.name)
    except RasterioError as exc:
        raise MapBuildError(f"{path}: cannot build overviews: {exc}".splitlines()[0][:500]) from exc
    return facs


__all__ = ["build_from_inputs", "build_from_ul14", "build_from_xyz", "build_overviews", "read_ul14_crop_corners",
           "ul14_vrt_xml", "write_cog", "xyz_tile_bounds_3857", "xyz_vrt_xml"]
