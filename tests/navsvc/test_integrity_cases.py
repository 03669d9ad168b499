"""Integrity end to end on small rasters written here: a flight rendered from one textured map, tracked by the
estimator with ncc (sim.offline) over the right map, over an unrelated texture on the same grid, over the right map
shifted 60 m, over it mirrored, and as a sparse survey. A consistent run of correct fixes is sent; no wrong map sends
a fix_type-3 fix. Then the same on the shared real flights when ../shared is present (skipped otherwise)."""

from __future__ import annotations

import csv
import json
import math
from datetime import datetime, timedelta
from pathlib import Path

import pytest

from maps import Mosaic
from sim.offline import run_track
from sim.sequence import FolderCsvSequence
from sim.wrong_maps import write_mirrored, write_other_on_grid, write_shifted
from tests.conftest import ORIGIN_E, ORIGIN_N, UTM17_EPSG, texture, write_geotiff
from tests.sim.render_helpers import render_photo, utm17_to_latlon

HFOV_DEG = 60.0
WIDTH_M = 60.0
AGL_M = WIDTH_M / (2 * math.tan(math.radians(HFOV_DEG) / 2))
SHARED = Path(__file__).resolve().parents[3] / "shared" / "data"


def _flight(folder: Path, map_path: Path, n: int, dt_s: float, step_m: float) -> Path:
    """``n`` photos ``dt_s`` apart along an east-west line through the middle of the 300 m map, ``step_m`` apart."""
    (folder / "photos").mkdir(parents=True)
    t0 = datetime(2024, 5, 1, 10, 0, 0)
    rows = []
    with Mosaic(map_path) as mosaic:
        for k in range(n):
            lat, lon = utm17_to_latlon(ORIGIN_E + 70.0 + k * step_m, ORIGIN_N - 150.0 + 10.0 * math.sin(k / 3))
            yaw = 80.0 + 4 * (k % 3)
            render_photo(mosaic, lat, lon, yaw, WIDTH_M, folder / "photos" / f"p{k}.jpg")
            rows.append({"file": f"p{k}.jpg", "time": (t0 + timedelta(seconds=k * dt_s)).isoformat(),
                         "center_lat": f"{lat:.9f}", "center_lon": f"{lon:.9f}", "image_up_azimuth_deg": yaw,
                         "agl_m": AGL_M})
    with open(folder / "flight.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (folder / "camera.json").write_text(json.dumps({"hfov_deg": HFOV_DEG}))
    return folder


@pytest.fixture(scope="module")
def maps_and_flights(tmp_path_factory):
    root = tmp_path_factory.mktemp("integrity_cases")
    right = write_geotiff(root / "right.tif", texture(600, 600, seed=3), ORIGIN_E, ORIGIN_N, 0.5, UTM17_EPSG)
    other_src = write_geotiff(root / "other_src.tif", texture(900, 700, seed=11), 500_000.0, 5_000_000.0, 0.4,
                              32633)  # another place, another CRS and size
    maps = {"right": right,
            "other": write_other_on_grid(other_src, right, root / "other.tif"),
            "shifted": write_shifted(right, root / "shifted.tif", 60.0, 0.0),
            "mirrored": write_mirrored(right, root / "mirrored.tif")}
    flights = {"video": _flight(root / "video", right, 16, 2.0, 10.0),
               "sparse": _flight(root / "sparse", right, 8, 20.0, 22.0)}
    return maps, flights


def _track(flight: Path, map_path: Path):
    return run_track(FolderCsvSequence(flight), map_path, "ncc")


def test_the_wrong_maps_keep_their_template_grid(maps_and_flights):
    import rasterio

    maps, _ = maps_and_flights
    with rasterio.open(maps["right"]) as r, rasterio.open(maps["other"]) as o, \
            rasterio.open(maps["shifted"]) as s, rasterio.open(maps["mirrored"]) as m:
        assert (o.width, o.height, o.crs, o.transform) == (r.width, r.height, r.crs, r.transform)
        # 60 m due east on the ground: the UTM grid is turned by its convergence, so mostly +x
        dx, dy = s.transform.c - r.transform.c, s.transform.f - r.transform.f
        assert math.hypot(dx, dy) == pytest.approx(60.0, abs=0.05) and dx > 59.0
        assert (m.read(1)[:, ::-1] == r.read(1)).all() and m.transform == r.transform


@pytest.mark.timeout(120)
@pytest.mark.parametrize("flight", ["video", "sparse"])
def test_a_consistent_run_of_correct_fixes_is_sent(maps_and_flights, flight):
    maps, flights = maps_and_flights
    frames = _track(flights[flight], maps["right"])
    sent = [f for f in frames if f.sent]
    assert len(sent) >= 0.8 * len(frames), [(f.index, f.outcome, round(f.risk, 3)) for f in frames]
    assert not any(f.beyond_3_sigma for f in frames) and max(f.error_m for f in sent) < 5.0


@pytest.mark.timeout(120)
@pytest.mark.parametrize("case", ["other", "shifted", "mirrored"])
@pytest.mark.parametrize("flight", ["video", "sparse"])
def test_a_wrong_map_sends_no_fix_type_3(maps_and_flights, case, flight):
    maps, flights = maps_and_flights
    frames = _track(flights[flight], maps[case])
    sent = [(f.index, f.outcome, round(f.error_m, 1), round(f.risk, 3)) for f in frames if f.sent]
    assert sent == []
    if case == "shifted":  # the content matches: the track follows it, 60 m off, and the offset test withholds it
        assert sum(f.outcome in ("accepted", "jump") for f in frames) >= len(frames) // 2
        assert frames[-1].offset_risk > 0.5


def _shared_flight(name: str) -> Path:
    folder = SHARED / "flights" / name
    if not (folder / "flight.csv").is_file():
        pytest.skip(f"{folder} not present")
    return folder


@pytest.mark.timeout(300)
@pytest.mark.parametrize("flight, other", [("garfield", "caliterra"), ("caliterra", "garfield")])
def test_shared_flights_over_each_others_map_and_shifted_send_no_fix_type_3(tmp_path, flight, other):
    folder, other_map = _shared_flight(flight), _shared_flight(other) / "ortho_0p30m.tif"
    own = folder / "ortho_0p30m.tif"
    right = [f for f in run_track(FolderCsvSequence(folder), own) if f.sent]
    assert right and not any(f.beyond_3_sigma for f in right)
    for wrong in (write_other_on_grid(other_map, own, tmp_path / "other.tif"),
                  write_shifted(own, tmp_path / "shifted.tif", 0.0, 100.0), write_mirrored(own, tmp_path / "m.tif")):
        assert [f.index for f in run_track(FolderCsvSequence(folder), wrong) if f.sent] == [], wrong.name
