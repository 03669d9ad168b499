"""Training maps as small ``.npz`` ground rasters, for a training machine without rasterio (and a size budget).

``python -m model.data.npz_maps --out build/gpu_data --m-per-px 0.75 --val VAL.tif TRAIN.tif|TRAIN_DIR ...``
reads each GeoTIFF whole at ``m_per_px`` (:func:`model.data.raster.load_ground_raster`) and writes
``OUT/train/<name>.npz``, ``OUT/val/<name>.npz`` (JPEG-coded images, see
:func:`model.data.raster.save_ground_raster`) and ``OUT/manifest.json`` (resolution, files, sizes). Stale
``.npz`` files in those folders are removed first, so a folder glob sees exactly this export. The held-out map
must not also be a training map, and the total must stay under ``max_mb``.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from model.errors import DataError

from .raster import NPZ_SUFFIX, load_ground_raster, save_ground_raster

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"


@dataclass(frozen=True)
class NpzExport:
    out_dir: Path
    m_per_px: float
    train: tuple[Path, ...]
    val: Path | None
    total_bytes: int

    @property
    def total_mb(self) -> float:
        return self.total_bytes / 1e6


def _expand_tifs(paths: Sequence[str | Path]) -> list[Path]:
    out: list[Path] = []
    for p in map(Path, paths):
        found = sorted(p.glob("*.tif")) if p.is_dir() else [p]
        missing = [f for f in found if not f.is_file()]
        if missing:
            raise DataError(f"map not found: {missing[0]}")
        out.extend(found)
    if not out:
        raise DataError(f"no .tif maps in {[str(p) for p in paths]}")
    return out


def _convert(src: Path, folder: Path, m_per_px: float, jpeg_quality: int) -> Path:
    t0 = time.monotonic()
    raster = load_ground_raster(src, m_per_px)
    dst = save_ground_raster(raster, folder / f"{raster.name}{NPZ_SUFFIX}", jpeg_quality=jpeg_quality)
    log.info("%s: %s px at %.3g m/px, %.2f MB (%.1f s)", src.name, raster.shape, raster.m_per_px,
             dst.stat().st_size / 1e6, time.monotonic() - t0)
    return dst


def export_npz_maps(train: Sequence[str | Path], out_dir: str | Path, m_per_px: float, val: str | Path | None = None,
                    jpeg_quality: int = 92, max_mb: float = 50.0) -> NpzExport:
    """Convert the training maps (files or folders of ``.tif``) and the held-out ``val`` map; see the module doc."""
    if not m_per_px > 0:
        raise DataError(f"m_per_px must be positive, got {m_per_px!r}")
    sources = _expand_tifs(train)
    stems = [p.stem for p in sources]
    dup = sorted({s for s in stems if stems.count(s) > 1})
    if dup:
        raise DataError(f"two training maps share the name {dup[0]!r}")
    if val is not None and (Path(val).stem in stems or Path(val).resolve() in {p.resolve() for p in sources}):
        raise DataError(f"the held-out map {val} is also a training map")
    out = Path(out_dir)
    for sub in ("train", "val"):
        for stale in (out / sub).glob(f"*{NPZ_SUFFIX}"):
            stale.unlink()
    written = tuple(_convert(p, out / "train", m_per_px, jpeg_quality) for p in sources)
    val_out = _convert(Path(val), out / "val", m_per_px, jpeg_quality) if val is not None else None
    files = written + ((val_out,) if val_out else ())
    total = sum(f.stat().st_size for f in files)
    manifest = {"m_per_px": m_per_px, "jpeg_quality": jpeg_quality, "total_bytes": total,
                "train": [f.name for f in written], "val": val_out.name if val_out else None,
                "sizes_bytes": {f"{f.parent.name}/{f.name}": f.stat().st_size for f in files}}
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    if total > max_mb * 1e6:
        raise DataError(f"the export is {total / 1e6:.1f} MB, over the {max_mb} MB budget: raise --m-per-px "
                        f"(now {m_per_px}) or lower --jpeg-quality (now {jpeg_quality})")
    return NpzExport(out_dir=out, m_per_px=m_per_px, train=written, val=val_out, total_bytes=total)


def read_manifest(out_dir: str | Path) -> dict:
    """The ``manifest.json`` of an export folder."""
    path = Path(out_dir) / MANIFEST
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DataError(f"cannot read the export manifest {path}: {exc}") from None


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m model.data.npz_maps", description=__doc__.split("\n\n")[0])
    ap.add_argument("train", nargs="+", help="training GeoTIFFs or folders of them")
    ap.add_argument("--val", help="held-out GeoTIFF (the learning-curve map)")
    ap.add_argument("--out", required=True, help="export folder")
    ap.add_argument("--m-per-px", type=float, default=0.75, help="ground resolution of the rasters")
    ap.add_argument("--jpeg-quality", type=int, default=92)
    ap.add_argument("--max-mb", type=float, default=50.0, help="fail when the export is larger")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        res = export_npz_maps(args.train, args.out, args.m_per_px, val=args.val, jpeg_quality=args.jpeg_quality,
                              max_mb=args.max_mb)
    except DataError as exc:
        print(f"error: {exc}")
        return 2
    print(f"{len(res.train)} training maps + {'1 val map' if res.val else 'no val map'} at {res.m_per_px} m/px "
          f"in {res.out_dir}: {res.total_mb:.1f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
