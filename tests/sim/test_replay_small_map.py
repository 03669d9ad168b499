"""Replays over a map smaller than the default search window (300-600 m), through the daemon and the emulator on a
real UDP socket, and ``navsvc replay --set`` reaching the estimator."""

from __future__ import annotations

import logging

import pytest

import sim.replay
from navsvc.cli import main
from sim.replay import replay
from sim.synthetic import CameraSpec, SyntheticFlight, SyntheticSequence, YawSpec
from tests.conftest import ORIGIN_E, ORIGIN_N, UTM17_EPSG, texture, write_geotiff

N_FRAMES = 8


@pytest.fixture(scope="module")
def small_map(tmp_path_factory):
    """150 m x 150 m of texture at 0.5 m/px (UTM 17N)."""
    path = tmp_path_factory.mktemp("small") / "small.tif"
    return write_geotiff(path, texture(300, 300, seed=5), ORIGIN_E, ORIGIN_N, 0.5, UTM17_EPSG)


@pytest.fixture(scope="module")
def flight(small_map, tmp_path_factory):
    """Eight level frames at 2 Hz, 30 m above the small map (45 m of ground across), heading along the track."""
    spec = SyntheticFlight(alt_agl_m=30.0, speed_mps=5.0, frame_rate_hz=2.0, n_frames=N_FRAMES,
                           yaw=YawSpec("along_track"), camera=CameraSpec(73.7, 320, 240))
    return SyntheticSequence(small_map, spec, cache_dir=tmp_path_factory.mktemp("syn") / "frames")


@pytest.mark.timeout(120)
def test_a_map_smaller_than_the_default_window_gives_fixes(flight, small_map):
    """Before, every frame ended as `map_edge` (a 300 m window is 25 % on a 150 m map) and nothing was sent."""
    report = replay(flight, small_map, localizer="ncc")
    assert report.frames == N_FRAMES and report.fixes >= N_FRAMES - 1
    assert report.error_m["median"] < 2.0 and report.within_m["5"] >= (N_FRAMES - 1) / N_FRAMES
    assert report.daemon_errors == 0


@pytest.mark.timeout(120)
def test_cli_set_reaches_the_estimator_in_replay(small_map, monkeypatch, capsys, caplog):
    daemons = []

    class Recording(sim.replay.NavDaemon):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            daemons.append(self)

    monkeypatch.setattr(sim.replay, "NavDaemon", Recording)
    caplog.set_level(logging.INFO, logger="navsvc.daemon")
    rc = main(["replay", "--synthetic", "--map", str(small_map), "--frames", "2", "--image-px", "320x240",
               "--alt-m", "30", "--speed-mps", "5", "--set", "estimator.search_side_m=100",
               "--set", "estimator.max_search_side_m=120", "--set", "estimator.accel_psd=3",
               "--output", "gps_input"])
    assert rc == 0 and "fixes (GPS_INPUT received)" in capsys.readouterr().out
    (daemon,) = daemons
    est = daemon.estimator
    assert (est.config.search_side_m, est.config.max_search_side_m, est.config.accel_psd) == (100.0, 120.0, 3.0)
    assert (est.side_lo_m, est.side_hi_m) == (100.0, 120.0)
    assert any("search window side 100-120 m" in r.getMessage() for r in caplog.records)


def test_cli_set_errors_name_the_key(small_map, capsys):
    rc = main(["replay", "--synthetic", "--map", str(small_map), "--frames", "2",
               "--set", "estimator.max_search_side_m=150"])
    err = capsys.readouterr().err
    assert rc == 2 and "max_search_side_m must be >= search_side_m (300.0), got 150.0" in err
