"""The dense closed-loop runner (sim.dense_flights) on a short flight over a small map written here: the plan
(height, speed, a path long enough for the duration, flown forth and back), frames that are not the map's pixels,
and one row per flight with every stack's closed loop against dead reckoning."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin

from maps import Mosaic
from sim.appearance import Appearance
from sim.dense_flights import DenseConfig, flight_name, matrix, plan_flight, run_flight, table_markdown
from sim.paths import path_length_m, repeat_path
from sim.synthetic import SyntheticSequence, render_frame

E0, N0, GSD_M, SIDE_M = 400_000.0, 4_500_000.0, 0.5, 200.0


@pytest.fixture(scope="module")
def small_map(tmp_path_factory):
    rng = np.random.default_rng(5)
    n = int(SIDE_M / GSD_M)
    img = sum(cv2.GaussianBlur(rng.normal(0, 1, (n, n)).astype(np.float32), (0, 0), s) * s for s in (1.5, 4, 10))
    img = np.clip((img - img.mean()) / img.std() * 45 + 128, 0, 255)
    rgb = np.stack([img, 0.8 * img + 30, 0.6 * img + 40]).astype(np.uint8)
    path = tmp_path_factory.mktemp("dense") / "small.tif"
    with rasterio.open(path, "w", driver="GTiff", width=n, height=n, count=3, dtype="uint8", crs="EPSG:32617",
                       transform=from_origin(E0, N0, GSD_M, GSD_M)) as dst:
        dst.write(rgb)
    return path


def test_repeat_path_turns_back_at_the_ends_until_long_enough():
    a, b = (47.0, 8.0), (47.0, 8.001)
    once = path_length_m([a, b])
    out = repeat_path([a, b], 3.5 * once)
    assert out[:4] == [a, b, a, b] and path_length_m(out) >= 3.5 * once


@pytest.mark.parametrize("pattern", ["lawnmower", "transit"])
def test_the_plan_fits_the_map_and_lasts_the_duration(small_map, pattern):
    cfg = DenseConfig(duration_s=60.0)
    fl = plan_flight(small_map, pattern, 2.0, cfg)
    width_m = fl.footprint_m()[0]
    assert width_m == pytest.approx(60.0, rel=0.02)  # 30 % of the 200 m side
    assert 3.0 <= fl.speed_mps <= 10.0 and fl.n_frames == 121
    assert path_length_m(fl.waypoints) >= fl.speed_mps * 60.0
    assert fl.appearance == Appearance("hard", "hard_time", 0) and fl.frame_ext == ".bmp"


def test_frames_are_never_the_maps_own_pixels(small_map, tmp_path):
    fl = plan_flight(small_map, "transit", 2.0, DenseConfig(duration_s=2.0))
    with SyntheticSequence(small_map, fl, cache_dir=tmp_path) as seq, Mosaic(small_map) as mosaic:
        f = seq.frames[0]
        frame = cv2.cvtColor(cv2.imread(str(f.item.image_path)), cv2.COLOR_BGR2RGB)
        plain, _ = render_frame(mosaic, f.vehicle_lat_deg, f.vehicle_lon_deg, f.item.yaw_deg, fl.alt_agl_m, fl.camera)
    assert frame.shape == plain.shape
    assert np.abs(frame.astype(int) - plain.astype(int)).mean() > 5.0


def test_one_short_flight_gives_a_row_per_stack_against_dead_reckoning(small_map):
    cfg = DenseConfig(duration_s=15.0)
    row = run_flight(small_map, "lawnmower", 2.0, cfg)
    assert row["name"] == flight_name(small_map, "lawnmower", 2.0) == "small-lawnmower-2hz"
    assert row["frames"] == 31 and row["corridor_m"] == 10.0
    assert set(row["stacks"]) == {"ardupilot/odometry/recommended", "ardupilot/gps_input/defaults",
                                  "px4/odometry/recommended", "px4/hil_gps/defaults"}
    rec = row["stacks"]["px4/odometry/recommended"]
    assert rec["accepted"] > 0 and 0.0 <= rec["corridor_time_fraction"] <= 1.0
    assert row["dead_reckoning"]["max_drift_m"] > 0
    table = table_markdown([row])
    assert "`small-lawnmower-2hz`" in table and "dead reckoning" in table


def test_matrix_filters_by_flight_name():
    cells = matrix(["a/x.tif", "b/y.tif"], [2.0, 5.0], ["lawnmower", "transit"], only=["x-*-5hz", "y-transit-2hz"])
    assert cells == [("a/x.tif", "lawnmower", 5.0), ("a/x.tif", "transit", 5.0), ("b/y.tif", "transit", 2.0)]
