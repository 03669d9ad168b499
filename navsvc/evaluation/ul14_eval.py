"""Evaluate a localizer on a UL14-layout test set, the paper's way.

For every test sample (one UAV image) and every satellite crop (one scale):
- the crop becomes a :class:`maps.Window`: its image (RGB, every pixel valid) resampled to the localizer's
  ``window_px(side_m)``, with a :class:`GeoTransform` in a :class:`LocalFrame` at the crop centre whose affine puts
  the crop's top-left corner coordinates at pixel (0, 0) and its bottom-right ones at (N, N) — the corner
  convention of the UL14 formula ``lon = tl_E + (br_E - tl_E) * col / W``, ``lat = tl_N - (tl_N - br_N) * row / H``;
- the UAV image becomes a :class:`UavView` of ``footprint_m`` = the sample's footprint or ``--uav-footprint-m``;
- the fix (window pixels) is scaled to crop pixels and turned into lat/lon through the crop's formula.

Metrics (:mod:`model.metrics`): RDS (k = 10) of the crop-pixel fix against the crop's label, normalised by the
crop's size; a missing fix scores RDS 0 and distance +inf. MA@K = share of pairs whose haversine distance
(R = 6378.137 km) to the UAV's GPS position is under K metres. Every number is reported overall and per scale (crop
index), and, for a localizer with several refinements from one pass (``localize_variants``, e.g. OS-FPI with and
without its offset head), for each of them.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import cv2
import numpy as np
from affine import Affine

from maps import GeoTransform, LocalFrame, Window
from maps.progress import Progress
from model.metrics import MA_THRESHOLDS_M, haversine_m, ma_at_k, rds

from ..errors import FrameError
from ..localizers import Fix, Localizer
from ..preprocess import UavView
from .errors import EvalError

log = logging.getLogger(__name__)

RDS_K = 10.0


# -- building the localizer's inputs ---------------------------------------------------------------------------------
def read_rgb(path: Path) -> np.ndarray:
    """An image file as H x W x 3 RGB uint8."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FrameError(f"{path}: unreadable image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def crop_georef(crop) -> tuple[GeoTransform, float, float, float]:
    """The crop's georeference at ``width_px`` x ``height_px``: (GeoTransform, side_m, centre lat, centre lon).

    ``side_m`` is the ground width (east-west) between the corner coordinates in the local frame."""
    lat_c = (crop.tl_lat_deg + crop.br_lat_deg) / 2.0
    lon_c = (crop.tl_lon_deg + crop.br_lon_deg) / 2.0
    frame = LocalFrame(float(lat_c), float(lon_c))
    e_tl, n_tl = (float(v) for v in frame.to_enu(crop.tl_lat_deg, crop.tl_lon_deg))
    e_br, n_br = (float(v) for v in frame.to_enu(crop.br_lat_deg, crop.br_lon_deg))
    if not (e_br > e_tl and n_tl > n_br):
        raise EvalError(f"{crop.path}: corner coordinates are not a north-up box (tl={crop.tl_lat_deg},"
                        f"{crop.tl_lon_deg}, br={crop.br_lat_deg},{crop.br_lon_deg})")
    affine = Affine((e_br - e_tl) / crop.width_px, 0.0, e_tl, 0.0, -(n_tl - n_br) / crop.height_px, n_tl)
    return GeoTransform(affine, frame), e_br - e_tl, float(lat_c), float(lon_c)


def crop_window(crop, image: np.ndarray, out_px: int) -> Window:
    """The crop as a north-up ``out_px`` square window (every pixel valid)."""
    georef, side_m, lat_c, lon_c = crop_georef(crop)
    h, w = image.shape[:2]
    if (h, w) != (crop.height_px, crop.width_px):
        raise EvalError(f"{crop.path}: image is {w}x{h} px, the dataset says {crop.width_px}x{crop.height_px}")
    if (h, w) != (out_px, out_px):
        interp = cv2.INTER_AREA if out_px < min(h, w) else cv2.INTER_LINEAR
        image = cv2.resize(image, (out_px, out_px), interpolation=interp)
    a = georef.affine
    scaled = Affine(a.a * w / out_px, 0.0, a.c, 0.0, a.e * h / out_px, a.f)
    return Window(image=np.ascontiguousarray(image), valid=np.ones((out_px, out_px), bool),
                  georef=GeoTransform(scaled, georef.frame), center_lat_deg=lat_c, center_lon_deg=lon_c,
                  side_m=side_m)


def fix_to_crop_rc(fix: Fix, window: Window, crop) -> tuple[float, float]:
    """Window pixel of ``fix`` -> crop pixel (both in the corner convention, so a pure scaling)."""
    return fix.row * crop.height_px / window.size_px, fix.col * crop.width_px / window.size_px


def run_variants(localizer: Localizer, view: UavView, window: Window) -> tuple[dict[str, Fix | None], str]:
    """All refinements the localizer offers from one pass, and the key of its primary (``localize``) one."""
    if hasattr(localizer, "localize_variants"):
        variants = localizer.localize_variants(view, window)
        return variants, localizer.primary_variant(variants)
    return {"default": localizer.localize(view, window)}, "default"


# -- records and metrics ---------------------------------------------------------------------------------------------
@dataclass
class PairRecord:
    """One (UAV sample, crop, variant) result; ``pred_rc`` in crop pixels, ``None`` for no fix."""

    sample: str
    place: str
    height: str
    scale: int
    side_m: float
    crop_hw: tuple[int, int]
    label_rc: tuple[float, float]
    variant: str
    pred_rc: tuple[float, float] | None
    pred_latlon: tuple[float, float] | None
    error_m: float
    rds: float
    confidence: float | None
    sigma_m: float | None
    time_s: float


def metrics(records: Sequence[PairRecord]) -> dict[str, Any]:
    """RDS (x100), MA@K (%), median/mean error and fix rate over ``records``."""
    n = len(records)
    if n == 0:
        return {"n": 0, "n_fix": 0, "fix_rate": None, "rds": None, "ma": {str(k): None for k in MA_THRESHOLDS_M},
                "median_m": None, "mean_fix_m": None}
    d = np.array([r.error_m for r in records], dtype=np.float64)
    s = np.array([r.rds for r in records], dtype=np.float64)
    fixed = np.isfinite(d)
    med = float(np.median(d))
    return {
        "n": n,
        "n_fix": int(fixed.sum()),
        "fix_rate": float(fixed.mean()),
        "rds": float(100.0 * s.mean()),
        "ma": {str(int(k)): float(100.0 * v) for k, v in ma_at_k(d, MA_THRESHOLDS_M).items()},
        "median_m": med if math.isfinite(med) else None,
        "mean_fix_m": float(d[fixed].mean()) if fixed.any() else None,
    }


def summarize(records: Sequence[PairRecord]) -> dict[str, Any]:
    """``{"overall": metrics, "per_scale": [metrics + scale + mean side_m, ...]}`` for one variant."""
    scales = sorted({r.scale for r in records})
    per_scale = []
    for k in scales:
        sel = [r for r in records if r.scale == k]
        per_scale.append({"scale": k, "side_m": float(np.mean([r.side_m for r in sel])), **metrics(sel)})
    return {"overall": metrics(records), "per_scale": per_scale}


# -- the loop --------------------------------------------------------------------------------------------------------
@dataclass
class EvalRun:
    records: list[PairRecord] = field(default_factory=list)
    primary: str = "default"
    n_samples: int = 0
    localize_s: float = 0.0
    wall_s: float = 0.0

    def variants(self) -> list[str]:
        seen: dict[str, None] = {}
        for r in self.records:
            seen.setdefault(r.variant, None)
        return list(seen)

    def of(self, variant: str) -> list[PairRecord]:
        return [r for r in self.records if r.variant == variant]


def evaluate_samples(samples: Iterable, localizer: Localizer, uav_footprint_m: float | None = None,
                     progress: Progress | None = None) -> EvalRun:
    """Run ``localizer`` on every (sample, crop) of ``samples`` (objects with the ``UL14TestSample`` fields);
    ``progress``: updated after each pair with the running RDS."""
    samples = list(samples)
    run = EvalRun(n_samples=len(samples))
    t_start = time.perf_counter()
    done = 0
    for sample in samples:
        footprint = sample.uav_footprint_m if sample.uav_footprint_m is not None else uav_footprint_m
        if footprint is None:
            if localizer.needs_footprint:
                raise EvalError(f"{sample.name}: the UAV footprint is unknown (not in the dataset): localizer "
                                f"{localizer.name!r} needs it; give --uav-footprint-m")
            footprint = float("nan")  # unused by this localizer
        view = UavView(image=read_rgb(sample.uav_path), footprint_m=float(footprint))
        for crop in sample.crops:
            image = read_rgb(crop.path)
            _, side_m, _, _ = crop_georef(crop)
            window = crop_window(crop, image, localizer.window_px(side_m))
            t0 = time.perf_counter()
            variants, primary = run_variants(localizer, view, window)
            dt = time.perf_counter() - t0
            run.localize_s += dt
            run.primary = primary
            label = (float(crop.label_rc[0]), float(crop.label_rc[1]))
            for name, fix in variants.items():
                if fix is None:
                    rec = PairRecord(sample.name, sample.place, str(sample.height), crop.index, side_m,
                                     (crop.height_px, crop.width_px), label, name, None, None, math.inf, 0.0,
                                     None, None, dt)
                else:
                    rc = fix_to_crop_rc(fix, window, crop)
                    lat, lon = crop.pixel_to_latlon(*rc)
                    err = float(haversine_m(lat, lon, sample.uav_lat_deg, sample.uav_lon_deg))
                    score = float(rds([rc], [label], (crop.height_px, crop.width_px), k=RDS_K)[0])
                    rec = PairRecord(sample.name, sample.place, str(sample.height), crop.index, side_m,
                                     (crop.height_px, crop.width_px), label, name, rc, (float(lat), float(lon)),
                                     err, score, fix.confidence, fix.sigma_m, dt)
                run.records.append(rec)
            done += 1
            if progress is not None:
                progress.update(done, lambda: running_detail(run))
    run.wall_s = time.perf_counter() - t_start
    if progress is not None:
        progress.finish(lambda: running_detail(run), done=done)
    return run


def result_dict(run: EvalRun, localizer: Localizer, dataset: str, dataset_name: str,
                options: dict[str, Any] | None = None) -> dict[str, Any]:
    """The eval JSON: the primary variant's tables at top level, every variant under ``variants``."""
    n_pairs = len(run.of(run.primary))
    variants = {v: summarize(run.of(v)) for v in run.variants()}
    primary = variants.get(run.primary, summarize([]))
    out: dict[str, Any] = {
        "localizer": localizer.name,
        "options": {k: (str(v) if isinstance(v, Path) else v) for k, v in (options or {}).items()},
        "dataset": dataset,
        "dataset_name": dataset_name,
        "n_samples": run.n_samples,
        "n_pairs": n_pairs,
        "samples_per_s": n_pairs / run.localize_s if run.localize_s > 0 else None,
        "wall_s": run.wall_s,
        "primary": run.primary,
        "overall": primary["overall"],
        "per_scale": primary["per_scale"],
        "variants": variants,
        "rds_k": RDS_K,
        "ma_thresholds_m": list(MA_THRESHOLDS_M),
    }
    if localizer.name == "osfpi":
        out["weights"] = str(getattr(localizer, "weights", ""))
        out["arch"] = getattr(localizer, "arch", None)
        meta = getattr(localizer, "meta", {}) or {}
        out["weights_meta"] = {k: meta.get(k) for k in ("step", "samples", "elapsed_s") if k in meta}
    return out


def write_records(run: EvalRun, path: Path) -> Path:
    """Every (sample, scale, variant) result as CSV."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["sample", "place", "height", "scale", "side_m", "crop_h", "crop_w", "label_row", "label_col",
                    "variant", "pred_row", "pred_col", "pred_lat", "pred_lon", "error_m", "rds", "confidence",
                    "sigma_m", "time_s"])
        for r in run.records:
            pr = r.pred_rc or (None, None)
            pl = r.pred_latlon or (None, None)
            w.writerow([r.sample, r.place, r.height, r.scale, f"{r.side_m:.3f}", r.crop_hw[0], r.crop_hw[1],
                        f"{r.label_rc[0]:.3f}", f"{r.label_rc[1]:.3f}", r.variant,
                        "" if pr[0] is None else f"{pr[0]:.4f}", "" if pr[1] is None else f"{pr[1]:.4f}",
                        "" if pl[0] is None else f"{pl[0]:.9f}", "" if pl[1] is None else f"{pl[1]:.9f}",
                        f"{r.error_m:.3f}" if math.isfinite(r.error_m) else "inf", f"{r.rds:.6f}",
                        "" if r.confidence is None else f"{r.confidence:.4f}",
                        "" if r.sigma_m is None else f"{r.sigma_m:.3f}", f"{r.time_s:.4f}"])
    return path


def dataset_meta(root: Path) -> dict[str, Any]:
    """Small JSON files at the dataset's top level (e.g. a writer's description), by file name."""
    meta: dict[str, Any] = {}
    for p in sorted(root.glob("*.json")):
        if p.stat().st_size <= 65536:
            try:
                meta[p.name] = json.loads(p.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
    return meta


def running_detail(run: EvalRun) -> str:
    """``running RDS R, median error M m`` of the primary variant over the pairs so far (the progress line)."""
    recs = run.of(run.primary) if run.primary else []
    if not recs:
        return "running RDS -"
    return (f"running RDS {100.0 * float(np.mean([r.rds for r in recs])):.1f}, "
            f"median error {float(np.median([r.error_m for r in recs])):.1f} m")


def evaluate_ul14(root: str | Path, localizer: Localizer, *, uav_footprint_m: float | None = None,
                  limit: int | None = None, name: str | None = None, options: dict[str, Any] | None = None,
                  samples: Sequence | None = None, progress: bool = False) -> tuple[dict[str, Any], EvalRun]:
    """Evaluate ``localizer`` on the UL14-layout folder ``root`` (its ``test`` split); returns (JSON dict, run).

    ``samples`` bypasses the reader (already-read samples of ``root``)."""
    root = Path(root)
    if samples is None:
        from model.data.ul14 import read_ul14_test

        samples = read_ul14_test(root)
    samples = list(samples)
    if not samples:
        raise EvalError(f"{root}: no test samples")
    if limit is not None:
        samples = samples[: int(limit)]
    total = sum(len(s.crops) for s in samples)
    bar = Progress(f"eval {name or root.name} ({localizer.name})", total, "pairs") if progress else None
    run = evaluate_samples(samples, localizer, uav_footprint_m, bar)
    out = result_dict(run, localizer, str(root), name or root.name, options)
    meta = dataset_meta(root)
    if meta:
        out["dataset_meta"] = meta
    return out, run
