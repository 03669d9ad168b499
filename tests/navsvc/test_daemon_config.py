"""Config validation (errors name the key and the value), CLI overrides, --print-config, the examples, and the
camera model / roll-pitch rejection in preprocessing."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from navsvc.camera import CameraModel
from navsvc.cli import main
from navsvc.config import config_to_toml, config_from_dict, load_config
from navsvc.errors import ConfigError
from navsvc.preprocess import prepare_view, tilt_exceeded
from navsvc.service import check_config

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.mark.parametrize("data, match", [
    ({"estimator": {"accel_psd": -2}}, r"\[estimator\]: accel_psd must be > 0, got -2"),
    ({"estimator": {"accept_confidence": 1.5}}, r"accept_confidence must be in \[0, 1\], got 1.5"),
    ({"estimator": {"search_side_m": 500, "max_search_side_m": 400}}, r"max_search_side_m must be >= .*got 400"),
    ({"estimator": {"sigma_scale": {"ncc": 0}}}, r"sigma_scale must be a table of positive numbers, got \{'ncc': 0\}"),
    ({"estimator": {"init_lat_deg": 95.0, "init_lon_deg": 0.0}}, r"init_lat_deg must be .*got 95.0"),
    ({"estimator": {"init_lat_deg": 45.0}}, r"init_lat_deg and init_lon_deg go together"),
    ({"camera": {"hfov_deg": 200}}, r"\[camera\]: hfov_deg must be in \(0, 180\), got 200"),
    ({"camera": {"timestamps": "exif"}}, r"timestamps must be read, mtime or csv:PATH, got 'exif'"),
    ({"outputs": {"enabled": ["gps_input", "mavros"]}}, r"\[outputs\]: enabled must be .*got \['gps_input', 'mavros'\]"),
    ({"logging": {"format": "xml"}}, r"format must be human or json, got 'xml'"),
    ({"link": {"component_id": 300}}, r"component_id must be in \[2, 255\] .*, got 300"),
    ({"link": {"component_id": 1}}, r"component_id must be in \[2, 255\] \(1 is MAV_COMP_ID_AUTOPILOT1.*got 1"),
    ({"estimator": {"lost_after": "five"}}, r"lost_after must be int, got 'five'"),
    ({"gnss": {}}, r"unknown section\(s\) gnss"),
    ({"map": {"in_memory_mb": -1}}, r"\[map\]: in_memory_mb must be >= 0, got -1"),
])
def test_config_errors_name_the_key_and_the_value(data, match):
    with pytest.raises(ConfigError, match=match):
        config_from_dict(data)


def test_file_errors_name_the_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[estimator]\ngate_d2 = 0\n")
    with pytest.raises(ConfigError, match=r"bad.toml \[estimator\]: gate_d2 must be > 0, got 0"):
        load_config(p)


def test_start_checks_required_keys():
    with pytest.raises(ConfigError, match=r"\[map\] path is required"):
        check_config(config_from_dict({"camera": {"source": "folder:x"}}))
    with pytest.raises(ConfigError, match=r"\[camera\] source is required"):
        check_config(config_from_dict({"map": {"path": "m.tif"}}))


def test_print_config_shows_the_effective_config_with_overrides(tmp_path, capsys):
    p = tmp_path / "n.toml"
    p.write_text('[map]\npath = "m.tif"\n[estimator]\naccel_psd = 3.0\n')
    rc = main(["run", "--config", str(p), "--print-config", "--link", "tcp:127.0.0.1:5760", "--output", "gps_input",
               "--output", "odometry", "--set", "estimator.lost_after=7", "--init-lat", "41.0", "--init-lon", "-83.3"])
    assert rc == 0
    text = capsys.readouterr().out
    data = tomllib.loads(text)
    assert data["map"]["path"] == "m.tif" and data["estimator"]["accel_psd"] == 3.0
    assert data["link"]["address"] == "tcp:127.0.0.1:5760" and data["outputs"]["enabled"] == ["gps_input", "odometry"]
    assert data["estimator"]["lost_after"] == 7 and data["estimator"]["init_lat_deg"] == 41.0
    assert data["estimator"]["sigma_scale"]["ncc"] > 0
    assert config_from_dict(data) == load_config(p, overrides=["link.address='tcp:127.0.0.1:5760'",
                                                                 "outputs.enabled=['gps_input', 'odometry']",
                                                                 "estimator.lost_after=7",
                                                                 "estimator.init_lat_deg=41.0",
                                                                 "estimator.init_lon_deg=-83.3"])


def test_cli_bad_value_is_one_line(capsys):
    rc = main(["run", "--print-config", "--set", "estimator.max_tilt_deg=120"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err == ("navsvc: error: --set estimator.max_tilt_deg=120 [estimator]: max_tilt_deg must be in "
                               "(0, 90], got 120")


@pytest.mark.parametrize("name", ["sitl-arducopter.toml", "sitl-px4.toml"])
def test_examples_are_complete_and_valid(name):
    cfg = load_config(EXAMPLES / name)
    check_config(cfg)
    raw = tomllib.loads((EXAMPLES / name).read_text())
    for section, values in tomllib.loads(config_to_toml(cfg)).items():  # every key is documented in the example
        for key in values:
            assert key in raw.get(section, {}), f"{name}: [{section}] {key} missing"


def test_tilt_rejection_and_camera_model():
    assert tilt_exceeded(16.0, 0.0, 15.0) and tilt_exceeded(0.0, -16.0, 15.0) and not tilt_exceeded(5, -5, 15)
    assert tilt_exceeded(float("nan"), 0.0, 15.0)
    img = np.full((480, 640, 3), 100, np.uint8)
    cam = CameraModel(hfov_deg=60.0, mount_pitch_deg=10.0)
    assert prepare_view(img, cam, 0.0, 0.0, 6.0, 50.0, max_tilt_deg=15.0) is None  # 6 + 10 deg mount pitch
    assert prepare_view(img, cam, 0.0, 0.0, 0.0, 50.0, max_tilt_deg=15.0) is not None
    k = CameraModel(fx=320.0, dist=(-0.2, 0.05, 0.0, 0.0, 0.0))
    assert k.hfov_for(640) == pytest.approx(90.0)
    out = k.undistort(img)
    assert out.shape == img.shape and k.distorted
    with pytest.raises(ConfigError, match=r"fx must be > 0, got 0.0"):
        CameraModel(dist=(0.1, 0, 0, 0, 0))
