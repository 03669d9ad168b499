"""End to end: the emulator and the daemon over a real UDP socket on a short piece of the Seneca flight."""

from __future__ import annotations

import json

import pytest

from navsvc.cli import main
from sim.replay import replay
from sim.sequence import FolderCsvSequence
from tests.conftest import SENECA, copy_seneca_subset

N_FRAMES = 10


@pytest.fixture
def short_flight(tmp_path):
    """The first frames of the embedded flight, with frame 5 replaced by a corrupt file."""
    return copy_seneca_subset(tmp_path / "seneca_short", N_FRAMES, corrupt_index=5)


def test_replay_scores_fixes_and_counts_an_unreadable_frame(short_flight):
    report = replay(FolderCsvSequence(short_flight), SENECA / "ortho_0p30m.tif", localizer="ncc")
    assert report.frames == N_FRAMES and report.unreadable_frames == 1
    # 9 readable frames; the integrity monitor withholds the first fixes taken through the wide gate after the start
    assert 4 <= report.fixes <= N_FRAMES - 1
    assert report.error_m["median"] < 10.0
    assert report.within_m["10"] >= 0.5
    assert report.fps > 0
    bad = report.per_frame[5]
    assert not bad.fixed and bad.error_m is None


def test_cli_replay_writes_report(short_flight, tmp_path, capsys):
    out = tmp_path / "rep"
    rc = main(["replay", str(short_flight), "--map", str(SENECA / "ortho_0p30m.tif"), "--report", str(out)])
    assert rc == 0
    data = json.loads((out / "report.json").read_text())
    for key in ("frames", "fixes", "error_m", "within_m", "fps", "localizer"):
        assert key in data
    assert set(data["error_m"]) >= {"mean", "median", "p95", "max"}
    assert set(data["within_m"]) == {"3", "5", "10", "20", "30", "40", "50"}
    assert data["localizer"] == "ncc" and data["frames"] == N_FRAMES
    printed = capsys.readouterr().out
    assert "within 3 / 5 / 10 / 20 m" in printed and "report.json" in printed


@pytest.mark.parametrize("args, message", [
    (["--map", "/nonexistent/map.tif"], "/nonexistent/map.tif: map file does not exist"),
])
def test_cli_bad_map_is_one_line(short_flight, capsys, args, message):
    rc = main(["replay", str(short_flight), *args])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err == f"navsvc: error: {message}"
