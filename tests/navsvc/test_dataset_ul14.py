"""The UL14-format writer (navsvc.dataset, ``navsvc dataset ul14``): JSON self-consistency at every scale, crop
content against the map, rendered views at their GPS, real-photo mode on Seneca photos, bad inputs, the CLI."""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from maps import MapOpenError, Mosaic
from model.data.ul14 import UL14SatCrop, read_ul14_test
from model.errors import DataError
from navsvc.cli import main
from navsvc.dataset import DatasetError, ul14_scales_m, write_ul14
from navsvc.preprocess import to_north_up
from tests.conftest import SENECA, texture, write_geotiff

# an EPSG:3857 map at Susch's latitude (~46.76 N): 0.6 CRS units per pixel are ~0.41 m on the ground
MERC_W, MERC_N, MERC_RES, MERC_PX = 1_119_343.8, 5_904_531.1, 0.6, 1400
GROUND_M_PER_PX = MERC_RES * math.cos(math.radians(46.76))


def err_px(crop, lat: float, lon: float) -> tuple[float, float]:
    """(row, col) difference, in crop pixels, between the crop's label and the pixel of (lat, lon)."""
    r, c = crop.latlon_to_pixel(lat, lon)
    return abs(r - crop.label_rc[0]), abs(c - crop.label_rc[1])


def read_rgb(path: Path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)


@pytest.fixture(scope="module")
def merc_map(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("merc")
    return write_geotiff(tmp / "swiss_test.tif", texture(MERC_PX, MERC_PX, seed=5), MERC_W, MERC_N, MERC_RES, 3857)


@pytest.fixture(scope="module")
def hard_set(merc_map, tmp_path_factory) -> Path:
    return write_ul14(merc_map, tmp_path_factory.mktemp("hard"), n_positions=3, uav_px=48, sat_px=96, seed=0)


def test_json_self_consistent_at_every_scale(hard_set):
    samples = read_ul14_test(hard_set)
    assert [s.name for s in samples] == ["swisstest_150_0001", "swisstest_150_0002", "swisstest_150_0003"]
    scales = ul14_scales_m()
    assert len(scales) == 12 and scales[0] == 180 and scales[-1] == pytest.approx(463)
    for s in samples:
        gps = json.loads((s.uav_path.parents[1] / "GPS_info.json").read_text())
        assert len(s.crops) == 12
        for c, side in zip(s.crops, scales):
            # the label pixel through the corner formula is the UAV position (spec: within 0.5 px; in fact exact)
            dr, dc = err_px(c, s.uav_lat_deg, s.uav_lon_deg)
            assert dr < 0.5 and dc < 0.5 and max(dr, dc) < 0.02, (s.name, c.index, dr, dc)
            assert (c.width_px, c.height_px) == (96, 96)
            # the scale in metres (haversine on R = 6378.137 km reads ~0.2 % short at this latitude)
            assert c.side_m == pytest.approx(side, rel=4e-3)
            info = gps["Satellite"][c.path.name]
            assert info["map_size"] == pytest.approx(side / GROUND_M_PER_PX, rel=2e-3)  # true ground metres
            # the centre offset, the authors' definition: (crop centre - UAV) / (map_size / 2), in [-0.95, 0.95]
            cx, cy = info["center_distribute_X"], info["center_distribute_Y"]
            assert abs(cx) <= 0.95 and abs(cy) <= 0.95
            assert c.label_rc[1] == pytest.approx(48 * (1 - cx), abs=0.05)  # UAV west of the centre when X > 0
            assert c.label_rc[0] == pytest.approx(48 * (1 - cy), abs=0.05)


def test_satellite_crop_is_the_map_at_that_place(hard_set, merc_map):
    s = read_ul14_test(hard_set)[0]
    with Mosaic(merc_map) as mosaic:
        for c in s.crops[::4]:
            image = read_rgb(c.path).astype(np.float32)
            # the map at the place the JSON says: centre and extent from the corner coordinates alone
            lat, lon = c.pixel_to_latlon(c.height_px / 2, c.width_px / 2)
            (e0, e1), _ = mosaic.frame.to_enu(np.array([c.tl_lat_deg, c.br_lat_deg]),
                                              np.array([c.tl_lon_deg, c.br_lon_deg]))
            ref = mosaic.crop(lat, lon, float(e1 - e0), c.width_px)
            ok = ref.valid[3:-3, 3:-3]
            assert ok.mean() > 0.2
            grey, ref_grey = image.mean(axis=2), ref.image.astype(np.float32).mean(axis=2)
            core = grey[3:-3, 3:-3][ok]
            corr = np.corrcoef(core, ref_grey[3:-3, 3:-3][ok])[0, 1]
            shifted = np.corrcoef(core, ref_grey[:-6, :-6][ok])[0, 1]  # the map 3 px off diagonally
            assert corr > 0.9 and shifted < corr - 0.3, (c.index, corr, shifted)
            # padding: off-map pixels hold the crop's mean colour
            if not ref.valid.all():
                pad = image[~ref.valid]
                assert np.abs(pad - image[ref.valid].mean(axis=0)).mean() < 6.0


def test_rendered_view_is_the_map_at_its_gps(merc_map, tmp_path):
    root = write_ul14(merc_map, tmp_path, n_positions=2, uav_px=64, sat_px=32, profile="none", seed=4,
                      scales_m=(200.0,))
    with Mosaic(merc_map) as mosaic:
        for s in read_ul14_test(root):
            uav = read_rgb(s.uav_path).astype(np.float32).mean(axis=2)
            ref = mosaic.crop(s.uav_lat_deg, s.uav_lon_deg, s.uav_footprint_m, 64).image.astype(np.float32).mean(2)
            corr = np.corrcoef(uav.ravel(), ref.ravel())[0, 1]
            off = np.corrcoef(uav[:, 8:].ravel(), ref[:, :-8].ravel())[0, 1]
            assert corr > 0.9 and corr > off + 0.3, (s.name, corr, off)


def test_same_seed_same_dataset(merc_map, tmp_path):
    kw = dict(n_positions=2, uav_px=16, sat_px=16, scales_m=(180.0, 300.0), seed=7)
    a, b = write_ul14(merc_map, tmp_path / "a", **kw), write_ul14(merc_map, tmp_path / "b", **kw)
    for x, y in zip(sorted((a / "test").rglob("*.json")), sorted((b / "test").rglob("*.json"))):
        assert x.read_text() == y.read_text()


def test_train_split(merc_map, tmp_path):
    root = write_ul14(merc_map, tmp_path, n_positions=2, uav_px=32, sat_px=64, split="train")
    folders = sorted((root / "train").iterdir())
    assert [f.name for f in folders] == ["swisstest_0001", "swisstest_0002"]
    for f in folders:
        assert cv2.imread(str(f / "UAV" / "0.JPG")).shape == (32, 32, 3)
        assert cv2.imread(str(f / "Satellite" / "0.tif")).shape == (64, 64, 3)
        gps = json.loads((f / "GPS_info.json").read_text())
        info = gps["Satellite"]["0.tif"]
        crop = UL14SatCrop(0, f / "Satellite" / "0.tif", (32.0, 32.0), info["tl_N"], info["tl_E"], info["br_N"],
                           info["br_E"], info["map_size"], 64, 64)
        assert max(err_px(crop, gps["UAV"]["N"], gps["UAV"]["E"])) < 0.02  # the UAV at the centre
        assert info["map_size"] == pytest.approx(640.0 / GROUND_M_PER_PX, rel=2e-3)


# -- real photos ---------------------------------------------------------------------------------------------------
def seneca_rows(n: int) -> tuple[list[str], list[dict]]:
    with open(SENECA / "flight.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames), [r for _, r in zip(range(n), reader)]


def write_csv(path: Path, header: list[str], rows: list[dict]) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=header, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    return path


@pytest.mark.skipif(not (SENECA / "flight.csv").is_file(), reason="embedded Seneca data absent")
def test_real_photo_mode_on_seneca(tmp_path):
    header, rows = seneca_rows(3)
    gps = write_csv(tmp_path / "flight.csv", header, rows)
    shutil.copy(SENECA / "camera.json", tmp_path / "camera.json")  # hfov from camera.json beside the CSV
    root = write_ul14(SENECA / "ortho_0p30m.tif", tmp_path / "ds", photos_dir=SENECA / "photos", gps_csv=gps,
                      uav_px=64, sat_px=96, place="seneca")
    samples = read_ul14_test(root)
    assert len(samples) == 3
    hfov = json.loads((SENECA / "camera.json").read_text())["hfov_deg"]
    by_photo = {json.loads((s.uav_path.parents[1] / "GPS_info.json").read_text())["UAV"]["photo"]: s
                for s in samples}
    for i, r in enumerate(rows):
        s = by_photo[r["file"]]
        assert s.name == f"seneca_{int(round(float(r['agl_m']) / 10)) * 10}_{i + 1:04d}"
        assert (s.uav_lat_deg, s.uav_lon_deg) == (float(r["center_lat"]), float(r["center_lon"]))
        photo = cv2.cvtColor(cv2.imread(str(SENECA / "photos" / r["file"])), cv2.COLOR_BGR2RGB)
        view = to_north_up(photo, float(r["image_up_azimuth_deg"]), float(r["agl_m"]), hfov, out_px=64)
        assert s.uav_footprint_m == pytest.approx(view.footprint_m)
        uav = read_rgb(s.uav_path)
        assert uav.shape == (64, 64, 3) and np.abs(uav.astype(float) - view.image).mean() < 4.0
        for c in s.crops:
            assert max(err_px(c, s.uav_lat_deg, s.uav_lon_deg)) < 0.02
    # an explicit --hfov-deg wins; without one and without camera.json it is an error naming the CSV
    (tmp_path / "camera.json").unlink()
    with pytest.raises(DatasetError, match=r"flight.csv: camera field of view unknown"):
        write_ul14(SENECA / "ortho_0p30m.tif", tmp_path / "ds2", photos_dir=SENECA / "photos", gps_csv=gps)
    write_ul14(SENECA / "ortho_0p30m.tif", tmp_path / "ds3", photos_dir=SENECA / "photos", gps_csv=gps,
               hfov_deg=hfov, n_positions=1, uav_px=16, sat_px=16, scales_m=(180.0,))
    assert len(read_ul14_test(tmp_path / "ds3")) == 1


# -- bad inputs ----------------------------------------------------------------------------------------------------
def test_bad_inputs_name_the_file(merc_map, tmp_path):
    with pytest.raises(MapOpenError, match=r"nope.tif: map file does not exist"):
        write_ul14(tmp_path / "nope.tif", tmp_path / "out")
    header, rows = seneca_rows(2)
    bad = write_csv(tmp_path / "flight.csv", [h for h in header if h != "agl_m"], rows)
    with pytest.raises(DatasetError, match=r"flight.csv: missing column\(s\) agl_m"):
        write_ul14(merc_map, tmp_path / "out", photos_dir=SENECA / "photos", gps_csv=bad, hfov_deg=70)
    rows[1]["center_lat"] = "north"
    bad = write_csv(tmp_path / "flight2.csv", header, rows)
    with pytest.raises(DatasetError, match=r"flight2.csv:3: column 'center_lat' is not a number"):
        write_ul14(merc_map, tmp_path / "out", photos_dir=SENECA / "photos", gps_csv=bad, hfov_deg=70)
    with pytest.raises(DatasetError, match="needs both"):
        write_ul14(merc_map, tmp_path / "out", photos_dir=SENECA / "photos")
    with pytest.raises(DataError, match="unknown shift profile 'medium'"):
        write_ul14(merc_map, tmp_path / "out", profile="medium")
    write_ul14(merc_map, tmp_path / "out", n_positions=1, uav_px=16, sat_px=16, scales_m=(180.0,))
    with pytest.raises(DatasetError, match=r"out/test: already holds files"):
        write_ul14(merc_map, tmp_path / "out", n_positions=1, uav_px=16, sat_px=16, scales_m=(180.0,))
    write_ul14(merc_map, tmp_path / "out", n_positions=1, uav_px=16, sat_px=16, scales_m=(180.0,), overwrite=True)


def test_cli(merc_map, tmp_path, capsys):
    out = tmp_path / "cli"
    rc = main(["dataset", "ul14", "--map", str(merc_map), "--out", str(out), "--positions", "2", "--uav-px", "32",
               "--sat-px", "32", "--profile", "mild", "--seed", "3"])
    line = capsys.readouterr().out.strip()
    assert rc == 0 and line.startswith("UL14 test: 2 folders x 12 satellite crops") and line.endswith(
        str(out / "test"))
    record = json.loads((out / "navsvc_ul14_test.json").read_text())
    assert record["profile"] == "mild" and record["samples"] == 2 and record["seed"] == 3
    assert len(read_ul14_test(out)) == 2
    rc = main(["dataset", "ul14", "--map", str(tmp_path / "nope.tif"), "--out", str(out)])
    assert rc == 2 and "nope.tif: map file does not exist" in capsys.readouterr().err


def test_min_valid_frac_skips_the_crops_mostly_off_a_small_map(merc_map, tmp_path, capsys):
    """A 150 m map: the 400 m crops are at most (150/400)^2 = 14 % map and are skipped (counted per scale in the
    record), the 60 m crops are kept exactly as without the option (every offset is still drawn)."""
    from tests.conftest import ORIGIN_E, ORIGIN_N, UTM17_EPSG

    small = write_geotiff(tmp_path / "small_map.tif", texture(300, 300, seed=2), ORIGIN_E, ORIGIN_N, 0.5, UTM17_EPSG)
    kw = dict(n_positions=3, uav_px=16, sat_px=32, scales_m=(60.0, 400.0), footprint_m=(30.0, 40.0),
              edge_margin_m=40.0, seed=1)
    full = write_ul14(small, tmp_path / "full", **kw)
    cut = write_ul14(small, tmp_path / "cut", min_valid_frac=0.3, **kw)
    record = json.loads((cut / "navsvc_ul14_test.json").read_text())
    assert record["crops_per_scale"] == [3, 0] and record["crops_skipped_per_scale"] == [0, 3]
    assert record["min_valid_frac"] == 0.3 and "skipped" in record["note"]
    assert "min_valid_frac" not in json.loads((full / "navsvc_ul14_test.json").read_text())
    for a, b in zip(read_ul14_test(full), read_ul14_test(cut)):
        assert [c.index for c in a.crops] == [0, 1] and [c.index for c in b.crops] == [0]
        assert a.crops[0].label_rc == b.crops[0].label_rc
        assert (read_rgb(a.crops[0].path) == read_rgb(b.crops[0].path)).all()
    with pytest.raises(DatasetError, match=r"minimum valid fraction of a crop must be in \[0, 1\], got 1.5"):
        write_ul14(small, tmp_path / "bad", min_valid_frac=1.5, **kw)
    with pytest.raises(DatasetError, match="no UAV position lies on the map"):  # every crop of every sample cut
        write_ul14(small, tmp_path / "none", min_valid_frac=0.99, **{**kw, "scales_m": (400.0,)})
    # the CLI on the 574 m map: the 2000 m crops are under 10 % map
    rc = main(["dataset", "ul14", "--map", str(merc_map), "--out", str(tmp_path / "cli"), "--positions", "2",
               "--uav-px", "16", "--sat-px", "16", "--scales-m", "180:2000", "--min-valid-frac", "0.5"])
    out = capsys.readouterr().out
    record = json.loads((tmp_path / "cli" / "navsvc_ul14_test.json").read_text())
    assert rc == 0 and "crops under 0.5 valid skipped" in out
    assert record["scales_m"] == pytest.approx(list(ul14_scales_m(lo=180.0, hi=2000.0)))
    assert record["crops_per_scale"][-1] == 0 and record["crops_skipped_per_scale"][-1] == 2
    assert sum(record["crops_per_scale"]) + sum(record["crops_skipped_per_scale"]) == 2 * 12
    with pytest.raises(SystemExit):
        main(["dataset", "ul14", "--map", str(merc_map), "--out", str(tmp_path / "x"), "--scales-m", "9:3"])
    assert "want LO:HI (0 < LO < HI) or a comma list of positive metres, got '9:3'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["dataset", "ul14", "--map", str(merc_map), "--out", str(tmp_path / "x"), "--scales-m", "150,-20"])
    assert "got '150,-20'" in capsys.readouterr().err
