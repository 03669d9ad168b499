"""``navsvc train --steps/--minutes`` replace the config's schedule (both: whichever ends first), say so at the start,
and training reports its progress (step, loss, samples/s, ETA)."""

from __future__ import annotations

import csv
import json
import logging

import pytest

from model.errors import ConfigError
from model.train_config import TrainConfig, schedule_text, with_schedule
from navsvc.cli import main
from tests.conftest import ORIGIN_E, ORIGIN_N, UTM17_EPSG, texture, write_geotiff


@pytest.mark.parametrize("steps, minutes, want", [
    (None, None, (10_000, 80.0, None, "80 min of training time")),
    (4, None, (4, None, None, "4 steps")),
    (None, 5.0, (10_000, 5.0, None, "5 min of training time")),
    (40, 5.0, (40, 5.0, 40, "5 min of training time or 40 steps, whichever ends first")),
])
def test_the_command_line_replaces_the_configs_schedule(steps, minutes, want):
    cfg = with_schedule(TrainConfig(minutes=80.0), steps, minutes)
    assert (cfg.steps, cfg.minutes, cfg.max_steps, schedule_text(cfg)) == want


@pytest.mark.parametrize("field, value, message", [("steps", 0, "steps must be an integer >= 1, got 0"),
                                                   ("minutes", -1.0, "minutes must be > 0, got -1.0"),
                                                   ("max_steps", 0, "max_steps must be an integer >= 1, got 0")])
def test_bad_schedules_are_named(field, value, message):
    with pytest.raises(ConfigError, match=message):
        TrainConfig(**{field: value}).validate()


def _config(tmp_path):
    tif = write_geotiff(tmp_path / "a.tif", texture(500, 500, seed=1), ORIGIN_E, ORIGIN_N, 1.0, UTM17_EPSG)
    config = tmp_path / "c.json"
    config.write_text(json.dumps({"arch": "osfpi_s", "maps": [str(tif)], "out_dir": str(tmp_path / "run"),
                                  "m_per_px": 1.0, "uav_px": 48, "sat_px": 192, "batch_size": 2, "minutes": 80,
                                  "warmup_steps": 1, "log_every": 1, "threads": 1}))
    return config


def _steps(tmp_path) -> list[int]:
    return [int(r["step"]) for r in csv.DictReader(open(tmp_path / "run" / "metrics.csv"))]


@pytest.mark.timeout(120)
def test_train_steps_wins_over_the_configs_minutes(tmp_path, capsys, caplog):
    config = _config(tmp_path)
    caplog.set_level(logging.INFO, logger="maps.progress")
    assert main(["train", "--config", str(config), "--steps", "4", "--device", "cpu"]) == 0
    out = capsys.readouterr().out
    assert f"schedule: 4 steps (from the command line, replacing {config}'s 80 min of training time)" in out, out
    assert _steps(tmp_path) == [1, 2, 3, 4]
    lines = [r.getMessage() for r in caplog.records if r.name == "maps.progress"]
    assert lines[0].startswith("train osfpi_s: 1/4 steps (25%), loss ") and "samples/s" in lines[0], lines
    assert lines[-1].startswith("train osfpi_s: 4/4 steps (100%), loss ") and "took" in lines[-1], lines


@pytest.mark.timeout(120)
def test_train_steps_and_minutes_stop_at_whichever_ends_first(tmp_path, capsys):
    config = _config(tmp_path)
    assert main(["train", "--config", str(config), "--steps", "2", "--minutes", "30", "--device", "cpu"]) == 0
    out = capsys.readouterr().out
    assert "schedule: 30 min of training time or 2 steps, whichever ends first (from the command line" in out, out
    assert _steps(tmp_path) == [1, 2]
