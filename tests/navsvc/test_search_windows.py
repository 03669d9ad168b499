"""Search windows that fit the map (navsvc/search.py): side bounds capped at the map's valid extent, windows partly
off the map searched on their valid pixels (and no match placed on invalid ones), a map smaller than the default
window, the window bounds from --set, and the start-up warnings (start position off the map, map smaller than the camera footprint) over a real loopback
UDP link."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from maps import Mosaic, Window
from navsvc.cli import main
from navsvc.config import EstimatorConfig
from navsvc.estimator import Estimator
from navsvc.link import wait_for
from navsvc.localizers import create_localizer
from navsvc.localizers.ncc import NccLocalizer
from navsvc.preprocess import UavView
from navsvc.search import MapExtent, centre_on_map, fit_to_view, map_extent, refusal, side_bounds
from navsvc.telemetry import Telemetry
from tests.conftest import ORIGIN_E, ORIGIN_N, UTM17_EPSG, texture, write_geotiff

from .fault_rig import udp_rig  # noqa: F401  (fixture)

RES_M = 0.5
AGL_M = 30.0  # with a 90 deg HFOV: 60 m of ground across
VIEW_SIDE_M = 60.0


def _map(tmp_path, width_m: float, height_m: float, mask: np.ndarray | None = None, name: str = "map.tif"):
    h, w = int(height_m / RES_M), int(width_m / RES_M)
    return write_geotiff(tmp_path / name, texture(h, w, seed=3), ORIGIN_E, ORIGIN_N, RES_M, UTM17_EPSG, mask=mask)


class _RecordingNcc(NccLocalizer):
    """ncc at the map's resolution, recording the side and valid share of every window it searches."""

    def __init__(self, side_range_m: tuple[float, float] | None = None):
        super().__init__(window_m_per_px=RES_M, threads=1)
        self.window_side_range_m = side_range_m
        self.windows: list[tuple[float, float]] = []

    def localize(self, view, window):
        self.windows.append((window.side_m, window.valid_fraction))
        return super().localize(view, window)


def _fly(mosaic: Mosaic, loc, points_en: list[tuple[float, float]], **cfg):
    """The estimator with the default config (``cfg`` overrides) from the first point's truth over nadir frames cut
    from the map at ENU ``points_en`` 1 s apart; the fixes' errors (m, None for no fix) and the estimator."""
    est = Estimator(mosaic, loc, EstimatorConfig(hfov_deg=90.0, **cfg))
    est.reset(*mosaic.frame.to_latlon(*points_en[0]), 0)
    errors = []
    for k, (e, n) in enumerate(points_en):
        lat, lon = (float(v) for v in mosaic.frame.to_latlon(e, n))
        image = mosaic.crop(lat, lon, VIEW_SIDE_M, 240).image
        out = est.process(image, k * 1_000_000, Telemetry(k * 1_000_000, 0.0, 0.0, 0.0, AGL_M, 200.0))
        errors.append(None if out is None else math.hypot(out.east_m - e, out.north_m - n))
    return errors, est


# -- the geometry on its own ---------------------------------------------------------------------------------------
def test_side_bounds_are_capped_at_the_map_but_not_below_the_localizer_range():
    small = MapExtent(-75.0, -60.0, 75.0, 60.0)
    b = side_bounds(300.0, 600.0, None, small)
    assert (b.lo_m, b.hi_m) == (150.0, 150.0) and b.map_capped and "150 x 120 m" in b.describe()
    b = side_bounds(300.0, 600.0, (180.0, 463.0), small)  # osfpi's trained sides: partly off the map instead
    assert (b.lo_m, b.hi_m) == (180.0, 180.0)
    big = MapExtent(-500.0, -400.0, 500.0, 400.0)
    b = side_bounds(300.0, 600.0, (180.0, 463.0), big)
    assert (b.lo_m, b.hi_m) == (300.0, 463.0) and not b.map_capped
    assert fit_to_view(150.0, 140.0, side_bounds(300.0, 600.0, None, small)) == pytest.approx(175.0)
    assert fit_to_view(300.0, 100.0, b) == 300.0


def test_windows_are_placed_on_the_map_and_refused_only_without_room_for_a_view():
    box = MapExtent(0.0, 0.0, 400.0, 80.0)  # a strip: wider than a 300 m window east-west, narrower north-south
    assert centre_on_map(390.0, 75.0, 300.0, box) == (250.0, 40.0)
    assert centre_on_map(200.0, -500.0, 300.0, box) == (200.0, 40.0)
    # with nodata around the valid box: kept on the prior as far as the raster allows along the wide axis
    padded = MapExtent(0.0, 0.0, 400.0, 80.0, raster_enu_m=(-20.0, -20.0, 420.0, 100.0))
    assert centre_on_map(410.0, 75.0, 300.0, padded) == (270.0, 40.0)
    # 27 % of the window is valid but all of its part on the map is: searched
    assert refusal(80.0 / 300.0, 250.0, 40.0, 300.0, 60.0, box, 0.3) is None
    assert "less than the 60 m view" in refusal(0.03, 250.0, 40.0, 300.0, 60.0, box, 0.3)
    assert "% of the window's part on the map" in refusal(0.05, 250.0, 40.0, 300.0, 60.0, box, 0.3)


def test_the_valid_extent_is_the_box_around_the_valid_pixels(tmp_path):
    mask = np.zeros((400, 400), np.uint8)
    mask[100:300, :120] = 1  # 60 m x 100 m in the west
    with Mosaic(_map(tmp_path, 200.0, 200.0, mask=mask)) as mosaic:
        full = map_extent(mosaic)
        e0, n0, e1, n1 = mosaic.bounds_enu_m
    # the grid is turned ~1.6 deg from true north here (UTM 17N, 2.4 deg west of its meridian): up to ~3 m more
    assert 60.0 <= full.width_m <= 64.0 and 100.0 <= full.height_m <= 104.0
    assert full.east0_m == pytest.approx(e0, abs=3.0) and full.east1_m < e1 - 130.0


def test_sift_places_no_match_on_off_map_pixels(textured_map):
    """The view's centre over a masked patch of the window: sift's keypoints around it still match, but the fix
    would lie on invalid pixels, so there is none; the same window unmasked gives the fix (the control)."""
    loc = create_localizer("sift", window_m_per_px=RES_M)
    with Mosaic(textured_map) as mosaic:
        win = mosaic.crop(*mosaic.center_latlon_deg, 150.0, loc.window_px(150.0))
        lat, lon = win.pixel_to_latlon(180, 190)
        view = UavView(image=mosaic.crop(lat, lon, 50.0, 160).image, footprint_m=50.0)
    fix = loc.localize(view, win)
    assert fix is not None and abs(fix.row - 180) < 1.5 and abs(fix.col - 190) < 1.5
    valid = win.valid.copy()
    valid[165:195, 175:205] = False
    holed = Window(image=win.image, valid=valid, georef=win.georef, center_lat_deg=win.center_lat_deg,
                   center_lon_deg=win.center_lon_deg, side_m=win.side_m)
    assert loc.localize(view, holed) is None


# -- the estimator on small and narrow maps ------------------------------------------------------------------------
@pytest.mark.timeout(60)
def test_a_map_smaller_than_the_default_window_gives_fixes(tmp_path):
    """A 150 m map under the default 300-600 m window bounds: before, every frame was `map_edge` (the window's
    valid share, 25 %, was below min_valid_fraction); now the window is the map's size and every frame is fixed."""
    with Mosaic(_map(tmp_path, 150.0, 150.0)) as mosaic:
        loc = _RecordingNcc()
        errors, est = _fly(mosaic, loc, [(-30.0 + 6.0 * k, 10.0 - 3.0 * k) for k in range(8)])
    assert est.side_hi_m < 160.0 and est.bounds.map_capped
    assert all(e is not None and e < 1.0 for e in errors), errors
    assert all(side < 160.0 and valid > 0.9 for side, valid in loc.windows)


@pytest.mark.timeout(60)
def test_a_window_partly_off_the_map_is_searched(tmp_path):
    """A 400 x 80 m strip: the 300 m window is only 27 % on the map (it was refused below min_valid_fraction 0.3),
    but all of its part on the map is valid and holds the view: searched, and fixed."""
    with Mosaic(_map(tmp_path, 400.0, 80.0)) as mosaic:
        loc = _RecordingNcc()
        errors, est = _fly(mosaic, loc, [(-120.0 + 8.0 * k, 5.0) for k in range(6)])
    assert est.side_lo_m == 300.0
    assert all(e is not None and e < 1.0 for e in errors), errors
    assert loc.windows and all(valid < 0.3 for _, valid in loc.windows)


@pytest.mark.timeout(60)
def test_a_localizer_range_above_the_map_searches_a_window_larger_than_the_map(tmp_path):
    with Mosaic(_map(tmp_path, 150.0, 150.0)) as mosaic:
        loc = _RecordingNcc(side_range_m=(180.0, 463.0))
        errors, _ = _fly(mosaic, loc, [(20.0 - 5.0 * k, -25.0) for k in range(5)])
    assert all(e is not None and e < 1.0 for e in errors), errors
    assert {side for side, _ in loc.windows} == {180.0} and all(valid < 0.75 for _, valid in loc.windows)


def test_run_set_takes_the_window_bounds(capsys):
    rc = main(["run", "--set", "estimator.search_side_m=150", "--set", "estimator.max_search_side_m=200",
               "--print-config"])
    text = capsys.readouterr().out
    assert rc == 0 and "search_side_m = 150.0" in text and "max_search_side_m = 200.0" in text


# -- start-up over a real loopback link ----------------------------------------------------------------------------
def _messages(caplog, needle: str) -> list[str]:
    return [r.getMessage() for r in caplog.records if needle in r.getMessage()]


@pytest.mark.timeout(60)
def test_the_effective_window_bounds_are_logged_at_start(tmp_path, udp_rig, caplog):
    caplog.set_level(logging.INFO, logger="navsvc.daemon")
    udp_rig(_map(tmp_path, 150.0, 150.0))
    capped = _messages(caplog, "search window side")
    assert len(capped) == 1 and "which caps the windows" in capped[0]
    assert any(r.levelno == logging.WARNING for r in caplog.records if "search window side" in r.getMessage())
    caplog.clear()
    udp_rig(_map(tmp_path, 700.0, 700.0, name="big.tif"), search_side_m=250.0, max_search_side_m=400.0)
    assert _messages(caplog, "search window side 250-400 m (configured search_side_m 250, max_search_side_m 400")


@pytest.mark.timeout(60)
def test_a_gnss_start_off_the_map_is_warned_about(tmp_path, udp_rig, caplog):
    caplog.set_level(logging.WARNING, logger="navsvc.daemon")
    rig = udp_rig(_map(tmp_path, 200.0, 200.0))
    rig.ap.heartbeat()
    off = rig.latlon(0.0, 400.0)  # 300 m north of the map's northern edge
    rig.ap.state(1_000_000, gnss=off)
    assert rig.wait_telemetry(1_000_000)
    rig.push(rig.view(), 1_000_000)
    warned = _messages(caplog, "the search starts off the map")
    assert len(warned) == 1 and warned[0].startswith("GNSS start position") and "m outside the map's valid" in warned[0]
    caplog.clear()
    rig.push(rig.view(), 2_000_000)  # once: at the start, not at every frame
    assert not _messages(caplog, "the search starts off the map")


@pytest.mark.timeout(60)
def test_a_configured_start_off_the_map_is_warned_about_at_daemon_start(tmp_path, udp_rig, caplog):
    caplog.set_level(logging.WARNING, logger="navsvc.daemon")
    path = _map(tmp_path, 200.0, 200.0)
    with Mosaic(path) as mosaic:
        lat, lon = (float(v) for v in mosaic.frame.to_latlon(-350.0, 0.0))
    udp_rig(path, init_lat_deg=lat, init_lon_deg=lon)
    warned = _messages(caplog, "the search starts off the map")
    assert len(warned) == 1 and warned[0].startswith("configured start position")
    caplog.clear()
    udp_rig(path, init_lat_deg=lat, init_lon_deg=float(mosaic.center_latlon_deg[1]))  # on the map: the control
    assert not _messages(caplog, "the search starts off the map")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("agl_m, warned", [(150.0, True), (30.0, False)], ids=["footprint-larger", "control"])
def test_a_map_smaller_than_the_footprint_is_warned_about_once_telemetry_arrives(tmp_path, udp_rig, caplog, agl_m,
                                                                                   warned):
    caplog.set_level(logging.WARNING, logger="navsvc.daemon")
    rig = udp_rig(_map(tmp_path, 200.0, 200.0))  # 90 deg HFOV: 300 m across at 150 m, 60 m at 30 m
    rig.ap.heartbeat()
    rig.ap.state(1_000_000, agl_m=agl_m)
    assert rig.wait_telemetry(1_000_000)  # no frame needed
    needle = "smaller than the camera's footprint"
    if warned:
        assert wait_for(lambda: _messages(caplog, needle), 3.0)
        rig.ap.state(2_000_000, agl_m=agl_m)
        assert rig.wait_telemetry(2_000_000) and len(_messages(caplog, needle)) == 1
        assert "(300 m across)" in _messages(caplog, needle)[0]
    else:
        assert not _messages(caplog, needle)
