"""Line charts drawn with OpenCV (no plotting library): RDS and MA@10 per scale, learning curves."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

# BGR, colour-blind-friendly (Okabe-Ito)
PALETTE = [(178, 114, 0), (0, 94, 213), (115, 158, 0), (167, 121, 204), (0, 159, 230), (66, 228, 240),
           (0, 0, 0)]
FONT = cv2.FONT_HERSHEY_SIMPLEX


def _nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        hi = lo + 1.0
    raw = (hi - lo) / n
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    start = math.ceil(lo / step) * step
    return [start + i * step for i in range(int((hi - start) / step + 1e-9) + 1)]


def _fmt(v: float) -> str:
    return f"{v:.0f}" if abs(v - round(v)) < 1e-9 else f"{v:g}"


#: marker shapes of :func:`line_chart`'s ``markers`` (index -> name)
MARKERS = ("circle", "square", "triangle", "diamond", "cross")


def _marker(img: np.ndarray, p: tuple[int, int], shape: int, colour: tuple[int, int, int], r: int = 5) -> None:
    x, y = p
    name = MARKERS[shape % len(MARKERS)]
    if name == "circle":
        cv2.circle(img, p, r - 1, colour, -1, cv2.LINE_AA)
    elif name == "cross":
        cv2.line(img, (x - r, y - r), (x + r, y + r), colour, 2, cv2.LINE_AA)
        cv2.line(img, (x - r, y + r), (x + r, y - r), colour, 2, cv2.LINE_AA)
    else:
        poly = {"square": [(-r, -r), (r, -r), (r, r), (-r, r)], "triangle": [(0, -r - 1), (r + 1, r), (-r - 1, r)],
                "diamond": [(0, -r - 1), (r + 1, 0), (0, r + 1), (-r - 1, 0)]}[name]
        cv2.fillPoly(img, [np.array([(x + u, y + v) for u, v in poly], np.int32)], colour, cv2.LINE_AA)


def line_chart(series: dict[str, Sequence[tuple[float, float]]], path: str | Path, *, title: str,
               xlabel: str, ylabel: str, ylim: tuple[float, float] | None = None,
               hlines: dict[str, float] | None = None, xticks: Sequence[float] | None = None,
               size: tuple[int, int] = (900, 540), markers: dict[str, Sequence[int]] | None = None,
               marker_legend: dict[str, int] | None = None,
               vlines: Sequence[tuple[float, str, int]] | None = None) -> Path:
    """Write a PNG line chart of ``series`` ({label: [(x, y), ...]}); ``hlines`` are labelled dashed references.

    ``markers`` gives a series a marker shape per point (an index into :data:`MARKERS`; default circles),
    ``marker_legend`` explains the shapes ({label: shape}) under the series legend, and ``vlines`` are dashed
    vertical marks ``(x, label, series index)`` in that series' colour, labelled at the top."""
    w, h = size
    left, right, top, bottom = 80, 200, 50, 60
    img = np.full((h, w, 3), 255, np.uint8)
    pts = [p for s in series.values() for p in s if p[1] is not None and math.isfinite(p[1])]
    xs = [p[0] for p in pts] or [0.0, 1.0]
    ys = [p[1] for p in pts] + list((hlines or {}).values())
    x0, x1 = min(xs), max(xs)
    if x1 <= x0:
        x0, x1 = x0 - 0.5, x1 + 0.5
    y0, y1 = ylim if ylim else (min(ys + [0.0]), max(ys + [1.0]) * 1.05)

    def px(x: float, y: float) -> tuple[int, int]:
        u = left + (x - x0) / (x1 - x0) * (w - left - right)
        v = h - bottom - (y - y0) / (y1 - y0) * (h - top - bottom)
        return int(round(u)), int(round(v))

    for t in _nice_ticks(y0, y1):
        a, b = px(x0, t), px(x1, t)
        cv2.line(img, a, b, (230, 230, 230), 1)
        cv2.putText(img, _fmt(t), (left - 8 - 9 * len(_fmt(t)), a[1] + 5), FONT, 0.45, (60, 60, 60), 1, cv2.LINE_AA)
    for t in (xticks if xticks is not None else _nice_ticks(x0, x1, 8)):
        a = px(t, y0)
        cv2.line(img, a, (a[0], a[1] + 5), (60, 60, 60), 1)
        cv2.putText(img, _fmt(t), (a[0] - 4 * len(_fmt(t)), a[1] + 22), FONT, 0.45, (60, 60, 60), 1, cv2.LINE_AA)
    cv2.rectangle(img, px(x0, y1), px(x1, y0), (60, 60, 60), 1)
    legend_y = top + 10
    for i, (label, value) in enumerate((hlines or {}).items()):
        a, b = px(x0, value), px(x1, value)
        for u in range(a[0], b[0], 12):
            cv2.line(img, (u, a[1]), (min(u + 6, b[0]), a[1]), (120, 120, 120), 1, cv2.LINE_AA)
        cv2.putText(img, label, (w - right + 10, a[1] + 4), FONT, 0.42, (120, 120, 120), 1, cv2.LINE_AA)
    for x, label, si in vlines or ():
        colour = PALETTE[si % len(PALETTE)]
        a, b = px(x, y0), px(x, y1)
        for v in range(b[1], a[1], 10):
            cv2.line(img, (a[0], v), (a[0], min(v + 5, a[1])), colour, 1, cv2.LINE_AA)
        cv2.putText(img, label, (a[0] + 3, b[1] + 14 + 14 * (si % 3)), FONT, 0.4, colour, 1, cv2.LINE_AA)
    for i, (label, s) in enumerate(series.items()):
        colour = PALETTE[i % len(PALETTE)]
        shapes = list((markers or {}).get(label) or [0] * len(s))
        good = [(px(x, y), m) for (x, y), m in zip(s, shapes) if y is not None and math.isfinite(y)]
        if len(good) > 1:
            cv2.polylines(img, [np.array([p for p, _ in good], np.int32)], False, colour, 2, cv2.LINE_AA)
        for p, m in good:
            _marker(img, p, m, colour)
        cv2.line(img, (w - right + 10, legend_y + 22 * i), (w - right + 35, legend_y + 22 * i), colour, 2)
        cv2.putText(img, label[:22], (w - right + 40, legend_y + 22 * i + 5), FONT, 0.45, (30, 30, 30), 1,
                    cv2.LINE_AA)
    for j, (label, m) in enumerate((marker_legend or {}).items()):
        yy = legend_y + 22 * (len(series) + j) + 10
        _marker(img, (w - right + 22, yy), m, (60, 60, 60))
        cv2.putText(img, label[:26], (w - right + 40, yy + 5), FONT, 0.42, (30, 30, 30), 1, cv2.LINE_AA)
    scale = 0.6 if cv2.getTextSize(title, FONT, 0.6, 1)[0][0] <= w - left - 10 else 0.45  # a long title: smaller
    while cv2.getTextSize(title, FONT, scale, 1)[0][0] > w - left - 10 and len(title) > 4:
        title = title[:-4] + "..."
    cv2.putText(img, title, (left, 30), FONT, scale, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, xlabel, ((left + w - right) // 2 - 4 * len(xlabel), h - 15), FONT, 0.5, (0, 0, 0), 1,
                cv2.LINE_AA)
    label_img = np.full((20, 9 * len(ylabel) + 10, 3), 255, np.uint8)
    cv2.putText(label_img, ylabel, (4, 15), FONT, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    rot = cv2.rotate(label_img, cv2.ROTATE_90_COUNTERCLOCKWISE)
    yy = max(0, (top + h - bottom) // 2 - rot.shape[0] // 2)
    hh = min(rot.shape[0], h - yy)
    img[yy:yy + hh, 5:5 + rot.shape[1]] = rot[:hh]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"cannot write {path}")
    return path


def per_scale_plots(res: dict[str, Any], out_dir: str | Path) -> list[Path]:
    """``rds_per_scale.png`` and ``ma10_per_scale.png`` (one line per variant) for an eval result."""
    from .report import variant_label

    out_dir = Path(out_dir)
    rds_series, ma_series = {}, {}
    for name, summary in res["variants"].items():
        label = variant_label(res["localizer"], name)
        rds_series[label] = [(s["scale"], s["rds"]) for s in summary["per_scale"]]
        ma_series[label] = [(s["scale"], s["ma"]["10"]) for s in summary["per_scale"]]
    scales = [s["scale"] for s in res["per_scale"]]
    where = f"{res['localizer']} on {res['dataset_name']}"
    return [
        line_chart(rds_series, out_dir / "rds_per_scale.png", title=f"RDS per scale: {where}",
                   xlabel="scale (crop index)", ylabel="RDS", ylim=(0, 100), xticks=scales),
        line_chart(ma_series, out_dir / "ma10_per_scale.png", title=f"MA@10m per scale: {where}",
                   xlabel="scale (crop index)", ylabel="MA@10 m (%)", ylim=(0, 100), xticks=scales),
    ]
