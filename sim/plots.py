"""PNG plots of a replay, drawn with OpenCV (no plotting library), written beside ``report.json``; each carries a
title line with the sequence, the localizer and the key numbers (:func:`title`).

- ``trajectory.png``: the ground truth (magenta line, :data:`TRUTH_BGR`), the estimated track (the positions sent,
  joined in time order, :data:`ESTIMATE_BGR`), the fixes (dots: accepted by the autopilot :data:`ACCEPTED_BGR`,
  refused :data:`REFUSED_BGR`) and each fix's error (a thin segment from the fix to its frame's truth,
  :data:`ERROR_BGR`) over the map. The map part is the first ``map_px`` rows: a north-up :meth:`maps.Mosaic.crop`
  of ``side_m`` metres centred on WGS84 (``center_lat_deg``, ``center_lon_deg``), recorded in the report's
  ``plots.trajectory``, so any point can be placed on it: a point ``north_m`` / ``east_m`` from the centre lies in
  pixel row ``floor(map_px / 2 - north_m / gsd)``, column ``floor(map_px / 2 + east_m / gsd)``,
  ``gsd = side_m / map_px``; a legend strip and the title strip follow.
- ``error_time.png``: each fix's error (m) against sequence time (s), over the reported 1-sigma (dark band) and
  2-sigma (light band) of that fix; frames without a fix are ticks on the time axis.
- ``error_cdf.png``: the share of fixes (and of all frames) with error <= x, via
  :func:`navsvc.evaluation.plots.line_chart`.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from maps import MapError, Mosaic
from navsvc.evaluation.plots import FONT, line_chart

from .scoring import FrameResult, ReplayReport

log = logging.getLogger(__name__)

TRUTH_BGR = (255, 0, 255)
ESTIMATE_BGR = (40, 170, 0)
ACCEPTED_BGR = (230, 160, 0)
REFUSED_BGR = (0, 140, 255)
ERROR_BGR = (0, 0, 210)
MAP_PX = 800
LEGEND_PX = 36
TITLE_PX = 28
MIN_SIDE_M = 100.0
MAX_FIX_OFFSET_M = 500.0  # fixes further than this from their truth do not widen the map


def _write(path: Path, image: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):
        raise OSError(f"cannot write {path}")
    return path


def title(report: ReplayReport) -> str:
    """``SEQUENCE | LOCALIZER | fixes F/N | median M m | p95 P m | accepted A`` (ASCII: OpenCV's fonts)."""
    def m(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f} m"

    return (f"{report.sequence} | {report.localizer} | fixes {report.fixes}/{report.frames} | median error "
            f"{m(report.error_m.get('median'))} | p95 {m(report.error_m.get('p95'))} | accepted by {report.autopilot} "
            f"{report.accepted_fixes}")


def _fit(text: str, width_px: int, scale: float = 0.5) -> str:
    """``text`` cut (with ``...``) to fit ``width_px`` in :data:`FONT` at ``scale``."""
    while text and cv2.getTextSize(text, FONT, scale, 1)[0][0] > width_px:
        text = text[:-4] + "..."
    return text


def trajectory_plot(results: Sequence[FrameResult], mosaic: Mosaic, path: Path, map_px: int = MAP_PX,
                    heading: str = "") -> dict:
    """Draw truth, estimated track, fixes and their errors over a north-up crop of ``mosaic``, ``heading`` in the
    title strip; returns the crop's georeference for the report."""
    truth = [(r.truth_lat_deg, r.truth_lon_deg) for r in results if r.truth_lat_deg is not None]
    if not truth:
        raise ValueError("no ground truth to plot")
    t_e, t_n = (np.asarray(v, float) for v in mosaic.frame.to_enu(*map(np.array, zip(*truth))))
    pts_e, pts_n = list(t_e), list(t_n)
    for r in results:
        if r.fixed and r.error_m is not None and r.error_m <= MAX_FIX_OFFSET_M:
            e, n = mosaic.frame.to_enu(r.fix_lat_deg, r.fix_lon_deg)
            pts_e.append(float(e))
            pts_n.append(float(n))
    ce, cn = (min(pts_e) + max(pts_e)) / 2, (min(pts_n) + max(pts_n)) / 2
    side_m = max(MIN_SIDE_M, 1.15 * max(max(pts_e) - min(pts_e), max(pts_n) - min(pts_n)) + 40.0)
    lat_c, lon_c = (float(v) for v in mosaic.frame.to_latlon(ce, cn))
    window = mosaic.crop(lat_c, lon_c, side_m, map_px)
    img = np.full((map_px + LEGEND_PX + TITLE_PX, map_px, 3), 255, np.uint8)
    img[:map_px] = cv2.cvtColor(window.image, cv2.COLOR_RGB2BGR)

    def px(lat: float, lon: float) -> tuple[int, int]:
        row, col = window.latlon_to_pixel(lat, lon)  # pixel corners at integers: pixel (r, c) spans [r, r + 1)
        return int(math.floor(col)), int(math.floor(row))  # the OpenCV point (x, y) of the pixel holding it

    fixes = [r for r in results if r.fixed and r.fix_lat_deg is not None and r.fix_lon_deg is not None]
    for r in fixes:  # each fix's error: fix -> its frame's truth
        if r.truth_lat_deg is not None:
            cv2.line(img, px(r.fix_lat_deg, r.fix_lon_deg), px(r.truth_lat_deg, r.truth_lon_deg), ERROR_BGR, 1,
                     cv2.LINE_AA)
    if len(fixes) > 1:
        estimate = np.array([px(r.fix_lat_deg, r.fix_lon_deg) for r in sorted(fixes, key=lambda r: r.t_s)], np.int32)
        cv2.polylines(img, [estimate], False, ESTIMATE_BGR, 2, cv2.LINE_AA)
    for r in fixes:
        cv2.circle(img, px(r.fix_lat_deg, r.fix_lon_deg), 4, ACCEPTED_BGR if r.accepted else REFUSED_BGR, -1,
                   cv2.LINE_AA)
    track = np.array([px(lat, lon) for lat, lon in truth], np.int32)
    cv2.polylines(img, [track], False, TRUTH_BGR, 3, cv2.LINE_8)
    y = map_px + 24
    legend = ((10, TRUTH_BGR, "truth", False), (90, ESTIMATE_BGR, "estimate", False),
              (190, ACCEPTED_BGR, "fix (accepted)", True), (340, REFUSED_BGR, "fix (refused)", True),
              (480, ERROR_BGR, "error", False))
    for x, colour, label, dot in legend:
        if dot:
            cv2.circle(img, (x + 8, y - 5), 5, colour, -1, cv2.LINE_AA)
        else:
            cv2.line(img, (x, y - 5), (x + 18, y - 5), colour, 1 if colour == ERROR_BGR else 3)
        cv2.putText(img, label, (x + 24, y), FONT, 0.5, (30, 30, 30), 1, cv2.LINE_AA)
    cv2.putText(img, f"{side_m:.0f} m across, north up", (map_px - 200, y), FONT, 0.45, (30, 30, 30), 1, cv2.LINE_AA)
    if heading:
        cv2.putText(img, _fit(heading, map_px - 20), (10, map_px + LEGEND_PX + 18), FONT, 0.5, (0, 0, 0), 1,
                    cv2.LINE_AA)
    _write(path, img)
    return {"file": path.name, "center_lat_deg": lat_c, "center_lon_deg": lon_c, "side_m": side_m, "map_px": map_px,
            "north_up": True}


def _ticks(lo: float, hi: float, n: int = 6) -> list[float]:
    raw = (hi - lo) / n if hi > lo else 1.0
    mag = 10 ** math.floor(math.log10(raw))
    step = next(k * mag for k in (1, 2, 2.5, 5, 10) if k * mag >= raw)
    return [i * step for i in range(math.ceil(lo / step), math.floor(hi / step) + 1)]


def error_time_plot(results: Sequence[FrameResult], path: Path, size: tuple[int, int] = (900, 500),
                    heading: str = "") -> Path:
    """Error of each fix against time over its reported 1- and 2-sigma bands, ``heading`` above."""
    w, h = size
    left, right, top, bottom = 70, 20, 60, 50
    img = np.full((h, w, 3), 255, np.uint8)
    fixed = [r for r in results if r.fixed and r.error_m is not None]
    t0 = min((r.t_s for r in results), default=0.0)
    t1 = max((r.t_s for r in results), default=1.0)
    t1 = t1 if t1 > t0 else t0 + 1.0
    ymax = max([1.0] + [r.error_m for r in fixed] + [2 * r.sigma_m for r in fixed if r.sigma_m]) * 1.05

    def px(t: float, y: float) -> tuple[int, int]:
        return (int(round(left + (t - t0) / (t1 - t0) * (w - left - right))),
                int(round(h - bottom - min(y, ymax) / ymax * (h - top - bottom))))

    with_sigma = [r for r in fixed if r.sigma_m is not None and math.isfinite(r.sigma_m)]
    for k, colour in ((2, (250, 230, 215)), (1, (235, 200, 170))):
        for a, b in zip(with_sigma, with_sigma[1:]):
            poly = np.array([px(a.t_s, 0), px(a.t_s, k * a.sigma_m), px(b.t_s, k * b.sigma_m), px(b.t_s, 0)], np.int32)
            cv2.fillConvexPoly(img, poly, colour)
        if len(with_sigma) == 1:
            r = with_sigma[0]
            cv2.line(img, px(r.t_s, 0), px(r.t_s, k * r.sigma_m), colour, 3)
    for v in _ticks(0.0, ymax):
        a, b = px(t0, v), px(t1, v)
        cv2.line(img, a, b, (225, 225, 225), 1)
        cv2.putText(img, f"{v:g}", (5, a[1] + 5), FONT, 0.45, (60, 60, 60), 1, cv2.LINE_AA)
    for v in _ticks(t0, t1):
        a = px(v, 0)
        cv2.line(img, a, (a[0], a[1] + 5), (60, 60, 60), 1)
        cv2.putText(img, f"{v:g}", (a[0] - 10, a[1] + 22), FONT, 0.45, (60, 60, 60), 1, cv2.LINE_AA)
    cv2.rectangle(img, px(t0, ymax), px(t1, 0), (60, 60, 60), 1)
    for r in results:
        if not r.fixed:
            a = px(r.t_s, 0)
            cv2.line(img, (a[0], a[1] - 6), (a[0], a[1]), (0, 0, 200), 1)
    for r in fixed:
        cv2.circle(img, px(r.t_s, r.error_m), 3, (40, 40, 40), -1, cv2.LINE_AA)
    if heading:
        cv2.putText(img, _fit(heading, w - left - right), (left, 20), FONT, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "error (m, dots) vs time (s); bands: reported 1-sigma (dark), 2-sigma (light); red ticks: no fix",
                (left, 45), FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return _write(path, img)


def error_cdf_plot(results: Sequence[FrameResult], path: Path, heading: str = "") -> Path:
    """Share of fixes, and of all frames, with error <= x metres; ``heading`` in the title."""
    errors = sorted(r.error_m for r in results if r.fixed and r.error_m is not None)
    n_fix, n = len(errors), len(results)
    of_fixes = [(0.0, 0.0)] + [(e, 100.0 * (i + 1) / n_fix) for i, e in enumerate(errors)]
    of_frames = [(0.0, 0.0)] + [(e, 100.0 * (i + 1) / n) for i, e in enumerate(errors)] if n else []
    return line_chart({"of fixes": of_fixes, "of all frames": of_frames}, path,
                      title=f"error CDF: {heading}" if heading else "error CDF",
                      xlabel="horizontal error (m)", ylabel="share (%)", ylim=(0.0, 100.0),
                      hlines={"50 %": 50.0, "95 %": 95.0})


def write_plots(report: ReplayReport, folder: str | Path, map_path: str | Path) -> dict:
    """The three plots into ``folder``; returns what goes into the report's ``plots`` (file names and the
    trajectory's georeference). A trajectory that cannot be drawn is logged and left out."""
    folder = Path(folder)
    heading = title(report)
    plots: dict = {}
    try:
        with Mosaic(map_path) as mosaic:
            plots["trajectory"] = trajectory_plot(report.per_frame, mosaic, folder / "trajectory.png",
                                                  heading=heading)
    except (MapError, ValueError) as exc:
        log.warning("trajectory plot not drawn: %s", exc)
    plots["error_time"] = {"file": error_time_plot(report.per_frame, folder / "error_time.png", heading=heading).name}
    plots["error_cdf"] = {"file": error_cdf_plot(report.per_frame, folder / "error_cdf.png", heading=heading).name}
    return plots
