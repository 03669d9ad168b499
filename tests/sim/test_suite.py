"""The replay suite (sim.suite, sim.localizer_alone): two tiny folder-csv flights rendered from the embedded Seneca
ortho (a video-rate one with its map copied into the folder, a sparse one nested deeper whose camera.json names its
map), found under one folder, replayed through the CLI; the table rows, the localizer-alone pass, the spacing and
suite.json against the flights as generated; the map rule and the errors."""

from __future__ import annotations

import csv
import io
import json
import math
import shutil
from contextlib import redirect_stdout
from datetime import datetime, timedelta

import numpy as np
import pytest
from pyproj import Geod

from maps import Mosaic
from navsvc.cli import main
from sim.errors import SequenceError
from sim.scoring import frame_spacing
from sim.suite import discover, find_map
from tests.conftest import SENECA
from tests.sim.render_helpers import render_photo, utm17_to_latlon

ORTHO = SENECA / "ortho_0p30m.tif"
HFOV_DEG = 60.0
AGL_M = 80.0
WIDTH_M = 2 * AGL_M * math.tan(math.radians(HFOV_DEG) / 2)  # 92 m across
GEOD = Geod(ellps="WGS84")
# name, frames, seconds between frames, metres between frames (along a straight path to the south-east)
FLIGHTS = {"video": (5, 1.0, 8.0), "sparse": (4, 30.0, 40.0)}


def write_flight(folder, n: int, dt_s: float, step_m: float, mosaic: Mosaic, camera: dict) -> list[tuple]:
    """``n`` photos along a straight path across the Seneca road junction, ``step_m`` and ``dt_s`` apart."""
    (folder / "photos").mkdir(parents=True)
    t0 = datetime(2013, 6, 4, 13, 0, 0)
    rows, truth = [], []
    for k in range(n):
        d = k * step_m / math.sqrt(2)
        lat, lon = utm17_to_latlon(306_200.0 + d, 4_545_420.0 - d)
        yaw = 30.0 + 5 * k
        render_photo(mosaic, lat, lon, yaw, WIDTH_M, folder / "photos" / f"p{k}.jpg", 160, 120)
        rows.append({"file": f"p{k}.jpg", "time": (t0 + timedelta(seconds=k * dt_s)).isoformat(),
                     "center_lat": f"{lat:.9f}", "center_lon": f"{lon:.9f}", "image_up_azimuth_deg": yaw,
                     "agl_m": AGL_M})
        truth.append((lat, lon))
    with open(folder / "flight.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (folder / "camera.json").write_text(json.dumps(camera))
    return truth


@pytest.fixture(scope="module")
def suite_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("suite") / "flights"
    with Mosaic(ORTHO) as mosaic:
        write_flight(root / "video", *FLIGHTS["video"], mosaic, {"hfov_deg": HFOV_DEG})
        shutil.copy(ORTHO, root / "video" / "ortho_0p30m.tif")
        write_flight(root / "surveys" / "sparse", *FLIGHTS["sparse"], mosaic,
                     {"hfov_deg": HFOV_DEG, "map": str(ORTHO)})
    (root / ".hidden").mkdir()
    (root / ".hidden" / "flight.csv").write_text("not a flight\n")
    return root


@pytest.fixture(scope="module")
def suite_run(suite_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("suite_report")
    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = main(["replay", "--suite", str(suite_dir), "--localizer", "ncc", "--report", str(out), "--no-plots"])
    return rc, buf.getvalue(), out


def test_discovery_and_the_map_rule(suite_dir):
    flights = discover([suite_dir])
    assert [(f.name, f.format) for f in flights] == [("sparse", "folder-csv"), ("video", "folder-csv")]
    assert flights[0].map_path == ORTHO  # camera.json's map entry
    assert flights[1].map_path == suite_dir / "video" / "ortho_0p30m.tif"  # the only ortho*.tif


def test_discovery_finds_tlog_and_ul14_flights(tmp_path, caplog):
    logs = tmp_path / "logs"
    (logs / "frames").mkdir(parents=True)
    (logs / "flight1.tlog").write_bytes(b"")
    (logs / "ortho_0p50m.tif").write_bytes(b"")
    (tmp_path / "orphan").mkdir()
    (tmp_path / "orphan" / "lonely.bin").write_bytes(b"")
    for name in ("Town_150_1", "Town_150_2", "Town_200_1"):
        (tmp_path / "ul14" / "test" / name / "UAV").mkdir(parents=True)
        (tmp_path / "ul14" / "test" / name / "GPS_info.json").write_text("{}")
    flights = discover([tmp_path])
    assert [(f.name, f.format) for f in flights] == [("flight1", "tlog"), ("ul14/Town_150", "ul14"),
                                                     ("ul14/Town_200", "ul14")]
    assert flights[0].frames_dir == logs / "frames" and flights[0].map_path == logs / "ortho_0p50m.tif"
    assert (flights[1].place, flights[1].height, flights[1].map_path) == ("Town", "150", None)
    assert "lonely.bin: a log without frames/" in caplog.text


def test_map_rule_picks_the_finest_named_resolution_and_names_ambiguity(tmp_path):
    for name in ("ortho_0p30m.tif", "ortho_1p20m.tif"):
        (tmp_path / name).write_bytes(b"")
    assert find_map(tmp_path) == tmp_path / "ortho_0p30m.tif"
    (tmp_path / "ortho_full.tif").write_bytes(b"")
    with pytest.raises(SequenceError, match=r"3 candidate maps \(ortho_0p30m.tif, ortho_1p20m.tif, ortho_full.tif\)"):
        find_map(tmp_path)
    (tmp_path / "camera.json").write_text(json.dumps({"hfov_deg": 60, "map": "ortho_full.tif"}))
    assert find_map(tmp_path) == tmp_path / "ortho_full.tif"
    (tmp_path / "camera.json").write_text(json.dumps({"hfov_deg": 60, "map": "gone.tif"}))
    with pytest.raises(SequenceError, match="map 'gone.tif' does not exist"):
        find_map(tmp_path)
    (tmp_path / "bare").mkdir()
    with pytest.raises(SequenceError, match="no map"):
        find_map(tmp_path / "bare")


def test_frame_spacing_is_the_median_step():
    lat, lon = [41.0, 41.0, 41.0, 41.0], [-83.0, -83.0001, -83.0002, -83.001]
    s = frame_spacing([0.0, 1.0, 3.0, 100.0], lat, lon)
    step = GEOD.inv(-83.0, 41.0, -83.0001, 41.0)[2]
    assert s["median_dt_s"] == pytest.approx(2.0) and s["median_distance_m"] == pytest.approx(step)
    assert frame_spacing([0.0], [41.0], [-83.0]) == {"median_dt_s": None, "median_distance_m": None}


@pytest.mark.timeout(240)
def test_suite_table_alone_rate_spacing_and_json(suite_run):
    rc, printed, out = suite_run
    assert rc == 0
    lines = printed.splitlines()
    assert lines[0].split()[:3] == ["flight", "localizer", "frames"]
    rows = {ln.split()[0]: ln.split() for ln in lines[1:3]}
    assert set(rows) == {"sparse", "video"} and lines[3].startswith("total (2)")
    data = json.loads((out / "suite.json").read_text())
    assert data["alone_config"] == {"offset_m": 20.0, "seed": 0, "within_m": 10.0}
    by_name = {f["flight"]: f for f in data["flights"]}
    for name, (n, dt_s, step_m) in FLIGHTS.items():
        f = by_name[name]
        assert rows[name][1:3] == ["ncc", str(n)]
        assert f["frames"] == n and f["format"] == "folder-csv"
        assert f["median_dt_s"] == pytest.approx(dt_s) and f["median_distance_m"] == pytest.approx(step_m, abs=0.5)
        assert rows[name][3:5] == [f"{dt_s:.1f}", f"{step_m:.1f}"]
        # the localizer alone: every rendered frame within 10 m of its truth, from a 300 m window 20 m off it
        alone = f["alone"]
        assert f["alone_within"] == alone["within"] == n and f["alone_rate"] == 1.0
        assert [a["bearing_deg"] for a in alone["per_frame"]] == pytest.approx(
            list(np.random.default_rng(0).uniform(0.0, 360.0, n)))
        assert all(a["window_side_m"] == 300.0 and a["error_m"] < 10.0 for a in alone["per_frame"])
        # the replay's numbers are its report's
        report = json.loads((out / name / "ncc" / "report.json").read_text())
        assert report["spacing"] == {"median_dt_s": f["median_dt_s"], "median_distance_m": f["median_distance_m"]}
        assert f["fixes"] == report["fixes"] <= n and f["within_10_m"] == report["within_m"]["10"]
        assert f["lock_losses"] == report["lock_losses"] and f["max_error_m"] == report["error_m"]["max"]
        fixed = [r for r in report["per_frame"] if r["fixed"]]
        assert f["beyond_3_sigma"] == sum(1 for r in fixed if r["error_m"] > 3 * r["sigma_m"])
        assert f["alone_within_fixed"] == len(fixed) and f["fixed_on_alone_good"] == len(fixed) / n
    assert by_name["video"]["fixes"] >= 2  # the video-rate flight tracks
    assert data["totals"]["ncc"]["frames"] == sum(n for n, _, _ in FLIGHTS.values())
    assert "suite.json" in printed and "wall time" in printed


def test_suite_errors_name_the_folder(tmp_path, capsys):
    (tmp_path / "empty" / "photos").mkdir(parents=True)
    rc = main(["replay", "--suite", str(tmp_path / "empty")])
    assert rc == 2 and capsys.readouterr().err.strip() == (
        f"navsvc: error: {tmp_path / 'empty'}: no sequence found (a folder with flight.csv, a UL14 root, or a "
        ".tlog/.bin log with frames/)")
    rc = main(["replay", "--suite", str(tmp_path / "nope")])
    assert rc == 2 and f"{tmp_path / 'nope'}: suite folder does not exist" in capsys.readouterr().err
    rc = main(["replay", "--suite", str(tmp_path), "--map", "x.tif"])
    assert rc == 2 and "--map does not apply" in capsys.readouterr().err
