"""Accuracy guard of the inference fast paths: a fast path must put the heatmap peak where float32 puts it.

For every (UAV image, satellite crop) pair of a UL14-layout test set, the OS-FPI localizer runs twice on the same
inputs — once on the ``fp32`` path, once on the fast path — and the post-processed peaks (the argmax of the
Hanning-filtered heatmap, :func:`model.postprocess`'s ``peak_rc``) are compared in network pixels (row, col of the
``sat_size`` window). The guard holds when the share of pairs whose peak moved by at most ``tol_px`` (Chebyshev
distance) is at least ``min_share``. The offset-refined positions are compared too and reported beside it
(``refined_*``): the offset head's sub-pixel output adds its own bf16 rounding on top of a 1-px peak move.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..localizers.osfpi import OsfpiLocalizer
from ..preprocess import UavView
from .ul14_eval import EvalError, crop_georef, crop_window, read_rgb


@dataclass(frozen=True)
class GuardResult:
    dataset: str
    fast_path: str
    pairs: int
    within_tol: int
    share_within_tol: float
    max_deviation_px: float
    tol_px: float
    min_share: float
    fp32_ms: float
    fast_ms: float
    refined_share_within_tol: float = float("nan")
    refined_max_deviation_px: float = float("nan")

    @property
    def holds(self) -> bool:
        return self.pairs > 0 and self.share_within_tol >= self.min_share

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "holds": self.holds}


def _positions_px(loc: OsfpiLocalizer, view: UavView, window) -> np.ndarray:
    """Post-processed positions in network pixels of the satellite input (``net_sat_px``): row 0 the peak
    (``no_offset``), row 1 the offset-refined position when the network has an offset head (NaN where a variant gave no fix)."""
    variants = loc.localize_variants(view, window)
    scale = window.size_px / loc.net_sat_px(view, window)
    rows = []
    for name in ("no_offset", "offset"):
        if name in variants:
            f = variants[name]
            rows.append((np.nan, np.nan) if f is None else (f.row / scale - 0.5, f.col / scale - 0.5))
    return np.array(rows, float)


def check_fast_path(root: str | Path, fast_path: str, **kwargs: Any) -> GuardResult:
    """Compare ``fast_path`` with ``fp32`` on the UL14-layout test set at ``root`` (see :func:`check_fast_paths`)."""
    return check_fast_paths(root, [fast_path], **kwargs)[0]


def check_fast_paths(root: str | Path, fast_paths: Sequence[str], *, weights: str | None = None,
                     limit: int | None = None, tol_px: float = 1.0, min_share: float = 0.99,
                     samples: Sequence | None = None) -> list[GuardResult]:
    """Compare each of ``fast_paths`` with ``fp32`` on the UL14-layout test set at ``root`` (first ``limit`` UAV
    images), one float32 reference per pair."""
    root = Path(root)
    if samples is None:
        from model.data.ul14 import read_ul14_test

        samples = read_ul14_test(root)
    samples = list(samples)[: limit] if limit is not None else list(samples)
    if not samples:
        raise EvalError(f"{root}: no test samples for the accuracy guard")
    ref = OsfpiLocalizer(weights=weights, path="fp32")
    fast = [OsfpiLocalizer(weights=weights, path=p) for p in fast_paths]
    devs: list[list[float]] = [[] for _ in fast]
    t_ref = 0.0
    t_fast = [0.0] * len(fast)
    for sample in samples:
        view = UavView(image=read_rgb(sample.uav_path), footprint_m=float("nan"))
        for crop in sample.crops:
            _, side_m, _, _ = crop_georef(crop)
            window = crop_window(crop, read_rgb(crop.path), ref.window_px(side_m))
            t0 = time.perf_counter()
            a = _positions_px(ref, view, window)
            t_ref += time.perf_counter() - t0
            for k, loc in enumerate(fast):
                t1 = time.perf_counter()
                b = _positions_px(loc, view, window)
                t_fast[k] += time.perf_counter() - t1
                dev = np.abs(a - b).max(axis=1) if a.shape == b.shape else np.full(len(a), np.inf)
                dev[np.isnan(dev)] = np.where(np.isnan(a).any(axis=1) & np.isnan(b).any(axis=1), 0.0, np.inf)[
                    np.isnan(dev)]  # both without a fix: equal; one without: a deviation
                devs[k].append(dev)
    out = []
    for k, loc in enumerate(fast):
        d = np.array(devs[k])  # pairs x refinements
        n = len(d)
        within = int(np.sum(d[:, 0] <= tol_px))
        refined = d[:, -1]
        out.append(GuardResult(dataset=str(root), fast_path=loc.path, pairs=n, within_tol=within,
                               share_within_tol=within / n, max_deviation_px=float(d[:, 0].max()),
                               tol_px=float(tol_px), min_share=float(min_share), fp32_ms=1e3 * t_ref / n,
                               fast_ms=1e3 * t_fast[k] / n,
                               refined_share_within_tol=float(np.mean(refined <= tol_px)),
                               refined_max_deviation_px=float(refined.max())))
    return out
