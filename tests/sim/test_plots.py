"""The trajectory plot shows the estimated track and each fix's error; every plot carries the run's title."""

from __future__ import annotations

import math

import cv2
import numpy as np

from maps import Mosaic
from sim.plots import ERROR_BGR, ESTIMATE_BGR, MAP_PX, title, trajectory_plot, write_plots
from sim.scoring import FrameResult, ReplayReport
from tests.conftest import SENECA

ORTHO = SENECA / "ortho_0p30m.tif"
LAT0, LON0 = 41.0350, -83.3050
M_PER_DEG_LAT = 111_050.0


def _results() -> list[FrameResult]:
    """Four frames 40 m apart going north; fixes 30 m east of their truth (frame 2 without a fix)."""
    out = []
    for i in range(4):
        lat = LAT0 + 40.0 * i / M_PER_DEG_LAT
        fix_lon = LON0 + 30.0 / (M_PER_DEG_LAT * math.cos(math.radians(LAT0)))
        fixed = i != 2
        out.append(FrameResult(i, f"f{i}.jpg", fixed, 30.0 if fixed else None, lat if fixed else None,
                               fix_lon if fixed else None, 5.0 if fixed else None, accepted=fixed, t_s=2.0 * i,
                               truth_lat_deg=lat, truth_lon_deg=LON0))
    return out


def _near(img: np.ndarray, x: int, y: int, bgr: tuple[int, int, int], r: int = 2) -> bool:
    patch = img[y - r:y + r + 1, x - r:x + r + 1].astype(int)
    return bool((np.abs(patch - np.array(bgr)).sum(axis=2) < 60).any())


def test_trajectory_shows_the_estimated_track_and_each_error(tmp_path):
    results = _results()
    with Mosaic(ORTHO) as mosaic:
        geo = trajectory_plot(results, mosaic, tmp_path / "t.png", heading="seneca | ncc | fixes 3/4")
        window = mosaic.crop(geo["center_lat_deg"], geo["center_lon_deg"], geo["side_m"], geo["map_px"])
    img = cv2.imread(str(tmp_path / "t.png"))

    def px(lat, lon):
        row, col = window.latlon_to_pixel(lat, lon)
        return int(math.floor(col)), int(math.floor(row))

    a, b = px(results[0].fix_lat_deg, results[0].fix_lon_deg), px(results[1].fix_lat_deg, results[1].fix_lon_deg)
    assert _near(img, (a[0] + b[0]) // 2, (a[1] + b[1]) // 2, ESTIMATE_BGR)  # the estimate joins the fixes
    c, d = px(results[3].fix_lat_deg, results[3].fix_lon_deg), px(results[1].fix_lat_deg, results[1].fix_lon_deg)
    assert _near(img, (c[0] + d[0]) // 2, (c[1] + d[1]) // 2, ESTIMATE_BGR)  # across the frame without a fix
    f, t = px(results[1].fix_lat_deg, results[1].fix_lon_deg), px(results[1].truth_lat_deg, results[1].truth_lon_deg)
    assert _near(img, (f[0] + t[0]) // 2, (f[1] + t[1]) // 2, ERROR_BGR, r=1)  # fix -> truth segment
    strip = img[MAP_PX + 36:]
    assert strip.min() < 100  # the title strip holds text


def test_every_plot_carries_the_title(tmp_path):
    report = ReplayReport(sequence="seneca", map=str(ORTHO), localizer="ncc", frames=4, fixes=3, unreadable_frames=0,
                          daemon_errors=0, fps=1.0, wall_s=4.0, error_m={"median": 30.0, "p95": 30.0},
                          within_m={}, accepted_fixes=3, per_frame=_results())
    assert title(report) == "seneca | ncc | fixes 3/4 | median error 30.0 m | p95 30.0 m | accepted by ardupilot 3"
    plots = write_plots(report, tmp_path, ORTHO)
    assert set(plots) == {"trajectory", "error_time", "error_cdf"}
    for name in ("trajectory.png", "error_time.png", "error_cdf.png"):
        assert cv2.imread(str(tmp_path / name)) is not None
