"""Closed loop (sim.closed_loop): the drift model and the blend on their own, then a piece of the Seneca flight where
the accepted navsvc fixes keep the vehicle inside a 20 m corridor that dead reckoning with the same drift leaves.

Why the Seneca test raises EK3_CHECK_SCALE: navsvc reports an honest 1-sigma of 5-23 m on this flight, and EKF3's
default check (hAcc <= 5 m x EK3_CHECK_SCALE / 100) refuses every fix, so at the defaults the closed loop is pure
dead reckoning (checked too). EK3_CHECK_SCALE = 1000 admits hAcc up to 50 m; HDOP (sigma x 0.2) exceeds EKF3's fixed
2.5 above 12.5 m, so that check is switched off as well (EK3_GPS_CHECK without bit 1), as a user who accepts visual
fixes of this quality would do knowingly."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from navsvc.cli import main
from sim.closed_loop import ClosedLoop, ClosedLoopConfig
from sim.errors import SimConfigError
from sim.replay import replay
from sim.sequence import FolderCsvSequence, SequenceItem
from tests.conftest import SENECA, copy_seneca_subset

ORTHO = SENECA / "ortho_0p30m.tif"
LOOSE = {"EK3_CHECK_SCALE": 1000, "EK3_GPS_CHECK": 31 & ~2}
START, N_FRAMES = 21, 15  # frames 21..35 of the flight (112 s), where ncc tracks with one gap


def straight_items(n: int, dt_s: float) -> list[SequenceItem]:
    """A vehicle flying north at 10 m/s (about 9e-5 deg of latitude a second)."""
    return [SequenceItem(i, int(i * dt_s * 1e6), Path(f"{i}.png"), 41.0 + i * dt_s * 10.0 / 111_000, -83.0, 0.0,
                         80.0, None) for i in range(n)]


def test_dead_reckoning_drift_is_the_integrated_bias_and_a_fix_pulls_by_the_gain():
    items = straight_items(3, 5.0)
    loop = ClosedLoop(ClosedLoopConfig(bias_mps=0.5, bias_azimuth_deg=90.0, random_walk_mps_per_sqrt_s=0.0), items)
    loop.advance(items[2])  # 10 s east-biased
    loop.record()
    s = loop.samples[-1]
    assert s["t_s"] == pytest.approx(10.0)
    assert s["dead_reckoning_m"] == pytest.approx(5.0, abs=1e-6) and s["navsvc_m"] == pytest.approx(5.0, abs=1e-6)
    var, sigma = loop.var_m2, 4.0
    gain = var / (var + sigma ** 2 / 2)
    loop.correct(items[2].truth_lat_deg, items[2].truth_lon_deg, sigma)  # a perfect fix reported at 4 m
    loop.record()
    assert loop.samples[-1]["navsvc_m"] == pytest.approx(5.0 * (1 - gain), abs=1e-6)
    assert loop.samples[-1]["dead_reckoning_m"] == pytest.approx(5.0, abs=1e-6)
    c = loop.summary()
    assert c["fixes_used"] == 1 and c["dead_reckoning"]["max_drift_m"] == pytest.approx(5.0, abs=1e-6)
    assert c["navsvc"]["within_corridor"] and c["drift"]["bias_azimuth_deg"] == 90.0
    with pytest.raises(SimConfigError, match="closed loop corridor_m must be > 0, got -1"):
        ClosedLoopConfig(corridor_m=-1.0)


@pytest.fixture(scope="module")
def seneca_piece(tmp_path_factory):
    return copy_seneca_subset(tmp_path_factory.mktemp("cl") / "seneca_piece", N_FRAMES, start=START)


@pytest.mark.timeout(120)
def test_accepted_fixes_keep_the_vehicle_in_the_corridor_dead_reckoning_leaves_it(seneca_piece, tmp_path, capsys):
    out = tmp_path / "rep"
    argv = ["replay", str(seneca_piece), "--map", str(ORTHO), "--closed-loop", "--report", str(out), "--no-plots"]
    for name, value in LOOSE.items():
        argv += ["--param", f"{name}={value}"]
    assert main(argv) == 0
    assert "closed loop: max drift m (corridor 20 m)" in capsys.readouterr().out
    data = json.loads((out / "report.json").read_text())
    c = data["closed_loop"]
    assert data["accepted_fixes"] >= 10 and c["fixes_used"] == data["accepted_fixes"]
    assert c["corridor_m"] == 20.0 and c["drift"]["bias_mps"] == 0.3 and c["drift"]["seed"] == 0
    assert c["navsvc"]["within_corridor"] and c["navsvc"]["max_drift_m"] < 20.0
    assert not c["dead_reckoning"]["within_corridor"] and c["dead_reckoning"]["max_drift_m"] > 25.0
    span_s = data["per_frame"][-1]["t_s"] - data["per_frame"][0]["t_s"]
    assert c["dead_reckoning"]["final_drift_m"] == pytest.approx(0.3 * span_s, rel=0.35)  # bias x time, +- walk
    assert len(c["per_frame"]) == N_FRAMES
    assert all(s["navsvc_m"] <= c["navsvc"]["max_drift_m"] + 1e-9 for s in c["per_frame"])


@pytest.mark.timeout(120)
def test_at_the_default_ekf3_checks_no_fix_is_accepted_and_the_loop_is_dead_reckoning(seneca_piece):
    report = replay(FolderCsvSequence(seneca_piece), ORTHO, localizer="ncc", closed_loop=ClosedLoopConfig())
    c = report.closed_loop
    assert report.fixes >= 10 and report.accepted_fixes == 0 and c["fixes_used"] == 0
    assert math.isclose(c["navsvc"]["max_drift_m"], c["dead_reckoning"]["max_drift_m"], abs_tol=1e-9)
    assert not c["navsvc"]["within_corridor"]
