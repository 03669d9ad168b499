"""The track-integrity monitor (navsvc.integrity): the belief that the track follows false matches, on its own and
inside the estimator. Pure, fast."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navsvc.config import config_from_dict
from navsvc.errors import ConfigError
from navsvc.integrity import TrackIntegrity, false_match_weight, gate_share


def _monitor(**kw) -> TrackIntegrity:
    args = dict(accept_rate=0.73, fix_rate=0.83, init_map_risk=0.05, false_match_prob=0.02, gate_d2=9.21)
    args.update(kw)
    return TrackIntegrity(**args)


def test_gate_share_is_the_gate_ellipse_over_the_placement_area_capped_at_one():
    S = np.eye(2) * 10.0 ** 2
    q = gate_share(S, 9.21, 300.0, 100.0)
    assert q == pytest.approx(math.pi * 9.21 * 100.0 / 200.0 ** 2)
    assert gate_share(np.eye(2) * 1e6, 9.21, 300.0, 100.0) == 1.0
    assert gate_share(np.diag([400.0, 25.0]), 9.21, 300.0, 100.0) == pytest.approx(q)  # sqrt(det): same area


def test_false_match_weight_vanishes_for_a_tight_gate_and_tends_to_the_rate_for_a_wide_one():
    assert false_match_weight(0.02, 0.01, 9.21) < 0.001
    assert false_match_weight(0.02, 1.0, 9.21) == pytest.approx(0.02 / (0.02 + 0.98 * (1 - math.exp(-9.21 / 2))))
    assert false_match_weight(0.0, 1.0, 9.21) == 0.0


def test_tight_gate_fixes_keep_the_risk_low_and_tight_gate_misses_raise_it():
    m = _monitor()
    m.restart()
    for _ in range(5):
        m.on_accept(0.1)
    low, map_low = m.risk, m.map_risk
    assert low < 0.01 and map_low < 0.05
    for _ in range(5):
        m.on_miss(0.1)
    assert m.risk > 10 * low and m.map_risk > 10 * map_low


def test_a_fix_through_a_gate_as_wide_as_the_window_is_no_evidence_and_adds_the_false_match_chance():
    m = _monitor()
    m.restart()
    m.on_accept(1.0)
    assert m.risk == pytest.approx(false_match_weight(m.map_risk + (1 - m.map_risk) * 0.02, 1.0, 9.21), rel=0.05)
    assert m.risk > 0.03  # the default threshold: such a fix is withheld


def test_a_reacquisition_after_a_map_that_kept_missing_is_suspect_and_after_a_good_one_is_not():
    bad, good = _monitor(), _monitor()
    for m in (bad, good):
        m.restart()
    for _ in range(8):
        bad.on_miss(0.4)
        good.on_accept(0.2)
    bad.on_jump()
    good.on_jump()
    assert bad.risk > 0.5 > 0.03 > good.risk


def test_the_monitor_and_its_threshold_are_validated():
    with pytest.raises(ConfigError, match=r"integrity fix_rate must be in \(0, 1\), got 1.0"):
        _monitor(fix_rate=1.0)
    with pytest.raises(ConfigError, match=r"integrity_accept_rate must be in \(0, 1\), got 0"):
        config_from_dict({"estimator": {"integrity_accept_rate": 0}})
    with pytest.raises(ConfigError, match=r"max_integrity_risk must be in \[0, 1\], got 2"):
        config_from_dict({"gps_input": {"max_integrity_risk": 2}})
    assert config_from_dict({"gps_input": {"max_integrity_risk": 1.0}}).gps_input.max_integrity_risk == 1.0


# -- inside the estimator (a scripted localizer on a small textured map) ------------------------------------------
def _estimator(mosaic, **cfg):
    from navsvc.config import EstimatorConfig
    from navsvc.estimator import Estimator
    from tests.navsvc.test_tracking import _Scripted

    loc = _Scripted()
    base = dict(hfov_deg=60.0, search_side_m=150.0, max_search_side_m=190.0, min_valid_fraction=0.0,
                degrade_after=2, lost_after=3, max_search_windows=1)
    base.update(cfg)
    est = Estimator(mosaic, loc, EstimatorConfig(**base))
    est.reset(*mosaic.center_latlon_deg, 0, sigma_m=5.0)
    return est, loc


def _frames(est, loc, script, t0_s=0.0):
    from tests.navsvc.test_tracking import _tel

    img = np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    loc.script = list(script)
    out = []
    for k in range(len(script)):
        t = int((t0_s + k) * 1_000_000)
        out.append((est.process(img, t, _tel(t)), est.last_outcome, est.integrity.risk, est.integrity.map_risk))
    return out


def test_the_estimator_feeds_the_monitor_and_reports_its_risk(textured_map):
    from maps import Mosaic

    with Mosaic(textured_map) as mosaic:
        est, loc = _estimator(mosaic)
        good = _frames(est, loc, [(0.0, 0.0, 0.8)] * 4)
        assert all(o == "accepted" and e is not None and e.integrity_risk == r for e, o, r, _ in good)
        low = good[-1][2]
        assert low < 0.03  # tight gates: below the default threshold
        misses = _frames(est, loc, [None, None], t0_s=4.0)
        assert misses[-1][2] > low and misses[-1][3] > good[-1][3]  # misses raise both beliefs
        # LOST now (lost_after = 3 with the next miss): frames searched while LOST leave the beliefs alone
        lost = _frames(est, loc, [None, None, None], t0_s=6.0)
        assert str(est.state) == "LOST" and lost[-1][2:] == lost[-2][2:]
        # a re-acquisition after a good track: the false-match chance of one wide window
        (jump, outcome, risk, map_risk), = _frames(est, loc, [(5.0, 0.0, 0.9)], t0_s=9.0)
        assert outcome == "jump" and jump.integrity_risk == risk
        assert risk == pytest.approx(false_match_weight(map_risk + (1 - map_risk) * 0.02, 1.0, 9.21))

        # a new GNSS start: the track is right again, the map as uncertain as at the start
        est.reset(*mosaic.center_latlon_deg, 20_000_000, sigma_m=5.0)
        assert est.integrity.risk == 0.0 and est.integrity.map_risk == 0.05
        _frames(est, loc, [None] * 6, t0_s=20.0)  # a map that never matches: three misses, then LOST
        assert str(est.state) == "LOST"
        (jump, outcome, risk, map_risk), = _frames(est, loc, [(5.0, 0.0, 0.9)], t0_s=26.0)
        assert outcome == "jump" and risk >= map_risk > 0.03  # inherits the map's risk: not a good fix


def test_a_jump_over_several_windows_is_riskier_than_over_one():
    one, nine = _monitor(), _monitor()
    for m in (one, nine):
        m.restart()
        for _ in range(6):
            m.on_accept(0.1)
    one.on_jump(1)
    nine.on_jump(9)
    assert nine.risk == pytest.approx(1 - (1 - one.risk) ** 9) and nine.risk > 5 * one.risk


def test_the_rule_sends_a_risk_equal_to_the_threshold_and_withholds_one_above():
    from navsvc.integrity import good_fix

    assert good_fix("TRACKING", 0.5, 0.03, 0.05, 0.03)
    assert not good_fix("TRACKING", 0.5, 0.0300001, 0.05, 0.03)
    assert not good_fix("TRACKING", 0.5, float("nan"), 0.05, 0.03)
    assert not good_fix("DEGRADED", 0.5, 0.0, 0.05, 0.03)
