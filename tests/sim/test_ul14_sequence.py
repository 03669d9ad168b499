"""UL14 sequences (sim.ul14_sequence): a UL14-layout test set written by ``navsvc dataset ul14``'s writer (photo
mode, photos rendered from the embedded Seneca ortho along a straight path), grouped per place and height, its
mosaic built from the satellite crops, replayed end to end with ncc, and the report checked against an independent
recomputation."""

from __future__ import annotations

import csv
import json
import math
import statistics

import pytest
from pyproj import Geod

from maps import Mosaic
from navsvc.cli import main
from navsvc.dataset import write_ul14
from sim.cli import detect_format
from sim.errors import SequenceError
from sim.replay import replay
from sim.ul14_sequence import Ul14Sequence, ul14_groups
from tests.conftest import SENECA
from tests.sim.render_helpers import render_photo, utm17_to_latlon

ORTHO = SENECA / "ortho_0p30m.tif"
HFOV_DEG = math.degrees(2 * math.atan(120.0 / (2 * 80.0)))  # 120 m across at 80 m
N_LOW, N_HIGH = 8, 3  # frames at 80 m (height folder "80"), then at 100 m ("100")
AZIMUTH_DEG = 20.0  # photos' image-up azimuth: the writer turns them north-up
GEOD = Geod(ellps="WGS84")


def path_point(k: int, n: int) -> tuple[float, float]:
    """Point k of n along a straight 140 m path across the road junction of the Seneca ortho (UTM 17N)."""
    f = k / (n - 1)
    return utm17_to_latlon(306_240.0 + 90.0 * f, 4_545_420.0 - 110.0 * f)


@pytest.fixture(scope="module")
def ul14_root(tmp_path_factory):
    """Photos + flight CSV (Seneca format) -> UL14 test layout; returns (root, truth rows)."""
    tmp = tmp_path_factory.mktemp("ul14")
    photos = tmp / "photos"
    photos.mkdir()
    rows = []
    with Mosaic(ORTHO) as mosaic:
        for k in range(N_LOW + N_HIGH):
            agl = 80.0 if k < N_LOW else 100.0
            lat, lon = path_point(k, N_LOW) if k < N_LOW else path_point(k - N_LOW + 1, N_HIGH + 2)
            name = f"p{k:02d}.jpg"
            render_photo(mosaic, lat, lon, AZIMUTH_DEG, 2 * agl * math.tan(math.radians(HFOV_DEG) / 2),
                         photos / name)
            rows.append({"file": name, "center_lat": f"{lat:.9f}", "center_lon": f"{lon:.9f}",
                         "image_up_azimuth_deg": AZIMUTH_DEG, "agl_m": agl})
    with open(tmp / "flight.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    root = write_ul14(ORTHO, tmp / "UL14", photos_dir=photos, gps_csv=tmp / "flight.csv", hfov_deg=HFOV_DEG,
                      place="seneca", uav_px=128, sat_px=320, scales_m=(120.0, 160.0, 200.0), n_positions=None)
    return root, rows


def test_groups_selection_and_frames(ul14_root):
    root, rows = ul14_root
    assert detect_format(root) == "ul14" and detect_format(root / "test") == "ul14"
    assert ul14_groups(root) == {("seneca", "80"): N_LOW, ("seneca", "100"): N_HIGH}
    with pytest.raises(SequenceError, match=r"2 UL14 sequences for any place, any height; choose one .*"
                                            r"place 'seneca' height '80' \(8 frames\), place 'seneca' height "
                                            r"'100' \(3 frames\)"):
        Ul14Sequence(root)
    with pytest.raises(SequenceError, match=r"no UL14 sequence for place 'paris', any height; available: place "
                                            r"'seneca' height '80'"):
        Ul14Sequence(root, place="paris")
    seq = Ul14Sequence(root, height=80, frame_interval_s=2.5)
    items = list(seq)
    assert (seq.place, seq.height, seq.name, len(seq)) == ("seneca", "80", "seneca_80", N_LOW)
    assert [it.t_us for it in items] == [2_500_000 * i for i in range(N_LOW)]
    assert [it.image_path.parents[1].name for it in items] == [f"seneca_80_{k + 1:04d}" for k in range(N_LOW)]
    for it, row in zip(items, rows):
        assert it.truth_lat_deg == pytest.approx(float(row["center_lat"]), abs=1e-9)
        assert it.truth_lon_deg == pytest.approx(float(row["center_lon"]), abs=1e-9)
        assert it.yaw_deg == 0.0 and it.alt_msl_m is None  # north-up views, no altitude in UL14
        # the daemon's footprint 2 h tan(hfov / 2) is the writer's recorded footprint, frame by frame
        gps = json.loads((it.image_path.parents[1] / "GPS_info.json").read_text())
        foot = 2 * it.alt_agl_m * math.tan(math.radians(seq.hfov_deg) / 2)
        assert foot == pytest.approx(gps["UAV"]["footprint_m"], rel=1e-9)
    # the field of view puts the median frame at the folder's height (all frames here share one footprint)
    assert statistics.median(it.alt_agl_m for it in items) == pytest.approx(80.0, rel=1e-9)
    high = Ul14Sequence(root, place="seneca", height="100", hfov_deg=50.0)
    assert high.hfov_deg == 50.0 and [it.image_path.parents[1].name for it in high] == [
        f"seneca_100_{k:04d}" for k in range(N_LOW + 1, N_LOW + N_HIGH + 1)]


def test_original_layout_without_footprint_needs_a_numeric_height(tmp_path):
    d = tmp_path / "test" / "campus_high_7"
    (d / "UAV").mkdir(parents=True)
    (d / "UAV" / "0.JPG").write_bytes(b"\xff\xd8")
    (d / "GPS_info.json").write_text(json.dumps({"UAV": {"E": 120.1, "N": 30.2}, "Satellite": {}}))
    with pytest.raises(SequenceError, match=r"height folder 'high' is not metres .* give alt_agl_m"):
        Ul14Sequence(tmp_path)
    seq = Ul14Sequence(tmp_path, alt_agl_m=150.0, hfov_deg=60.0)
    (item,) = list(seq)
    assert (item.alt_agl_m, seq.hfov_deg, item.truth_lat_deg, item.truth_lon_deg) == (150.0, 60.0, 30.2, 120.1)
    (d / "GPS_info.json").write_text(json.dumps({"UAV": {"E": 120.1, "N": "north"}}))
    with pytest.raises(SequenceError, match=r"GPS_info.json: UAV.N is not a number: 'north'"):
        Ul14Sequence(tmp_path, alt_agl_m=150.0)
    (tmp_path / "test" / "stray").mkdir()
    with pytest.raises(SequenceError, match=r"stray: not a UL14 test sample folder"):
        Ul14Sequence(tmp_path, alt_agl_m=150.0)


def test_replay_over_the_place_mosaic_matches_a_recomputation(ul14_root, tmp_path):
    root, rows = ul14_root
    seq = Ul14Sequence(root, height="80", frame_interval_s=4.0)
    mosaic = seq.build_mosaic(tmp_path / "seneca.tif")
    with Mosaic(mosaic) as m:  # one EPSG:4326 map at the finest crop's resolution, 120 m / 320 px
        assert m.info(footprint=False).ground_m_per_px == pytest.approx(120.0 / 320, rel=0.05)
    report = replay(seq, mosaic, localizer="ncc")
    path = report.write(tmp_path / "rep")
    data = json.loads(path.read_text())
    assert data["frames"] == N_LOW and data["unreadable_frames"] == 0 and data["daemon_errors"] == 0
    assert data["fixes"] >= N_LOW - 2, data["per_frame"]
    # independent recomputation: geodesic error of each fix against the CSV truth, statistics over all frames
    errors = []
    for r, row in zip(data["per_frame"], rows):
        if r["fixed"]:
            _, _, dist = GEOD.inv(r["fix_lon_deg"], r["fix_lat_deg"], float(row["center_lon"]),
                                  float(row["center_lat"]))
            assert r["error_m"] == pytest.approx(dist, abs=1e-6)
            errors.append(dist)
    assert len(errors) == data["fixes"]
    assert data["error_m"]["median"] == pytest.approx(statistics.median(errors), abs=1e-9)
    assert data["error_m"]["max"] == pytest.approx(max(errors), abs=1e-9)
    for k in ("3", "5", "10", "20"):
        assert data["within_m"][k] == pytest.approx(sum(e < float(k) for e in errors) / N_LOW, abs=1e-12)
    assert data["error_m"]["median"] < 3.0  # rendered from the same pixels the mosaic was cut from
    # RDS (k = 10) against each frame's first satellite crop "0.jpg", recomputed from GPS_info.json's corners
    scores = []
    for it, r in zip(seq, data["per_frame"]):
        c = json.loads((it.image_path.parents[1] / "GPS_info.json").read_text())["Satellite"]["0.jpg"]
        if not r["fixed"]:
            scores.append(0.0)
            continue
        dx = (r["fix_lon_deg"] - it.truth_lon_deg) / (c["br_E"] - c["tl_E"])
        dy = (r["fix_lat_deg"] - it.truth_lat_deg) / (c["br_N"] - c["tl_N"])
        scores.append(math.exp(-10.0 * math.sqrt((dx * dx + dy * dy) / 2.0)))
        assert r["rds"] == pytest.approx(scores[-1], abs=1e-9)
    assert data["rds_mean"] == pytest.approx(statistics.mean(scores), abs=1e-9) and data["rds_mean"] > 0.5


def test_cli_builds_the_mosaic_when_no_map_is_given(ul14_root, tmp_path, capsys):
    root, _ = ul14_root
    out = tmp_path / "rep"
    rc = main(["replay", str(root), "--height", "80", "--frame-interval-s", "4", "--report", str(out)])
    assert rc == 0, capsys.readouterr().err
    data = json.loads((out / "report.json").read_text())
    assert (out / "map_seneca.tif").is_file() and data["map"] == str(out / "map_seneca.tif")
    assert data["sequence"] == "seneca_80" and data["frames"] == N_LOW and data["fixes"] >= N_LOW - 2
    rc = main(["replay", str(root)])
    assert rc == 2 and "2 UL14 sequences" in capsys.readouterr().err
