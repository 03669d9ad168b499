"""Synthetic flights (sim.synthetic, sim.paths): frame geometry proven on a checkerboard map to well under a pixel,
the attitude conventions, paths, and a flight over the embedded Seneca ortho replayed through the daemon."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from pyproj import Geod, Transformer

from maps import Mosaic
from sim.errors import SimConfigError
from sim.paths import map_lawnmower, sample_path
from sim.replay import replay
from sim.synthetic import (CameraSpec, ImageEffects, SyntheticFlight, SyntheticSequence, YawSpec,
                           axis_ground_point, render_frame)
from tests.conftest import ORIGIN_E, ORIGIN_N, SENECA, UTM17_EPSG, write_geotiff

GEOD = Geod(ellps="WGS84")
UTM_TO_WGS84 = Transformer.from_crs(f"EPSG:{UTM17_EPSG}", "EPSG:4326", always_xy=True)
SQUARE_M, RES_M, BOARD_PX = 8.0, 0.2, 1000  # 200 m x 200 m board of 8 m squares at 0.2 m/px
CAMERA = CameraSpec(hfov_deg=60.0, width_px=320, height_px=240)
ALT_M = 50.0


@pytest.fixture(scope="module")
def checkerboard(tmp_path_factory):
    rows, cols = np.mgrid[0:BOARD_PX, 0:BOARD_PX]
    cells = (np.floor((cols + 0.5) * RES_M / SQUARE_M) + np.floor((rows + 0.5) * RES_M / SQUARE_M)) % 2
    image = np.repeat((40 + 175 * cells).astype(np.uint8)[:, :, None], 3, axis=2)
    return write_geotiff(tmp_path_factory.mktemp("board") / "board.tif", image, ORIGIN_E, ORIGIN_N, RES_M, UTM17_EPSG)


def project(lat, lon, veh_lat, veh_lon, yaw_deg, roll_deg, pitch_deg):
    """Pixel (x, y) (OpenCV, pixel centres at integers) of a ground point in the camera of a vehicle ALT_M above
    flat ground: geodesic offset -> level frame (forward, right, down) -> body (Rodrigues) -> camera -> pinhole."""
    az, _, dist = GEOD.inv(veh_lon, veh_lat, lon, lat)
    a = math.radians(az - yaw_deg)
    p_level = np.array([dist * math.cos(a), dist * math.sin(a), ALT_M])
    r_roll, _ = cv2.Rodrigues(np.array([math.radians(roll_deg), 0.0, 0.0]))  # about forward
    r_pitch, _ = cv2.Rodrigues(np.array([0.0, math.radians(pitch_deg), 0.0]))  # about right
    fwd, right, down = (r_pitch @ r_roll).T @ p_level  # body axes
    f = (CAMERA.width_px / 2) / math.tan(math.radians(CAMERA.hfov_deg) / 2)
    return (f * right / down + (CAMERA.width_px - 1) / 2, f * -fwd / down + (CAMERA.height_px - 1) / 2)


@pytest.mark.parametrize("yaw_deg, roll_deg, pitch_deg", [(25.0, 0.0, 0.0), (-70.0, 4.0, -3.0)])
def test_rendered_checkerboard_corners_lie_where_the_camera_model_puts_them(checkerboard, yaw_deg, roll_deg,
                                                                           pitch_deg):
    east_c, north_c = ORIGIN_E + 101.0, ORIGIN_N - 97.0
    lon0, lat0 = UTM_TO_WGS84.transform(east_c, north_c)
    with Mosaic(checkerboard) as mosaic:
        image, valid = render_frame(mosaic, lat0, lon0, yaw_deg, ALT_M, CAMERA, roll_deg, pitch_deg)
    assert image.shape == (240, 320, 3) and valid == 1.0
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32)
    expected = []
    for i in range(-6, 7):
        for j in range(-6, 7):
            lon, lat = UTM_TO_WGS84.transform(ORIGIN_E + SQUARE_M * (round((east_c - ORIGIN_E) / SQUARE_M) + i),
                                              ORIGIN_N - SQUARE_M * (round((ORIGIN_N - north_c) / SQUARE_M) + j))
            x, y = project(lat, lon, lat0, lon0, yaw_deg, roll_deg, pitch_deg)
            if 10 <= x <= CAMERA.width_px - 11 and 10 <= y <= CAMERA.height_px - 11:
                expected.append((x, y))
    assert len(expected) >= 12
    exp = np.array(expected, np.float32)
    start = np.round(exp).reshape(-1, 1, 2)  # start from the nearest whole pixel: the refinement must move
    found = cv2.cornerSubPix(gray, start.copy(), (5, 5), (-1, -1),
                             (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)).reshape(-1, 2)
    err = np.hypot(*(found - exp).T)
    assert err.max() < 0.3 and err.mean() < 0.1, err  # the footprint geometry holds to well under a pixel
    # the ground truth of the frame is the ground point under the image centre
    t_lat, t_lon = axis_ground_point(lat0, lon0, yaw_deg, ALT_M, roll_deg, pitch_deg)
    x, y = project(t_lat, t_lon, lat0, lon0, yaw_deg, roll_deg, pitch_deg)
    assert (x, y) == pytest.approx(((CAMERA.width_px - 1) / 2, (CAMERA.height_px - 1) / 2), abs=1e-3)


def test_attitude_signs_nose_up_looks_ahead_right_wing_down_looks_left():
    lat0, lon0 = 41.0, -83.0
    for roll, pitch, want_az in ((0.0, 5.0, 0.0), (5.0, 0.0, 270.0)):  # heading north
        lat, lon = axis_ground_point(lat0, lon0, 0.0, 100.0, roll, pitch)
        az, _, dist = GEOD.inv(lon0, lat0, lon, lat)
        assert az % 360 == pytest.approx(want_az, abs=1e-6) and dist == pytest.approx(100 * math.tan(math.radians(5)))


def test_path_sampling_spacing_yaw_steps_and_effects():
    wps = [(41.035, -83.307), (41.035, -83.303), (41.037, -83.303)]
    pts = sample_path(wps, speed_mps=12.0, frame_rate_hz=2.0)
    steps = [GEOD.inv(a.lon_deg, a.lat_deg, b.lon_deg, b.lat_deg)[2] for a, b in zip(pts, pts[1:])]
    straight = [s for s, a, b in zip(steps, pts, pts[1:]) if abs(a.track_deg - b.track_deg) < 1e-3]
    assert straight and np.allclose(straight, 6.0, atol=1e-6)  # 12 m/s at 2 Hz on straight legs
    assert pts[1].t_s == 0.5 and pts[0].track_deg == pytest.approx(90.0, abs=0.01)
    assert pts[-1].track_deg == pytest.approx(0.0, abs=0.01)
    assert [YawSpec("steps", 5.0, 10.0).at(i, 123.0) for i in range(3)] == [5.0, 15.0, 25.0]
    assert len(sample_path(wps, 12.0, 2.0, n_frames=4)) == 4
    with pytest.raises(SimConfigError, match="speed must be > 0 m/s, got -1"):
        sample_path(wps, -1.0, 1.0)
    img = np.full((20, 20, 3), 100, np.uint8)
    out = ImageEffects(gain=1.2, offset_rgb=(10.0, 0.0, -20.0)).apply(img, np.random.default_rng(0))
    assert tuple(out[0, 0]) == (130, 120, 100)
    with pytest.raises(SimConfigError, match="width_px - height_px must be even, got 320 x 239"):
        CameraSpec(60.0, 320, 239)


def test_map_lawnmower_stays_inside_the_valid_area():
    ortho = SENECA / "ortho_0p30m.tif"
    with Mosaic(ortho) as mosaic:
        wps = map_lawnmower(mosaic, spacing_m=60.0, margin_m=80.0)
        assert len(wps) >= 4 and len(wps) % 2 == 0
        for p in sample_path(wps, 20.0, 1.0):
            assert mosaic.crop(p.lat_deg, p.lon_deg, 100.0, 32).valid.all()  # 100 m around each point is map data


@pytest.mark.timeout(120)
def test_synthetic_flight_over_seneca_at_100_m_with_10_deg_heading_changes_gets_fixes(tmp_path):
    ortho = SENECA / "ortho_0p30m.tif"
    flight = SyntheticFlight(alt_agl_m=100.0, speed_mps=12.0, frame_rate_hz=1.0, n_frames=12,
                             yaw=YawSpec("steps", 30.0, 10.0), camera=CameraSpec(73.7, 320, 240),
                             tilt_sigma_deg=1.0, effects=ImageEffects(blur_sigma_px=0.8, gain=1.1,
                                                                      offset_rgb=(6.0, -4.0, 0.0), noise_sigma=2.0),
                             seed=3)
    seq = SyntheticSequence(ortho, flight, cache_dir=tmp_path / "frames")
    items = list(seq)
    assert len(seq) == 12 and all(it.image_path.is_file() for it in items)
    assert [round((b.yaw_deg - a.yaw_deg) % 360, 6) for a, b in zip(items, items[1:])] == [10.0] * 11
    assert all(f.valid_fraction == 1.0 for f in seq.frames) and any(it.roll_deg != 0 for it in items)
    report = replay(seq, ortho, localizer="ncc")
    assert report.frames == 12 and report.daemon_errors == 0
    assert report.fixes >= 10, [(r.fixed, r.error_m) for r in report.per_frame]
    assert report.error_m["median"] < 5.0 and report.lock_losses == 0
