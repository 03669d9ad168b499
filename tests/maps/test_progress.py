"""maps.progress: plain lines every T seconds / N items off a terminal (no control characters), one rewritten line on
a terminal, nothing when INFO is off for its logger."""

from __future__ import annotations

import io
import logging
import time

import pytest

from maps.progress import Progress, format_duration, watching_files


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture()
def info(caplog):
    caplog.set_level(logging.INFO, logger="maps.progress")
    return caplog


def test_plain_lines_every_interval_with_rate_and_eta(info):
    clock, stream = Clock(), io.StringIO()
    p = Progress("replay seneca (ncc)", 100, "frames", every_s=10, stream=stream, clock=clock)
    for done in range(1, 101):
        clock.t += 0.5  # 2 frames/s: a line after the first frame, then every 10 s = 20 frames
        p.update(done, lambda: f"fixes {done}")
    p.finish("fixes 100")
    assert stream.getvalue() == ""  # off a terminal everything goes through logging
    lines = [r.getMessage() for r in info.records if r.name == "maps.progress"]
    assert lines == p.lines and len(lines) == 6  # frames 1, 21, 41, 61, 81 and the end
    assert lines[0] == "replay seneca (ncc): 1/100 frames (1%), fixes 1, 2.00 frames/s, ETA 50 s"
    assert lines[1].startswith("replay seneca (ncc): 21/100 frames (21%), fixes 21, 2.00 frames/s, ETA 40 s")
    assert lines[-1] == "replay seneca (ncc): 100/100 frames (100%), fixes 100, 2.00 frames/s, took 50 s"
    assert not any(c in "".join(lines) for c in "\r\x1b")


def test_every_n_items_and_unknown_total(info):
    clock = Clock()
    p = Progress("map build", None, "tiles", every_s=1e9, every_n=4, stream=io.StringIO(), clock=clock)
    for done in range(1, 10):
        clock.t += 1
        p.update(done)
    p.finish()
    assert p.lines == ["map build: 1 tiles, 1.00 tiles/s, 1 s so far", "map build: 4 tiles, 1.00 tiles/s, 4 s so far",
                       "map build: 8 tiles, 1.00 tiles/s, 8 s so far", "map build: 9 tiles, 1.00 tiles/s, took 9 s"]


def test_a_terminal_gets_one_rewritten_line(info):
    clock, tty = Clock(), Tty()
    p = Progress("train", 10, "steps", stream=tty, clock=clock)
    for done in range(1, 11):
        clock.t += 1
        p.update(done, "loss 0.5")
    p.finish("loss 0.4")
    out = tty.getvalue()
    assert out.count("\r") == 11 and out.endswith("train: 10/10 steps (100%), loss 0.4, 1.00 steps/s, took 10 s"
                                                  "\x1b[K\n")
    assert not [r for r in info.records if r.name == "maps.progress"]  # the terminal line replaces the log lines


def test_silent_when_info_is_off(caplog):
    caplog.set_level(logging.WARNING, logger="maps.progress")
    tty = Tty()
    p = Progress("eval", 3, "pairs", stream=tty, clock=Clock())
    p.update(1)
    p.finish()
    assert tty.getvalue() == "" and p.lines == []


def test_an_exception_ends_the_terminal_line(info):
    clock, tty = Clock(), Tty()
    with pytest.raises(RuntimeError), Progress("x", 2, stream=tty, clock=clock) as p:
        clock.t += 1
        p.update(1)
        raise RuntimeError("boom")
    assert tty.getvalue().endswith("\n")


@pytest.mark.parametrize("seconds, text", [(0, "0 s"), (42.4, "42 s"), (185, "3 min 05 s"), (7620, "2 h 07 min"),
                                           (-1, "?"), (float("inf"), "?"), (float("nan"), "?")])
def test_format_duration(seconds, text):
    assert format_duration(seconds) == text


def test_bad_intervals_are_named():
    with pytest.raises(ValueError, match="every_s must be > 0, got 0"):
        Progress("x", every_s=0)
    with pytest.raises(ValueError, match="every_n must be >= 1, got 0"):
        Progress("x", every_n=0)


def test_watching_files_reports_megabytes_written(info, tmp_path):
    out = tmp_path / "map.tif"
    with watching_files("map build map.tif", out, tick_s=0.01, every_s=1e9) as p:
        (tmp_path / "map.tif.ovr.tmp").write_bytes(b"x" * 2**20)
        time.sleep(0.2)
        (tmp_path / "map.tif.ovr.tmp").unlink()
        out.write_bytes(b"x" * 3 * 2**20)
    assert p.lines[0].startswith("map build map.tif: ") and " MB, " in p.lines[0]
    assert p.lines[-1].startswith("map build map.tif: 3 MB, ") and ", took " in p.lines[-1], p.lines


def test_watching_files_says_nothing_more_after_a_failure(info, tmp_path):
    with pytest.raises(OSError), watching_files("map build x.tif", tmp_path / "x.tif", tick_s=10) as p:
        raise OSError("disk full")
    assert p.lines == []


def test_map_build_reports_its_progress(tmp_path, caplog, capsys):
    from navsvc.cli import main
    from tests.maps.helpers import write_map

    caplog.set_level(logging.INFO, logger="maps.progress")
    a = write_map(tmp_path / "a.tif", 32632, half_m=150.0)
    assert main(["map", "build", "--out", str(tmp_path / "m.tif"), "--inputs", str(a)]) == 0
    lines = [r.getMessage() for r in caplog.records if r.name == "maps.progress"]
    assert lines and lines[-1].startswith("map build m.tif: ") and " MB, " in lines[-1] and "took" in lines[-1]


def test_a_resumed_job_extrapolates_only_the_progress_made_since_it_was_taken_up(info):
    # a training run resumed at step 2200 of 25000 doing 1 step/s: at step 2300, 22700 steps left -> 6 h 18 min, not the
    # (elapsed x remaining / fraction) a whole-run fraction would give
    clock, stream = Clock(), io.StringIO()
    p = Progress("train", 25000, "steps", every_s=10, start=2200, start_fraction=2200 / 25000, stream=stream,
                 clock=clock)
    clock.t += 100.0
    line = p.text(2300, fraction=2300 / 25000)
    assert line.endswith("1.00 steps/s, ETA 6 h 18 min")
    assert Progress("x", 100, start=20).start_fraction == pytest.approx(0.2)  # from the count when not given
    with pytest.raises(ValueError, match="start_fraction"):
        Progress("x", 100, start_fraction=1.5)
