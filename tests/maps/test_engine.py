"""The map engine's geometry in several CRSs, rotation, mosaics, overviews, cache, threads, errors."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
import rasterio
from rasterio.vrt import WarpedVRT

from maps import MapError, MapOpenError, Mosaic, WindowOutsideMapError, open_mosaic
from maps.build import build_overviews
from tests.maps.helpers import GEOD, LAT0, LON0, blob_centroid, expected_window_px, offset_latlon, write_map

CRSS = [32632, 3857, 2056, 4326]


@pytest.mark.parametrize("epsg", CRSS)
def test_known_ground_point_lands_on_the_expected_pixel(tmp_path, epsg):
    """Markers 40 m north, 55 m east and 30 m south-west of the window centre appear where geodesy alone
    (azimuth and distance on the ellipsoid) puts them: north-up, metric, within 0.5 px."""
    c_lat, c_lon = offset_latlon(LAT0, LON0, 20.0, -10.0)  # off the mosaic centre
    pts = [offset_latlon(c_lat, c_lon, 0, 40), offset_latlon(c_lat, c_lon, 55, 0), offset_latlon(c_lat, c_lon, -21, -21)]
    path = write_map(tmp_path / f"m{epsg}.tif", epsg, blobs=pts)
    with Mosaic(path) as mosaic:
        win = mosaic.crop(c_lat, c_lon, side_m=150.0, out_px=300)
        assert win.valid.all()
        for lat, lon in pts:
            exp = expected_window_px(win, lat, lon)
            got = blob_centroid(win, exp)
            assert abs(got[0] - exp[0]) < 0.5 and abs(got[1] - exp[1]) < 0.5, (epsg, got, exp)
            geo = win.latlon_to_pixel(lat, lon)  # the window's own georeference agrees too
            assert abs(geo[0] - exp[0]) < 0.05 and abs(geo[1] - exp[1]) < 0.05
        # north-up: the marker 40 m north is straight above the centre
        north = blob_centroid(win, expected_window_px(win, *pts[0]))
        assert north[0] < 150 - 70 and abs(north[1] - 150) < 0.5


@pytest.mark.parametrize("epsg", CRSS)
def test_window_side_is_exact_in_metres(tmp_path, epsg):
    path = write_map(tmp_path / f"s{epsg}.tif", epsg)
    with Mosaic(path) as mosaic:
        c_lat, c_lon = offset_latlon(LAT0, LON0, -30.0, 25.0)
        win = mosaic.crop(c_lat, c_lon, side_m=120.0, out_px=256)
        n = win.size_px
        for (r0, c0), (r1, c1) in [((n / 2, 0), (n / 2, n)), ((0, n / 2), (n, n / 2))]:
            la0, lo0 = win.pixel_to_latlon(r0, c0)
            la1, lo1 = win.pixel_to_latlon(r1, c1)
            _, _, d = GEOD.inv(lo0, la0, lo1, la1)
            assert d == pytest.approx(120.0, rel=1e-3)
        assert win.m_per_px == pytest.approx(120.0 / 256, rel=1e-9)


def test_north_up_is_true_north_far_from_the_utm_central_meridian(tmp_path):
    """At 10.9 E (1.9 deg east of UTM 32N's central meridian) grid north is ~1.4 deg off true north; the window
    follows true north: a marker 60 m north sits on the centre column (a grid-north window would be 3 px off)."""
    lat, lon = 46.5, 10.9
    north = offset_latlon(lat, lon, 0, 60)
    path = write_map(tmp_path / "east.tif", 32632, lat=lat, lon=lon, half_m=100, blobs=[north])
    with Mosaic(path) as mosaic:
        # a mosaic-centred window is north-up by construction; use one off-centre as well
        for c in [(lat, lon), offset_latlon(lat, lon, 30, 10)]:
            win = mosaic.crop(*c, side_m=160.0, out_px=320)
            exp = expected_window_px(win, *north)
            got = blob_centroid(win, exp)
            assert abs(got[1] - exp[1]) < 0.5 and abs(got[0] - exp[0]) < 0.5


@pytest.mark.parametrize("heading", [90.0, 30.0, 200.0])
def test_heading_up_puts_what_is_ahead_at_the_top(tmp_path, heading):
    ahead = offset_latlon(LAT0, LON0, 45 * math.sin(math.radians(heading)), 45 * math.cos(math.radians(heading)))
    path = write_map(tmp_path / "h.tif", 32632, blobs=[ahead])
    with Mosaic(path) as mosaic:
        win = mosaic.crop(LAT0, LON0, side_m=150.0, out_px=300, rotation_deg=heading)
        assert win.rotation_deg == heading
        got = blob_centroid(win, (150 - 90, 150))
        assert abs(got[0] - (150 - 90)) < 0.5 and abs(got[1] - 150) < 0.5  # straight ahead = top centre
        exp = win.latlon_to_pixel(*ahead)
        assert abs(exp[0] - got[0]) < 0.5 and abs(exp[1] - got[1]) < 0.5
        assert win.m_per_px == pytest.approx(0.5)


def test_crop_matches_gdal_warper(tmp_path):
    """The fast path (windowed read + numpy affine bilinear) agrees with GDAL's warper into the same grid."""
    rng = np.random.default_rng(3)
    bg = np.kron(rng.integers(0, 255, (30, 30, 3), dtype=np.uint8), np.ones((20, 20, 1), np.uint8))
    path = write_map(tmp_path / "w.tif", 32632, background=bg)
    with Mosaic(path) as mosaic, rasterio.open(path) as ds:
        c = offset_latlon(LAT0, LON0, 12.3, -7.7)
        win = mosaic.crop(*c, side_m=100.0, out_px=240, rotation_deg=17.0)  # 0.42 m/px: up-sampling
        with WarpedVRT(ds, crs=mosaic.frame.crs, transform=win.georef.affine, width=240, height=240,
                       resampling=rasterio.enums.Resampling.bilinear) as vrt:
            ref = np.moveaxis(vrt.read(), 0, -1).astype(int)
    diff = np.abs(win.image.astype(int) - ref)[2:-2, 2:-2]
    assert diff.mean() < 1.0 and np.percentile(diff, 99) <= 8  # GDAL's approximate transformer: 0.125 px


def test_two_adjacent_geotiffs_mosaic_seamlessly(tmp_path):
    """A diagonal stripe pattern split into two files reads, through the VRT mosaic, exactly like the whole."""
    n = 600
    rr, cc = np.mgrid[0:n, 0:n]
    img = (((rr + cc) // 15) % 2 * 200 + 30).astype(np.uint8)
    whole = np.repeat(img[None], 3, 0)
    west, north, res = 380_000.0, 5_152_000.0, 0.5
    from rasterio.transform import from_origin

    def write(p, data, x0):
        with rasterio.open(p, "w", driver="GTiff", width=data.shape[2], height=n, count=3, dtype="uint8",
                           crs="EPSG:32632", transform=from_origin(west + x0 * res, north, res, res)) as ds:
            ds.write(data)
        return p

    a = write(tmp_path / "a.tif", whole[:, :, :300], 0)
    b = write(tmp_path / "b.tif", whole[:, :, 300:], 300)
    ref = write(tmp_path / "whole.tif", whole, 0)
    from pyproj import Transformer

    lon, lat = Transformer.from_crs("EPSG:32632", "EPSG:4326", always_xy=True).transform(west + 150, north - 150)
    with open_mosaic([a, b]) as mos, Mosaic(ref) as one:
        assert mos.info().width_px == n
        w1 = mos.crop(lat, lon, side_m=80.0, out_px=200)
        w2 = one.crop(lat, lon, side_m=80.0, out_px=200)
    assert w1.valid.all()
    assert np.array_equal(w1.image, w2.image)


def test_mosaic_inputs_must_share_a_crs(tmp_path):
    a = write_map(tmp_path / "a.tif", 32632)
    b = write_map(tmp_path / "b.tif", 2056)
    with pytest.raises(MapOpenError, match="b.tif: CRS"):
        Mosaic([a, b])


def test_partial_and_full_off_map(tmp_path):
    path = write_map(tmp_path / "e.tif", 2056, half_m=50.0, background=np.full((200, 200, 3), 90, np.uint8))
    with Mosaic(path) as mosaic:
        c = offset_latlon(LAT0, LON0, 50.0, 0.0)  # on the east edge: half the window off the map
        win = mosaic.crop(*c, side_m=40.0, out_px=80)
        assert win.valid_fraction == pytest.approx(0.5, abs=0.03)
        assert win.valid[:, :36].all() and not win.valid[:, 44:].any()
        assert (win.image[~win.valid] == 0).all() and (win.image[win.valid] == 90).all()
        with pytest.raises(WindowOutsideMapError, match="e.tif: window at lat="):
            mosaic.crop(*offset_latlon(LAT0, LON0, 300.0, 0.0), side_m=40.0, out_px=80)
        with pytest.raises(WindowOutsideMapError):
            mosaic.crop(-33.0, 151.0, side_m=40.0, out_px=80)  # other hemisphere


def test_nodata_value_and_grey_maps(tmp_path):
    bg = np.full((600, 600, 1), 77, np.uint8)
    bg[:, 300:] = 0
    path = write_map(tmp_path / "g.tif", 32632, background=bg, count=1, nodata=0)
    with Mosaic(path) as mosaic:
        assert mosaic.info().nodata == 0 and mosaic.info().mask == "nodata"
        win = mosaic.crop(LAT0, LON0, side_m=60.0, out_px=60)
        assert win.image.shape == (60, 60, 3)
        assert win.valid[:, :28].all() and not win.valid[:, 32:].any()
        assert (win.image[win.valid] == 77).all()


@pytest.mark.filterwarnings("ignore::rasterio.errors.NotGeoreferencedWarning")
def test_corrupt_and_non_georeferenced_files(tmp_path):
    plain = tmp_path / "plain.png"
    with rasterio.open(plain, "w", driver="PNG", width=8, height=8, count=3, dtype="uint8") as ds:
        ds.write(np.zeros((3, 8, 8), np.uint8))
    with pytest.raises(MapOpenError, match="plain.png: map has no"):
        Mosaic(plain)
    good = write_map(tmp_path / "good.tif", 32632, tiled=True, blockxsize=64, blockysize=64, compress="deflate",
                     background=np.random.default_rng(0).integers(0, 255, (600, 600, 3), dtype=np.uint8))
    data = good.read_bytes()
    cut = tmp_path / "cut.tif"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(MapError, match="cut.tif"):
        with Mosaic(cut) as mosaic:
            mosaic.crop(*offset_latlon(LAT0, LON0, 0, -100), side_m=80.0, out_px=64)  # south half is gone
    bad16 = tmp_path / "u16.tif"
    from rasterio.transform import from_origin

    with rasterio.open(bad16, "w", driver="GTiff", width=4, height=4, count=1, dtype="uint16", crs="EPSG:32632",
                       transform=from_origin(0, 0, 1, 1)) as ds:
        ds.write(np.zeros((1, 4, 4), np.uint16))
    with pytest.raises(MapOpenError, match="u16.tif: map pixels are uint16"):
        Mosaic(bad16)


def test_overviews_are_used_and_agree_with_full_resolution(tmp_path):
    rng = np.random.default_rng(5)
    bg = np.kron(rng.integers(0, 255, (25, 25, 3), dtype=np.uint8), np.ones((48, 48, 1), np.uint8))
    path = write_map(tmp_path / "o.tif", 3857, half_m=300.0, res_m=0.5, background=bg, tiled=True)
    c = offset_latlon(LAT0, LON0, 10.0, 5.0)
    with Mosaic(path) as m:
        assert m.overview_factors == ()
        ref = m.crop(*c, side_m=400.0, out_px=100)  # 4 m/px from 0.5 m/px: GDAL box-average decimation
    assert build_overviews(path) == [2, 4, 8]
    with Mosaic(path) as m:
        assert m.overview_factors == (2.0, 4.0, 8.0)
        win = m.crop(*c, side_m=400.0, out_px=100)
        assert m._levels[3].ds is not None and m._levels[1].ds is None  # the 8x overview served it
    diff = np.abs(win.image.astype(int) - ref.image.astype(int))[3:-3, 3:-3]
    assert diff.mean() < 3.0


def test_large_window_in_a_curved_projection_stays_exact(tmp_path):
    """A 60 km window over an EPSG:4326 map is not one affine: it is split, and markers stay within 0.5 px."""
    lat, lon = 60.0, 10.0
    pts = [offset_latlon(lat, lon, 25_000, 25_000), offset_latlon(lat, lon, -27_000, 5_000),
           offset_latlon(lat, lon, 0, -28_000)]
    path = write_map(tmp_path / "big.tif", 4326, lat=lat, lon=lon, half_m=32_000, res_m=100.0, blobs=pts,
                     sigma_px=1.5)
    with Mosaic(path) as mosaic:
        win = mosaic.crop(lat, lon, side_m=60_000.0, out_px=600)
        blocks = mosaic._blocks(win.georef.affine, 0, 600, 0, 600)
        assert len(blocks) > 1
        for p in pts:
            exp = expected_window_px(win, *p)
            got = blob_centroid(win, exp, radius=6)
            assert abs(got[0] - exp[0]) < 0.5 and abs(got[1] - exp[1]) < 0.5, (got, exp)


def test_cache_returns_independent_copies(tmp_path):
    path = write_map(tmp_path / "c.tif", 32632, background=np.full((600, 600, 3), 50, np.uint8))
    with Mosaic(path, cache_size=4) as mosaic:
        w1 = mosaic.crop(LAT0, LON0, 50.0, 64)
        w1.image[:] = 255
        w2 = mosaic.crop(LAT0, LON0, 50.0, 64)
        assert (w2.image == 50).all() and len(mosaic._cache) == 1
        for k in range(6):
            mosaic.crop(LAT0, LON0, 50.0 + k, 64)
        assert len(mosaic._cache) == 4


def test_concurrent_crops_match_sequential_ones(tmp_path):
    rng = np.random.default_rng(9)
    path = write_map(tmp_path / "t.tif", 32632, background=rng.integers(0, 255, (600, 600, 3), dtype=np.uint8))
    centres = [offset_latlon(LAT0, LON0, e, n) for e, n in rng.uniform(-60, 60, (12, 2))]
    with Mosaic(path, cache_size=0) as mosaic:
        ref = [mosaic.crop(*c, 80.0, 96).image for c in centres]
        out: dict[int, np.ndarray] = {}

        def work(i: int) -> None:
            out[i] = mosaic.crop(*centres[i], 80.0, 96).image

        threads = [threading.Thread(target=work, args=(i,)) for i in range(len(centres))]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=30)
    assert all(np.array_equal(out[i], ref[i]) for i in range(len(centres)))


def test_info_reports_extent_resolution_and_footprint(tmp_path):
    mask = np.ones((600, 600), np.uint8)
    mask[:, :300] = 0
    path = write_map(tmp_path / "i.tif", 2056, mask=mask)
    with Mosaic(path) as mosaic:
        info = mosaic.info()
    assert info.crs == "EPSG:2056" and (info.width_px, info.height_px) == (600, 600)
    assert info.ground_m_per_px == pytest.approx(0.5, rel=1e-3)
    assert info.size_m[0] == pytest.approx(300.0, rel=2e-3) and info.size_m[1] == pytest.approx(300.0, rel=2e-3)
    assert info.valid_fraction == pytest.approx(0.5, abs=0.01)
    s, w, n, e = info.bounds_latlon_deg
    assert s < LAT0 < n and w < LON0 < e
    vs, vw, vn, ve = info.valid_bounds_latlon_deg
    assert vw == pytest.approx(LON0, abs=2e-5) and ve == pytest.approx(e, abs=1e-6)
    assert "EPSG:2056" in info.summary() and '"width_px": 600' in info.to_json()


@pytest.mark.parametrize("overviews", [False, True])
def test_in_memory_map_gives_the_same_pixels_as_windowed_reads(tmp_path, overviews):
    """A small map is held in memory (read whole once per level and decimation); its crops are bit-identical to
    the windowed reads of the file — over a mask, map edges, rotations, overview levels and box decimation."""
    rng = np.random.default_rng(4)
    n = 600
    mask = np.ones((n, n), np.uint8)
    mask[:, :90] = 0  # a no-data strip on the west side
    path = write_map(tmp_path / "mem.tif", 32632, res_m=0.5, mask=mask,
                     background=rng.integers(0, 255, (n, n, 3), dtype=np.uint8), tiled=True, blockxsize=128,
                     blockysize=128, compress="deflate")
    if overviews:
        build_overviews(path)
    with Mosaic(path, cache_size=0, in_memory_mb=0) as on_file, Mosaic(path, cache_size=0) as in_memory:
        for i in range(24):
            e, nm = rng.uniform(-140, 140, 2)
            lat, lon = offset_latlon(LAT0, LON0, e, nm)
            side = float(rng.choice([20.0, 60.0, 150.0, 290.0]))
            px = int(rng.choice([64, 96, 200]))
            rot = float(rng.choice([0.0, 33.0, -120.0]))
            try:
                a = on_file.crop(lat, lon, side, px, rotation_deg=rot)
            except WindowOutsideMapError:
                with pytest.raises(WindowOutsideMapError):
                    in_memory.crop(lat, lon, side, px, rotation_deg=rot)
                continue
            b = in_memory.crop(lat, lon, side, px, rotation_deg=rot)
            assert np.array_equal(a.valid, b.valid), i
            assert np.array_equal(a.image, b.image), i
        assert in_memory._whole and not on_file._whole
        assert any(k > 1 for _, k in in_memory._whole)  # box decimation went through the in-memory arrays
        assert all(not rgb.flags.writeable for rgb, _ in in_memory._whole.values())


def test_in_memory_limit_is_validated_and_respected(tmp_path):
    path = write_map(tmp_path / "lim.tif", 32632, background=np.full((600, 600, 3), 80, np.uint8))
    with pytest.raises(MapOpenError, match="in_memory_mb"):
        Mosaic(path, in_memory_mb=-1)
    for bad in (True, float("nan"), "64"):
        with pytest.raises(MapOpenError, match="in_memory_mb"):
            Mosaic(path, in_memory_mb=bad)
    with Mosaic(path, in_memory_mb=1.0) as small_limit:  # 600 x 600 x 4 B = 1.44 MB > 1 MB: stays on file
        small_limit.crop(LAT0, LON0, 50.0, 64)
        assert not small_limit._whole
    with Mosaic(path, in_memory_mb=1.44) as at_limit:  # exactly the decoded size: held in memory
        at_limit.crop(LAT0, LON0, 50.0, 64)
        assert at_limit._whole
