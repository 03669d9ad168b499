"""``navsvc replay`` reports progress: a plain line after the first frame and every 10 s, and the final line with
frames, fixes, the median error so far, frames/s; ``-q`` turns it off."""

from __future__ import annotations

import logging

import pytest

from navsvc.cli import main
from tests.conftest import ORIGIN_E, ORIGIN_N, UTM17_EPSG, texture, write_geotiff


@pytest.fixture(scope="module")
def small_map(tmp_path_factory):
    path = tmp_path_factory.mktemp("progress") / "small.tif"
    return write_geotiff(path, texture(300, 300, seed=5), ORIGIN_E, ORIGIN_N, 0.5, UTM17_EPSG)


ARGS = ["--synthetic", "--frames", "3", "--image-px", "320x240", "--alt-m", "30", "--speed-mps", "5", "--no-plots"]


@pytest.mark.timeout(120)
def test_replay_prints_progress_lines(small_map, caplog, capsys):
    caplog.set_level(logging.INFO, logger="maps.progress")  # the capture handler; main sets the logger
    assert main(["replay", "--map", str(small_map), *ARGS]) == 0
    lines = [r.getMessage() for r in caplog.records if r.name == "maps.progress"]
    assert lines[0].startswith("replay synthetic") and "0/3 frames (0%), fixes 0" in lines[0], lines
    last = lines[-1]
    assert "3/3 frames (100%), fixes " in last and "median error " in last and "frames/s, took " in last, last
    assert "\r" not in "".join(lines)


@pytest.mark.timeout(120)
def test_quiet_replay_prints_none(small_map, caplog, capsys):
    caplog.set_level(logging.INFO, logger="maps.progress")  # the capture handler; main sets the logger
    assert main(["-q", "replay", "--map", str(small_map), *ARGS]) == 0
    assert not [r for r in caplog.records if r.name == "maps.progress"]
