"""The replay report's metrics (sim.metrics) and plots (sim.plots): hand-made cases for each definition, then a real
replay of a Seneca piece whose report.json is recomputed independently from its per-frame results."""

from __future__ import annotations

import dataclasses
import json
import math

import cv2
import numpy as np
import pytest
from pyproj import Geod

from sim import metrics
from sim.plots import TRUTH_BGR, write_plots
from sim.replay import replay
from sim.sequence import FolderCsvSequence, LabelWindow
from tests.conftest import SENECA, copy_seneca_subset

ORTHO = SENECA / "ortho_0p30m.tif"
GEOD = Geod(ellps="WGS84")
N_FRAMES = 10
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_lock_losses_from_states_else_from_fix_gaps():
    states = ["INIT", "TRACKING", "TRACKING", "DEGRADED", "TRACKING", "LOST", "LOST", "TRACKING"]
    fixed = [True, True, False, False, True, False, False, True]
    assert metrics.lock_losses(states, fixed) == (2, "daemon_state")
    assert metrics.lock_losses([None] + states[1:], fixed) == (2, "fix_gaps")  # True->False at 1->2 and 4->5
    assert metrics.lock_losses([None, None], [True, True]) == (0, "fix_gaps")


def test_time_to_first_fix_cep_and_within():
    assert metrics.time_to_first_fix_s([0.0, 2.0, 5.5, 7.0], [False, False, True, True]) == 5.5
    assert metrics.time_to_first_fix_s([3.0, 4.0], [True, False]) == 0.0
    assert metrics.time_to_first_fix_s([0.0, 1.0], [False, False]) is None
    errors = [1.0, 2.0, 3.0, 4.0, 100.0]
    assert metrics.cep_m(errors, 50) == 3.0 and metrics.cep_m([], 95) is None
    assert metrics.cep_m(errors, 95) == pytest.approx(4.0 + 0.8 * 96.0)  # linear between the 4th and 5th
    w = metrics.within_fractions(errors, frames=10)
    assert list(w) == ["3", "5", "10", "20", "30", "40", "50"]
    assert (w["3"], w["5"], w["50"]) == (0.2, 0.4, 0.4)  # of all 10 frames; 3.0 is not < 3


def test_sigma_calibration_counts_errors_within_k_sigma_and_states_the_rayleigh_expectation():
    cal = metrics.sigma_calibration([1.0, 3.0, 5.0, 7.0], [2.0, 2.0, 2.0, 2.0])
    assert cal["n"] == 4 and cal["within_sigma"] == {"1": 0.25, "2": 0.5, "3": 0.75}
    assert cal["expected"]["1"] == pytest.approx(0.632, abs=1e-3)
    assert cal["expected"]["2"] == pytest.approx(0.982, abs=1e-3)
    # a circular Gaussian error reported with its DRMS meets the expectation (what "calibrated" means here)
    rng = np.random.default_rng(1)
    xy = rng.normal(0.0, 3.0, (20000, 2))
    drms = math.sqrt(2) * 3.0
    cal = metrics.sigma_calibration(list(np.hypot(xy[:, 0], xy[:, 1])), [drms] * len(xy))
    for k in ("1", "2"):
        assert cal["within_sigma"][k] == pytest.approx(cal["expected"][k], abs=0.01)


def test_rds_in_a_label_window():
    win = LabelWindow(tl_lat_deg=41.001, tl_lon_deg=-83.002, br_lat_deg=41.0, br_lon_deg=-83.0)
    truth = win.to_fraction(41.0005, -83.001)
    assert truth == pytest.approx((0.5, 0.5))
    assert metrics.rds_score(truth, truth) == 1.0 and metrics.rds_score(None, truth) == 0.0
    off = win.to_fraction(41.0005, -83.0008)  # 10 % of the width east
    assert metrics.rds_score(off, truth) == pytest.approx(math.exp(-10 * math.sqrt(0.1 ** 2 / 2)))
    assert metrics.rds_mean([None, None]) is None and metrics.rds_mean([1.0, None, 0.0]) == 0.5


@pytest.fixture(scope="module")
def seneca_report(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("metrics")
    folder = copy_seneca_subset(tmp / "seneca_short", N_FRAMES, corrupt_index=4)
    report = replay(FolderCsvSequence(folder), ORTHO, localizer="ncc")
    plots = write_plots(report, tmp / "rep", ORTHO)
    report = dataclasses.replace(report, plots=plots)
    path = report.write(tmp / "rep")
    return report, json.loads(path.read_text()), tmp / "rep", plots


def test_report_json_metrics_recomputed_from_per_frame(seneca_report):
    report, data, _, _ = seneca_report
    rows = data["per_frame"]
    assert len(rows) == data["frames"] == N_FRAMES and data["unreadable_frames"] == 1
    fixed = [r for r in rows if r["fixed"]]
    errors = np.array([r["error_m"] for r in fixed])
    assert data["fixes"] == len(fixed) >= 3  # the integrity monitor withholds some of the first fixes
    for r in fixed:  # per-frame errors against the truth carried in per_frame, geodesic
        _, _, d = GEOD.inv(r["fix_lon_deg"], r["fix_lat_deg"], r["truth_lon_deg"], r["truth_lat_deg"])
        assert r["error_m"] == pytest.approx(d, abs=1e-6)
    for k in (3, 5, 10, 20, 30, 40, 50):
        assert data["within_m"][str(k)] == pytest.approx((errors < k).sum() / N_FRAMES)
    assert data["cep50_m"] == pytest.approx(np.percentile(errors, 50))
    assert data["cep95_m"] == pytest.approx(np.percentile(errors, 95))
    first = next(r for r in rows if r["fixed"])
    assert data["time_to_first_fix_s"] == pytest.approx(first["t_s"] - rows[0]["t_s"])
    # lock losses from the daemon's track state after each frame (every frame has one, the corrupt one included)
    states = [r["state"] for r in rows]
    assert data["lock_loss_source"] == "daemon_state" and all(s in ("INIT", "TRACKING", "DEGRADED", "LOST")
                                                               for s in states)
    assert data["lock_losses"] == sum(a == "TRACKING" and b != "TRACKING" for a, b in zip(states, states[1:]))
    sig = np.array([r["sigma_m"] for r in fixed])
    for k in (1, 2, 3):
        assert data["sigma_calibration"]["within_sigma"][str(k)] == pytest.approx(np.mean(errors <= k * sig))
    lat = np.array([r["latency_ms"] for r in rows if r["latency_ms"] is not None])  # every message, fix or not
    assert np.all(lat > 0) and np.all(lat < 1000 * data["wall_s"])
    assert data["latency_ms"]["p50"] == pytest.approx(np.percentile(lat, 50))
    assert data["latency_ms"]["p95"] == pytest.approx(np.percentile(lat, 95))
    assert data["latency_ms"]["n"] == len(lat) >= len(fixed)
    assert data["rds_mean"] is None  # the Seneca CSV has no label windows
    assert [r["t_s"] for r in rows] == sorted(r["t_s"] for r in rows) and rows[1]["t_s"] == 6.0  # CSV times
    # the fields that were there before are still there
    for key in ("error_m", "accepted_fixes", "rejected", "accepted_error_m", "accepted_within_m", "fps"):
        assert key in data
    assert data["output"] == "gps_input" and "CEP50 / CEP95 m" in report.summary_table()


def test_plots_are_pngs_and_the_truth_track_lies_where_the_map_says(seneca_report):
    _, data, folder, plots = seneca_report
    assert data["plots"] == plots and set(plots) == {"trajectory", "error_time", "error_cdf"}
    for name in ("trajectory.png", "error_time.png", "error_cdf.png"):
        raw = (folder / name).read_bytes()
        assert raw[:8] == PNG_MAGIC
        img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
        assert img is not None and 400 <= img.shape[0] <= 1200 and 800 <= img.shape[1] <= 1200
        assert img.std() > 10  # something drawn, not a blank canvas
    geo = plots["trajectory"]
    img = cv2.imread(str(folder / geo["file"]))
    n, gsd = geo["map_px"], geo["side_m"] / geo["map_px"]
    # a truth point placed independently (geodesic offset from the plot centre, north-up)
    truth = data["per_frame"][3]
    az, _, dist = GEOD.inv(geo["center_lon_deg"], geo["center_lat_deg"], truth["truth_lon_deg"],
                           truth["truth_lat_deg"])
    east, north = dist * math.sin(math.radians(az)), dist * math.cos(math.radians(az))
    row, col = math.floor(n / 2 - north / gsd), math.floor(n / 2 + east / gsd)
    assert tuple(int(v) for v in img[row, col]) == TRUTH_BGR
    # ... and the map under it is the ortho: a map pixel 40 px north of the track is not the track colour
    assert tuple(int(v) for v in img[max(0, row - 40), col]) != TRUTH_BGR
