"""Track states and re-acquisition: unit tests of the state machine, and the estimator on Seneca frames."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from maps import Mosaic
from navsvc.config import EstimatorConfig
from navsvc.estimator import Estimator
from navsvc.localizers import create_localizer
from navsvc.localizers.base import Fix, Localizer
from navsvc.camera import read_image
from navsvc.telemetry import Telemetry
from navsvc.tracking import TrackMonitor, TrackState, coarse_grid, single_window
from sim.scoring import geodesic_error_m
from sim.sequence import FolderCsvSequence
from tests.conftest import SENECA


def test_lost_after_n_failed_frames():
    m = TrackMonitor(degrade_after=2, lost_after=4)
    assert m.state is TrackState.INIT
    m.on_fix(jump=False)
    assert m.state is TrackState.TRACKING and not m.jumps_allowed
    states = [m.on_miss() for _ in range(4)]
    assert states == [TrackState.TRACKING, TrackState.DEGRADED, TrackState.DEGRADED, TrackState.LOST]
    assert m.jumps_allowed
    m.on_fix(jump=True)
    assert m.state is TrackState.TRACKING and m.reset_counter == 1 and m.misses == 0


def test_a_new_track_needs_init_fixes_before_it_is_tracking():
    m = TrackMonitor(degrade_after=2, lost_after=4, init_fixes=2)
    assert m.on_fix(jump=False) is TrackState.INIT  # fused, not yet trusted alone
    assert m.on_fix(jump=False) is TrackState.TRACKING
    m.restart()
    assert m.on_fix(jump=False) is TrackState.INIT
    assert [m.on_miss() for _ in range(2)] == [TrackState.INIT, TrackState.DEGRADED]
    # after misses, one fix through the now wide gate does not confirm the new track: two in a row do
    assert m.on_fix(jump=False) is TrackState.DEGRADED and m.on_fix(jump=False) is TrackState.TRACKING
    m.restart()
    m.on_fix(jump=False)
    m.on_miss()
    assert m.on_fix(jump=True) is TrackState.TRACKING  # a re-acquisition is judged by the integrity monitor instead


def test_lost_when_the_prior_is_too_uncertain():
    m = TrackMonitor(lost_sigma_m=100.0)
    m.on_fix(False)
    assert m.on_prior(50.0) is TrackState.TRACKING and m.on_prior(150.0) is TrackState.LOST


def test_search_windows():
    w = single_window(10.0, 20.0, sigma_max_m=30.0, n_sigma=3.0, footprint_m=100.0, lo_m=300.0, hi_m=600.0)
    assert (w.east_m, w.north_m, w.side_m) == (10.0, 20.0, 300.0)
    assert single_window(0, 0, 200.0, 3.0, 100.0, 180.0, 463.0).side_m == 463.0
    grid = coarse_grid(0.0, 0.0, radius_m=500.0, side_m=600.0, footprint_m=100.0, max_windows=9)
    assert len(grid) == 9 and (grid[0].east_m, grid[0].north_m) == (0.0, 0.0)
    assert max(abs(g.east_m) for g in grid) == 500.0
    assert len(coarse_grid(0, 0, 50.0, 600.0, 100.0, 9)) == 1


class _Scripted(Localizer):
    """Returns the window's centre moved by a scripted ENU offset (metres) with a scripted confidence."""

    name = "scripted"
    window_m_per_px = 1.0

    def __init__(self):
        self.script: list[tuple[float, float, float] | None] = []

    def localize(self, view, window):
        item = self.script.pop(0)
        if item is None:
            return None
        de, dn, conf = item
        c = window.size_px / 2.0
        return Fix(row=c - dn / window.m_per_px, col=c + de / window.m_per_px, confidence=conf, sigma_m=3.0)


def _tel(t_us):
    return Telemetry(t_us, 0.0, 0.0, 0.0, 50.0, 200.0)


def test_estimator_gates_an_outlier_100_m_away_while_tracking(textured_map):
    loc = _Scripted()
    cfg = EstimatorConfig(hfov_deg=60.0, search_side_m=150.0, max_search_side_m=190.0, min_valid_fraction=0.0)
    img = np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    with Mosaic(textured_map) as mosaic:
        est = Estimator(mosaic, loc, cfg)
        lat, lon = mosaic.center_latlon_deg
        est.reset(lat, lon, 0, sigma_m=5.0)
        loc.script = [(0.0, 0.0, 0.8)] * 5
        for k in range(5):
            assert est.process(img, k * 1_000_000, _tel(k * 1_000_000)) is not None
        assert est.state is TrackState.TRACKING
        loc.script = [(70.0, 70.0, 0.9)]  # ~100 m off, very confident
        assert est.process(img, 5_000_000, _tel(5_000_000)) is None
        assert est.last_outcome == "gated" and est.state is TrackState.TRACKING
        e, n = est.prior_enu(5_000_000)
        assert math.hypot(e, n) < 5.0


def test_estimator_goes_lost_after_n_failures(textured_map):
    loc = _Scripted()
    cfg = EstimatorConfig(hfov_deg=60.0, search_side_m=150.0, max_search_side_m=190.0, min_valid_fraction=0.0,
                          degrade_after=2, lost_after=3, max_search_windows=1, init_fixes=1)
    img = np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    with Mosaic(textured_map) as mosaic:
        est = Estimator(mosaic, loc, cfg)
        est.reset(*mosaic.center_latlon_deg, 0, sigma_m=5.0)
        loc.script = [(0.0, 0.0, 0.8), None, None, None]
        states = []
        for k in range(4):
            est.process(img, k * 500_000, _tel(k * 500_000))
            states.append(est.state)
        assert states == [TrackState.TRACKING, TrackState.TRACKING, TrackState.DEGRADED, TrackState.LOST]
        loc.script = [(10.0, 0.0, 0.9)]  # a confident fix when lost: re-acquired, the reset counter moves
        before = est.track.reset_counter
        out = est.process(img, 2_000_000, _tel(2_000_000))
        assert out is not None and out.state == "TRACKING" and out.reset_counter == before + 1


def _run_seneca(offset_en, sigma_m, n_frames, **cfg_overrides):
    """Seneca frames 18.. with the initial prior ``offset_en`` metres from the truth; per-frame (outcome, state,
    error) and the estimator."""
    seq = list(FolderCsvSequence(SENECA))[18:18 + n_frames]
    cfg = dataclasses.replace(EstimatorConfig(), hfov_deg=73.7, **cfg_overrides)
    out_rows = []
    with Mosaic(SENECA / "ortho_0p30m.tif") as mosaic:
        est = Estimator(mosaic, create_localizer("ncc"), cfg)
        first = seq[0]
        e0, n0 = mosaic.frame.to_enu(first.truth_lat_deg, first.truth_lon_deg)
        lat, lon = mosaic.frame.to_latlon(float(e0) + offset_en[0], float(n0) + offset_en[1])
        est.reset(float(lat), float(lon), first.t_us, sigma_m=sigma_m)
        for it in seq:
            tel = Telemetry(it.t_us, it.yaw_deg % 360, 0, 0, it.alt_agl_m, it.alt_msl_m)
            out = est.process(read_image(it.image_path), it.t_us, tel)
            err = None if out is None else geodesic_error_m(out.lat_deg, out.lon_deg, it.truth_lat_deg,
                                                            it.truth_lon_deg)
            out_rows.append((est.last_outcome, est.state, err))
    return out_rows, est


@pytest.mark.timeout(120)
@pytest.mark.parametrize("offset_en", [(150.0, 0.0), (0.0, -150.0), (-106.0, -106.0)])
def test_reacquisition_on_seneca_with_the_prior_150_m_off(offset_en):
    """The prior claims 20 m but is 150 m off: fixes are gated until a confident one jumps the track there
    (``reset_counter`` moves) or the growing prior covariance widens the window and gate enough to take it."""
    rows, est = _run_seneca(offset_en, 20.0, 8)
    errors = [r[2] for r in rows if r[2] is not None]
    assert rows[0][0] in ("gated", "no_fix", "jump")  # the wrong prior is not confirmed by the first frame
    assert est.state is TrackState.TRACKING and len(errors) >= 5
    assert all(e < 10.0 for e in errors[-5:]), errors


@pytest.mark.timeout(120)
def test_coarse_multi_window_search_when_lost_on_seneca():
    """A prior 150 m off with a 300 m 1-sigma is LOST from the start: the coarse grid of windows finds the track."""
    rows, est = _run_seneca((150.0, 0.0), 300.0, 5, max_search_side_m=400.0)
    assert rows[0][1] is TrackState.LOST
    jumps = [i for i, r in enumerate(rows) if r[0] == "jump"]
    assert jumps and rows[jumps[0]][2] < 10.0
    assert all(r[2] < 10.0 for r in rows[jumps[0]:] if r[2] is not None) and est.state is TrackState.TRACKING


@pytest.mark.timeout(60)
def test_a_lost_search_on_a_map_about_as_wide_as_its_window_searches_it_once():
    """The embedded map (588 x 498 m) is narrower than a 600 m LOST window: every grid window is clamped onto the
    map's centre, from either side a metre or two apart (the map's ENU bounding box is a little wider than its grid);
    they are one window, searched once (it was searched twice per LOST frame)."""
    it = list(FolderCsvSequence(SENECA))[20]
    calls = []
    with Mosaic(SENECA / "ortho_0p30m.tif") as mosaic:
        ncc = create_localizer("ncc")
        est = Estimator(mosaic, ncc, dataclasses.replace(EstimatorConfig(), hfov_deg=73.7))
        original = ncc.localize
        ncc.localize = lambda view, window: calls.append(window.size_px) or original(view, window)
        est.reset(it.truth_lat_deg, it.truth_lon_deg, it.t_us, sigma_m=400.0)  # prior beyond lost_sigma_m: LOST
        tel = Telemetry(it.t_us, it.yaw_deg % 360, 0, 0, it.alt_agl_m, it.alt_msl_m)
        est.process(read_image(it.image_path), it.t_us, tel)
    assert est.last_outcome in ("jump", "gated", "no_fix") and len(calls) == 1, calls
