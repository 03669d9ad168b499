"""Closed loop (sim.closed_loop): the drift model and the vehicle's 2-state filter on their own (Kalman gain, a
constant velocity error learnt from fixes, the position innovation gate, the covariance against the drift model's
own statistics), then a piece of the Seneca flight where the accepted navsvc fixes keep the vehicle inside a 20 m
corridor that dead reckoning with the same drift leaves.

Why the Seneca test raises EK3_CHECK_SCALE: navsvc reports an honest 1-sigma of 5-23 m on this flight, and EKF3's
default check (hAcc <= 5 m x EK3_CHECK_SCALE / 100) refuses every fix, so at the defaults the closed loop is pure
dead reckoning (checked too). EK3_CHECK_SCALE = 1000 admits hAcc up to 50 m; HDOP (sigma x 0.2) exceeds EKF3's fixed
2.5 above 12.5 m, so that check is switched off as well (EK3_GPS_CHECK without bit 1), as a user who accepts visual
fixes of this quality would do knowingly.

The whole flight is not asserted to stay inside the corridor: with the default drift (0.3 m/s bias, 0.02 m/s/sqrt(s)
random walk, seed 0) the filter's drift peaks at 27.5 m at the end of the 84 s stretch without an accepted fix
(t = 484 -> 568 s), where the filter's own 1-sigma (DRMS) has grown to 24.9 m: see the README."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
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


def test_dead_reckoning_drift_is_the_integrated_bias_and_a_fix_pulls_by_the_kalman_gain():
    items = straight_items(3, 5.0)
    loop = ClosedLoop(ClosedLoopConfig(bias_mps=0.5, bias_azimuth_deg=90.0, random_walk_mps_per_sqrt_s=0.0), items)
    loop.advance(items[2])  # 10 s east-biased
    loop.record()
    s = loop.samples[-1]
    assert s["t_s"] == pytest.approx(10.0) and s["fix"] is None
    assert s["dead_reckoning_m"] == pytest.approx(5.0, abs=1e-6) and s["navsvc_m"] == pytest.approx(5.0, abs=1e-6)
    # covariance of [position, velocity error] per axis after 10 s: F P0 F^T with F = [[1, -10], [0, 1]]
    p0, v0 = 2.0 ** 2 / 2, 0.5 ** 2 / 2
    assert loop.P == pytest.approx(np.array([[p0 + 100 * v0, -10 * v0], [-10 * v0, v0]]), rel=1e-6)
    assert loop.var_m2 == pytest.approx(p0 + 100 * v0)
    sigma = 4.0
    s_pos = loop.P[0, 0] + sigma ** 2 / 2
    k_pos, k_vel = loop.P[0, 0] / s_pos, loop.P[1, 0] / s_pos
    assert loop.correct(items[2].truth_lat_deg, items[2].truth_lon_deg, sigma)  # a perfect fix reported at 4 m
    loop.record()
    assert loop.samples[-1]["navsvc_m"] == pytest.approx(5.0 * (1 - k_pos), abs=1e-6)
    assert loop.samples[-1]["fix"] == "used" and loop.samples[-1]["dead_reckoning_m"] == pytest.approx(5.0, abs=1e-6)
    # the estimate ran 5 m east of the fix: the velocity error estimate moves east by -k_vel x 5 (k_vel < 0)
    assert k_vel < 0 and loop.bias_est == pytest.approx([-k_vel * 5.0, 0.0], abs=1e-6)
    c = loop.summary()
    assert c["fixes_used"] == 1 and c["fixes_gated"] == 0
    assert c["dead_reckoning"]["max_drift_m"] == pytest.approx(5.0, abs=1e-6)
    assert c["dead_reckoning"]["max_drift_t_s"] == pytest.approx(10.0)
    assert c["navsvc"]["within_corridor"] and c["drift"]["bias_azimuth_deg"] == 90.0
    assert c["drift"]["pos_gate_sigma"] == 5.0
    assert c["filter"]["velocity_error_true_mps"] == pytest.approx([0.5, 0.0], abs=1e-9)
    assert loop.correct(items[2].truth_lat_deg, items[2].truth_lon_deg, None) is False  # no usable sigma: skipped
    assert loop.summary()["fixes_used"] == 1
    with pytest.raises(SimConfigError, match="closed loop corridor_m must be > 0, got -1"):
        ClosedLoopConfig(corridor_m=-1.0)
    with pytest.raises(SimConfigError, match="closed loop pos_gate_sigma must be > 0, got 0"):
        ClosedLoopConfig(pos_gate_sigma=0.0)


def fly_with_fixes(config: ClosedLoopConfig, items: list[SequenceItem], fix_every: int, until: int,
                   sigma_m: float = 5.0) -> ClosedLoop:
    """Advance over all ``items``, with a perfect fix (the truth) at every ``fix_every``-th frame before ``until``."""
    loop = ClosedLoop(config, items)
    for it in items:
        loop.advance(it)
        if it.index < until and it.index % fix_every == 0:
            loop.correct(it.truth_lat_deg, it.truth_lon_deg, sigma_m)
        loop.record()
    return loop


def test_a_constant_velocity_error_is_learnt_from_sparse_fixes_and_a_long_gap_drifts_little():
    # 10 s frames, a fix every 20 s for 300 s, then 120 s without fixes; 0.3 m/s bias towards north-east, no walk
    items = straight_items(43, 10.0)
    cfg = ClosedLoopConfig(bias_mps=0.3, bias_azimuth_deg=45.0, random_walk_mps_per_sqrt_s=0.0)
    loop = fly_with_fixes(cfg, items, fix_every=2, until=31)
    truth_v = 0.3 * np.array([math.sin(math.radians(45.0)), math.cos(math.radians(45.0))])
    assert loop.bias_est == pytest.approx(truth_v, abs=0.02)
    c = loop.summary()
    at_gap = next(s for s in c["per_frame"] if s["t_s"] == pytest.approx(300.0))
    growth = c["per_frame"][-1]["navsvc_m"] - at_gap["navsvc_m"]
    # without a velocity state the estimate would drift the whole bias x gap = 36 m over the 120 s gap
    assert growth < 0.1 * 0.3 * 120.0
    assert c["navsvc"]["max_drift_m"] < 10.0 and c["dead_reckoning"]["max_drift_m"] == pytest.approx(0.3 * 420.0)
    assert c["fixes_used"] == 16 and c["fixes_gated"] == 0
    assert c["filter"]["velocity_error_sigma_mps"] < 0.02  # and the filter knows it learnt it


def test_a_fix_beyond_the_position_innovation_gate_is_refused_and_counted():
    items = straight_items(32, 10.0)
    cfg = ClosedLoopConfig(bias_mps=0.3, bias_azimuth_deg=90.0, random_walk_mps_per_sqrt_s=0.0)
    loop = fly_with_fixes(cfg, items, fix_every=1, until=31)
    loop.advance(items[31])
    sigma = 5.0
    s_axis = loop.P[0, 0] + sigma ** 2 / 2
    limit = 5.0 * math.sqrt(2.0 * s_axis)  # EKF3: |innovation|^2 < gate^2 (S_e + S_n), gate 5 (EK3_POS_I_GATE 500)

    def fix_at(offset_north_m: float) -> tuple[float, float]:
        lat, lon = loop.frame.to_latlon(float(loop.nav[0]), float(loop.nav[1] + offset_north_m))
        return float(lat), float(lon)

    # the fixes below lie north of the current estimate by the given offset: that offset is the innovation
    before, bias_before = loop.nav.copy(), loop.bias_est.copy()
    assert loop.correct(*fix_at(1.02 * limit), sigma) is False
    loop.record()
    assert loop.nav == pytest.approx(before) and loop.bias_est == pytest.approx(bias_before)
    assert loop.samples[-1]["fix"] == "gated"
    c = loop.summary()
    assert c["fixes_gated"] == 1 and c["fixes_used"] == 31
    assert loop.correct(*fix_at(0.98 * limit), sigma) is True  # just inside the gate: fused
    assert loop.summary()["fixes_used"] == 32
    ungated = fly_with_fixes(ClosedLoopConfig(bias_mps=0.3, bias_azimuth_deg=90.0, random_walk_mps_per_sqrt_s=0.0,
                                              pos_gate_sigma=math.inf), items[:31], fix_every=1, until=31)
    lat, lon = ungated.frame.to_latlon(float(ungated.nav[0]), float(ungated.nav[1]) + 200.0)
    assert ungated.correct(float(lat), float(lon), sigma) is True  # no gate: even 200 m off is fused


def test_the_filter_covariance_matches_the_drift_models_own_statistics():
    # no fixes: the navsvc estimate is dead reckoning, its error per axis has variance
    # bias^2/2 t^2 + q^2 t^3/3 (+ the initial sigma the filter assumes); check over many seeds
    items = straight_items(3, 10.0)
    cfg = dict(bias_mps=0.1, random_walk_mps_per_sqrt_s=0.1, init_sigma_m=0.0, step_s=0.5)
    errs = []
    for seed in range(300):
        loop = ClosedLoop(ClosedLoopConfig(seed=seed, **cfg), items)
        loop.advance(items[2])
        truth = np.array(loop.frame.to_enu(items[2].truth_lat_deg, items[2].truth_lon_deg), float)
        errs.append(loop.nav - truth)
    var = float(np.mean(np.square(errs)))
    t = 20.0
    assert loop.P[0, 0] == pytest.approx(0.1 ** 2 / 2 * t ** 2 + 0.1 ** 2 * t ** 3 / 3, rel=1e-6)
    assert var == pytest.approx(loop.P[0, 0], rel=0.2)  # 600 samples: about 6 % standard error, walk steps 0.5 s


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
    assert data["accepted_fixes"] >= 9 and c["fixes_used"] + c["fixes_gated"] == data["accepted_fixes"]
    assert c["corridor_m"] == 20.0 and c["drift"]["bias_mps"] == 0.3 and c["drift"]["seed"] == 0
    assert c["navsvc"]["within_corridor"] and c["navsvc"]["max_drift_m"] < 20.0
    assert not c["dead_reckoning"]["within_corridor"] and c["dead_reckoning"]["max_drift_m"] > 25.0
    span_s = data["per_frame"][-1]["t_s"] - data["per_frame"][0]["t_s"]
    assert c["dead_reckoning"]["final_drift_m"] == pytest.approx(0.3 * span_s, rel=0.35)  # bias x time, +- walk
    assert len(c["per_frame"]) == N_FRAMES
    assert all(s["navsvc_m"] <= c["navsvc"]["max_drift_m"] + 1e-9 for s in c["per_frame"])
    assert sum(s["fix"] == "used" for s in c["per_frame"]) == c["fixes_used"]
    assert data["per_frame"][0]["t_s"] <= c["navsvc"]["max_drift_t_s"] <= data["per_frame"][-1]["t_s"]


@pytest.mark.timeout(120)
def test_at_the_prearm_ekf3_checks_only_the_rare_tight_fix_is_accepted_and_the_loop_drifts(seneca_piece):
    report = replay(FolderCsvSequence(seneca_piece), ORTHO, localizer="ncc", closed_loop=ClosedLoopConfig(),
                    autopilot_params={"EMU_PREARM_GPS_CHECKS": 1})
    c = report.closed_loop
    # EKF3's hAcc check (5 m x EK3_CHECK_SCALE 100 %) on every sample, as before arming, refuses the fixes whose
    # reported 1-sigma is wider
    assert report.fixes >= 9 and report.accepted_fixes <= 0.2 * report.fixes
    assert set(report.rejected) == {"hacc"} and sum(report.rejected.values()) >= 0.8 * report.fixes
    assert c["fixes_used"] + c["fixes_gated"] == report.accepted_fixes
    assert not c["navsvc"]["within_corridor"]


@pytest.mark.timeout(180)
def test_the_whole_embedded_flight_stays_in_the_corridor_with_navsvc_and_leaves_it_without():
    """Issue 7's closed loop on the whole embedded flight, under a velocity-bias drift (0.3 m/s, no random walk)
    and EKF3's hAcc check scaled to accept navsvc's honest sigmas. Under the default model (plus a 0.02 m/s/sqrt(s)
    walk) the corridor is not held (README: 23.9 m), because of the flight's 73 s gap between two photos."""
    report = replay(FolderCsvSequence(SENECA), ORTHO, localizer="ncc",
                    autopilot_params={"EK3_CHECK_SCALE": 1000, "EK3_GPS_CHECK": 29},
                    closed_loop=ClosedLoopConfig(random_walk_mps_per_sqrt_s=0.0))
    c = report.closed_loop
    assert report.accepted_fixes >= 60 and c["fixes_used"] + c["fixes_gated"] == report.accepted_fixes
    assert c["navsvc"]["within_corridor"] and c["navsvc"]["max_drift_m"] < 20.0
    assert not c["dead_reckoning"]["within_corridor"] and c["dead_reckoning"]["max_drift_m"] > 100.0
