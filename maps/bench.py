"""Crop benchmark: 384 x 384 windows of 400 m from a 20000^2 and a 2000^2 tiled COG (synthetic pixels).

``python -m maps.bench`` builds both COGs in a temporary folder (outside the repository; removed afterwards),
then measures each in a fresh subprocess: the median and p95 milliseconds of ``Mosaic.crop`` at random positions
(cold: every window elsewhere on the map) and along a track (each window 10 m from the previous one, as a flying
vehicle's), the crop-cache hit time, and the peak resident memory (``VmHWM``) of that subprocess.

The COGs are what ``navsvc map build`` writes: JPEG (YCbCr, quality 90), 128 px blocks, ``average`` overviews,
UTM zone 32N, 0.5 m/px (so a 20000^2 map covers 10 km). GDAL's block cache is bounded with ``GDAL_CACHEMAX`` (32 MB
unless set) in the measuring subprocess, as a deployment should: GDAL's default is 5 % of RAM.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RES_M = 0.5
EPSG = 32632
WEST, NORTH = 560_000.0, 5_200_000.0
TILE_PX = 2000


def _synthetic_tile(path: Path, seed: int) -> None:
    """A 2000^2 RGB GeoTIFF of smooth multi-scale noise plus fine grain (JPEG sees realistic-ish content)."""
    import rasterio

    rng = np.random.default_rng(seed)
    img = np.zeros((3, TILE_PX, TILE_PX), np.float32)
    for cell, amp in ((250, 60.0), (50, 40.0), (10, 25.0)):
        n = TILE_PX // cell + 1
        coarse = rng.normal(size=(3, n, n)).astype(np.float32)
        img += amp * np.kron(coarse, np.ones((1, cell, cell), np.float32))[:, :TILE_PX, :TILE_PX]
    img += rng.normal(scale=12.0, size=img.shape).astype(np.float32)
    img = np.clip(img + 128, 0, 255).astype(np.uint8)
    with rasterio.open(path, "w", driver="GTiff", width=TILE_PX, height=TILE_PX, count=3, dtype="uint8",
                       crs=f"EPSG:{EPSG}", transform=rasterio.transform.from_origin(WEST, NORTH, RES_M, RES_M),
                       tiled=True, blockxsize=256, blockysize=256) as ds:
        ds.write(img)


def build_bench_cog(folder: Path, side_px: int) -> Path:
    """A ``side_px``^2 COG at RES_M tiled from one synthetic 2000^2 tile (a VRT repeats it; GDAL writes the COG)."""
    from affine import Affine

    from .build import write_cog
    from .source import Placed, mosaic_vrt_xml

    tile = folder / "tile.tif"
    if not tile.exists():
        _synthetic_tile(tile, 0)
    n = -(-side_px // TILE_PX)
    placed = [Placed(str(tile), TILE_PX, TILE_PX,
                     Affine(RES_M, 0, WEST + i * TILE_PX * RES_M, 0, -RES_M, NORTH - j * TILE_PX * RES_M), 3)
              for j in range(n) for i in range(n)]
    from rasterio.crs import CRS

    xml = mosaic_vrt_xml(CRS.from_epsg(EPSG), placed)
    xml = xml.replace(f'rasterXSize="{n * TILE_PX}" rasterYSize="{n * TILE_PX}"',
                      f'rasterXSize="{side_px}" rasterYSize="{side_px}"')
    return write_cog(xml, folder / f"bench_{side_px}.tif")


def _vm_hwm_mb() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def measure(path: Path, n_crops: int = 60, out_px: int = 384, side_m: float = 400.0, seed: int = 1) -> dict:
    """Time crops of one COG in this process (call it in a fresh process for a clean peak RSS)."""
    from pyproj import Transformer

    from .mosaic import Mosaic

    rss_start = _vm_hwm_mb()
    to_ll = Transformer.from_crs(f"EPSG:{EPSG}", "EPSG:4326", always_xy=True)
    rng = np.random.default_rng(seed)
    out: dict = {}
    with Mosaic(path) as mosaic:
        width_m = mosaic.info(footprint=False).width_px * RES_M
        lo, hi = side_m, width_m - side_m

        def crop_at(e: float, n: float) -> float:
            lon, lat = to_ll.transform(WEST + e, NORTH - n)
            t0 = time.perf_counter()
            win = mosaic.crop(lat, lon, side_m, out_px)
            dt = (time.perf_counter() - t0) * 1e3
            assert win.image.shape == (out_px, out_px, 3) and win.valid_fraction > 0.99
            return dt

        for _ in range(3):  # warm-up: imports, transformer set-up, first overview handles
            crop_at(*rng.uniform(lo, hi, 2))
        rand = [crop_at(*rng.uniform(lo, hi, 2)) for _ in range(n_crops)]
        # a track: windows 10 m apart along a circle (radius up to 1 km) that stays on the map
        mid, radius = (lo + hi) / 2, min(1000.0, (hi - lo) / 2 - 1)
        track = []
        for i in range(n_crops):
            ang = i * 10.0 / radius
            e, n = mid + radius * np.sin(ang), mid + radius * np.cos(ang)
            track.append(crop_at(e, n))
        lon, lat = to_ll.transform(WEST + e, NORTH - n)
        t0 = time.perf_counter()
        for _ in range(20):
            mosaic.crop(lat, lon, side_m, out_px)
        cache_ms = (time.perf_counter() - t0) / 20 * 1e3
    for name, ts in (("random", rand), ("track", track)):
        out[f"{name}_median_ms"] = round(float(np.median(ts)), 2)
        out[f"{name}_p95_ms"] = round(float(np.percentile(ts, 95)), 2)
    out["cache_hit_ms"] = round(cache_ms, 3)
    out["crops"] = n_crops
    out["rss_after_import_mb"] = round(rss_start, 1)
    out["peak_rss_mb"] = round(_vm_hwm_mb(), 1)
    return out


def run_benchmark(sizes: tuple[int, ...] = (2000, 20000), n_crops: int = 60, workdir: str | None = None) -> dict:
    """Build a COG per size in a temp folder and measure each in its own subprocess; returns a dict per size."""
    results: dict = {"out_px": 384, "side_m": 400.0, "map_m_per_px": RES_M, "gdal_cachemax": None}
    env = dict(os.environ)
    env.setdefault("GDAL_CACHEMAX", "32")
    results["gdal_cachemax"] = env["GDAL_CACHEMAX"]
    with tempfile.TemporaryDirectory(prefix="navsvc-bench-", dir=workdir) as tmp:
        folder = Path(tmp)
        for size in sizes:
            t0 = time.perf_counter()
            path = build_bench_cog(folder, size)
            build_s = time.perf_counter() - t0
            proc = subprocess.run([sys.executable, "-m", "maps.bench", "--measure", str(path), "--crops",
                                   str(n_crops)], env=env, capture_output=True, text=True, check=False)
            if proc.returncode != 0:
                raise RuntimeError(f"benchmark subprocess failed for {path}: {proc.stderr[-2000:]}")
            res = json.loads(proc.stdout.strip().splitlines()[-1])
            res["build_s"] = round(build_s, 1)
            res["file_mb"] = round(path.stat().st_size / 2**20, 1)
            results[f"{size}px"] = res
            path.unlink()
    if len(sizes) >= 2:
        a, b = results[f"{sizes[0]}px"], results[f"{sizes[-1]}px"]
        results["peak_rss_delta_mb"] = round(b["peak_rss_mb"] - a["peak_rss_mb"], 1)
    return results


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m maps.bench", description=__doc__.splitlines()[0])
    p.add_argument("--measure", help=argparse.SUPPRESS)
    p.add_argument("--crops", type=int, default=60, help="crops per pattern (default 60)")
    p.add_argument("--sizes", type=int, nargs="+", default=[2000, 20000], help="map sides in pixels")
    args = p.parse_args(argv)
    if args.measure:
        print(json.dumps(measure(Path(args.measure), n_crops=args.crops)))
        return 0
    print(json.dumps(run_benchmark(tuple(args.sizes), args.crops), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
