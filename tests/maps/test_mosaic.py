from __future__ import annotations

import numpy as np
import pytest
from pyproj import Transformer

from maps import MapOpenError, Mosaic, WindowError, WindowOutsideMapError
from tests.conftest import ORIGIN_E, ORIGIN_N, UTM17_EPSG, write_geotiff

TO_LATLON = Transformer.from_crs(f"EPSG:{UTM17_EPSG}", "EPSG:4326", always_xy=True)


def utm_to_latlon(e: float, n: float) -> tuple[float, float]:
    lon, lat = TO_LATLON.transform(e, n)
    return lat, lon


def test_round_trip_pixel_latlon_pixel(textured_map):
    with Mosaic(textured_map) as mosaic:
        lat, lon = utm_to_latlon(ORIGIN_E + 100, ORIGIN_N - 100)
        win = mosaic.crop(lat, lon, side_m=80.0, out_px=160)
        assert win.image.shape == (160, 160, 3) and win.valid.all()
        for row, col in [(0.5, 0.5), (80.0, 80.0), (12.3, 140.7), (159.5, 3.25)]:
            la, lo = win.pixel_to_latlon(row, col)
            r2, c2 = win.latlon_to_pixel(la, lo)
            assert abs(r2 - row) < 0.5 and abs(c2 - col) < 0.5
        # the window centre is the requested position
        assert win.latlon_to_pixel(lat, lon) == pytest.approx((80.0, 80.0), abs=1e-6)


def test_window_content_matches_the_map_geometry(tmp_path):
    """A bright square placed at a known UTM position appears where the georeference says (row down = south)."""
    img = np.zeros((400, 400, 3), np.uint8)
    # square of 10 x 10 m whose NW corner is 30 m east, 60 m south of the map's NW corner
    img[120:140, 60:80] = 255
    path = write_geotiff(tmp_path / "marks.tif", img, ORIGIN_E, ORIGIN_N, 0.5, UTM17_EPSG)
    sq_lat, sq_lon = utm_to_latlon(ORIGIN_E + 35, ORIGIN_N - 65)  # the square's centre
    with Mosaic(path) as mosaic:
        lat, lon = utm_to_latlon(ORIGIN_E + 100, ORIGIN_N - 100)
        win = mosaic.crop(lat, lon, side_m=160.0, out_px=320)
        bright = np.argwhere(win.image[..., 0] > 128)
        r, c = bright.mean(axis=0) + 0.5
        er, ec = win.latlon_to_pixel(sq_lat, sq_lon)
        # window north-up in true north; UTM grid convergence here is ~1.5 deg, which over 65 m is < 2 m (4 px)
        assert abs(r - er) < 1.0 and abs(c - ec) < 1.0
        assert r < 160 and c < 160  # north-west of the window centre


def test_window_over_the_edge_is_filled_with_a_mask(textured_map):
    with Mosaic(textured_map) as mosaic:
        lat, lon = utm_to_latlon(ORIGIN_E + 10, ORIGIN_N - 100)  # 10 m inside the west edge
        win = mosaic.crop(lat, lon, side_m=60.0, out_px=120)  # so its west 20 m (40 px) lie off the map
        assert win.valid_fraction == pytest.approx(40 / 60, abs=0.03)
        assert not win.valid[:, :36].any() and win.valid[:, 44:].all()
        assert (win.image[~win.valid] == 0).all()


def test_window_fully_outside_raises(textured_map):
    with Mosaic(textured_map) as mosaic:
        lat, lon = utm_to_latlon(ORIGIN_E - 500, ORIGIN_N + 500)
        with pytest.raises(WindowOutsideMapError, match="outside"):
            mosaic.crop(lat, lon, side_m=50.0, out_px=64)


def test_nodata_mask_is_honoured(tmp_path):
    img = np.full((200, 200, 3), 120, np.uint8)
    mask = np.ones((200, 200), np.uint8)
    mask[:, 100:] = 0
    path = write_geotiff(tmp_path / "half.tif", img, ORIGIN_E, ORIGIN_N, 0.5, UTM17_EPSG, mask=mask)
    with Mosaic(path) as mosaic:
        lat, lon = utm_to_latlon(ORIGIN_E + 50, ORIGIN_N - 50)
        win = mosaic.crop(lat, lon, side_m=40.0, out_px=80)
        assert win.valid_fraction == pytest.approx(0.5, abs=0.05)
        assert win.valid[:, :30].all() and not win.valid[:, -30:].any()


def test_bad_inputs_give_specific_errors(tmp_path, textured_map):
    with pytest.raises(MapOpenError, match="missing.tif: map file does not exist"):
        Mosaic(tmp_path / "missing.tif")
    junk = tmp_path / "junk.tif"
    junk.write_bytes(b"not a tiff")
    with pytest.raises(MapOpenError, match="junk.tif"):
        Mosaic(junk)
    with Mosaic(textured_map) as mosaic:
        lat, lon = mosaic.center_latlon_deg
        with pytest.raises(WindowError, match="side"):
            mosaic.crop(lat, lon, side_m=-1, out_px=64)
        with pytest.raises(WindowError, match="size"):
            mosaic.crop(lat, lon, side_m=50, out_px=1)


def test_a_map_with_unmarked_black_corners_warns_and_a_masked_one_does_not(tmp_path, caplog):
    import logging

    from maps import Mosaic
    from tests.conftest import ORIGIN_E, ORIGIN_N, UTM17_EPSG, texture, write_geotiff

    image = texture(200, 200, seed=5)
    image[:, :60] = 0  # the left 30 %: what a reprojection leaves where there is no source
    bare = write_geotiff(tmp_path / "bare.tif", image, ORIGIN_E, ORIGIN_N, 0.5, UTM17_EPSG)
    mask = np.ones((200, 200), np.uint8)
    mask[:, :60] = 0
    masked = write_geotiff(tmp_path / "masked.tif", image, ORIGIN_E, ORIGIN_N, 0.5, UTM17_EPSG, mask=mask)
    with caplog.at_level(logging.WARNING, logger="maps.mosaic"):
        Mosaic(bare).close()
    assert "no nodata value and no mask, but 30 % of the map is pure black" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="maps.mosaic"):
        Mosaic(masked).close()
        Mosaic(write_geotiff(tmp_path / "plain.tif", texture(200, 200, seed=5), ORIGIN_E, ORIGIN_N, 0.5,
                             UTM17_EPSG)).close()
    assert "pure black" not in caplog.text
