"""The track-integrity monitor (navsvc.integrity) and the offset test (navsvc.anchor): the beliefs that the track
follows false matches, that the map is wrong, and that its georeference is off, on their own and inside the
estimator. Pure, fast."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navsvc.anchor import AnchorCheck
from navsvc.config import EstimatorConfig, GpsInputConfig, config_from_dict
from navsvc.errors import ConfigError
from navsvc.integrity import (FixEvidence, TrackIntegrity, confidence_lr, false_match_weight, gate_share,
                              good_fix, position_lr, prior_mass, view_independence)

DEFAULTS = EstimatorConfig()
COEFFS = tuple(DEFAULTS.integrity_confidence_lr["ncc"])


def _monitor(**kw) -> TrackIntegrity:
    args = dict(accept_rate=DEFAULTS.integrity_accept_rate, fix_rate=DEFAULTS.integrity_fix_rate,
                init_map_risk=DEFAULTS.integrity_init_map_risk, false_match_prob=DEFAULTS.false_match_prob,
                false_match_prob_after_miss=DEFAULTS.false_match_prob_after_miss,
                gate_d2=DEFAULTS.gate_d2, confidence_coeffs=COEFFS, init_offset_risk=0.0)
    args.update(kw)
    return TrackIntegrity(**args)


def _fix(confidence: float, v_m=(0.0, 0.0), sigma_m: float = 10.0, placement_m2: float = 250.0 ** 2):
    return FixEvidence(confidence, v_m, np.eye(2) * sigma_m ** 2, placement_m2)


# -- the pieces -------------------------------------------------------------------------------------------------
def test_gate_share_is_the_gate_ellipse_over_the_placement_area_capped_at_one():
    S = np.eye(2) * 10.0 ** 2
    assert gate_share(S, 9.21, 200.0 ** 2) == pytest.approx(math.pi * 9.21 * 100.0 / 200.0 ** 2)
    assert gate_share(np.eye(2) * 1e6, 9.21, 200.0 ** 2) == 1.0
    assert gate_share(np.diag([400.0, 25.0]), 9.21, 200.0 ** 2) == pytest.approx(gate_share(S, 9.21, 200.0 ** 2))


def test_position_evidence_favours_a_fix_at_a_tight_prediction_and_says_nothing_for_a_vague_one():
    tight, area = np.eye(2) * 5.0 ** 2, 300.0 ** 2
    assert position_lr(0.0, tight, area) < 0.01  # a fix where a tight prior said: strong evidence of a true match
    assert position_lr(9.0, tight, area) > 10 * position_lr(0.0, tight, area)  # at the gate's edge: much weaker
    assert position_lr(0.0, np.eye(2) * 1e6, area) == pytest.approx(1.0, abs=0.05)  # prior wider than the window
    # fewer placements (a window mostly off the map) make a fix near the prior less telling
    assert position_lr(0.0, tight, 4_800.0) > 10 * position_lr(0.0, tight, 57_600.0)


def test_confidence_evidence_and_the_false_match_weight():
    assert confidence_lr(0.1, COEFFS) > 3.0 > 1.0 > 0.1 > confidence_lr(0.6, COEFFS)
    assert confidence_lr(float("nan"), COEFFS) == confidence_lr(0.0, COEFFS)
    assert false_match_weight(0.1, 1.0) == pytest.approx(0.1)
    assert false_match_weight(0.1, 0.01) < 0.002 and false_match_weight(0.0, 5.0) == 0.0


def test_view_independence_is_the_share_of_new_ground():
    assert view_independence(None, (0.0, 0.0), 50.0) == 1.0
    assert view_independence((0.0, 0.0), (0.0, 0.0), 50.0) == 0.0  # hovering: the same view again
    assert view_independence((0.0, 0.0), (10.0, 0.0), 50.0) == pytest.approx(0.2)
    assert view_independence((0.0, 0.0), (60.0, 0.0), 50.0) == 1.0
    assert prior_mass(np.eye(2) * 1e8, 100.0) < 1e-4 and prior_mass(np.eye(2), 1e6) == pytest.approx(1.0)


# -- the beliefs ------------------------------------------------------------------------------------------------
def test_a_consistent_run_of_correct_fixes_is_not_withheld_through_tight_or_wide_gates():
    """The held-out 17-of-18 case: a run of fixes within a few metres of each other and of the prediction. Through
    gates as wide as the window (a sparse survey) the position says nothing, the confidence does; the risk must
    not climb with every accepted fix."""
    for sigma_m in (8.0, 400.0):  # a tight prior, and one wider than the window
        m = _monitor()
        risks = []
        for k in range(17):
            m.on_accept(_fix(0.45 + 0.02 * (k % 3), v_m=(2.0, -1.0), sigma_m=sigma_m), independence=1.0)
            risks.append(m.risk)
        assert max(risks) <= 0.03, (sigma_m, risks)
        assert risks[-1] <= risks[0] + 1e-9


def test_tight_gate_fixes_lower_the_risk_and_misses_raise_it():
    m = _monitor()
    for _ in range(5):
        m.on_accept(_fix(0.5, sigma_m=8.0))
    low, map_low = m.risk, m.map_risk
    assert low < 0.01
    for _ in range(4):
        m.on_miss(0.1)
    assert m.risk > 10 * low and m.map_risk > 10 * map_low


def test_a_run_of_overlapping_low_confidence_fixes_does_not_clear_a_suspect_track():
    """A wrong map along a video-rate flight: each view mostly the last one, so its fix agrees with the last."""
    fresh, overlapping = _monitor(), _monitor()
    for m, lam in ((fresh, 1.0), (overlapping, 0.1)):
        m.on_jump(_fix(0.3, sigma_m=200.0))
        start = m.risk
        for _ in range(2):
            m.on_accept(_fix(0.3, v_m=(1.0, 0.0), sigma_m=8.0), independence=lam)
    assert start > 0.05
    assert overlapping.risk > 0.03 > fresh.risk and overlapping.risk > 0.25 * start


def test_a_jump_after_a_map_that_kept_failing_is_suspect_and_after_a_good_one_is_not():
    bad, good = _monitor(), _monitor()
    for _ in range(10):
        bad.on_lost_search(0.12, prior_mass=0.9)  # nothing confident where the map says the vehicle is
        good.on_accept(_fix(0.55, sigma_m=8.0))
    assert bad.map_risk > 0.5
    for m in (bad, good):
        m.on_jump(_fix(0.6, sigma_m=300.0), n_windows=9)
    assert bad.risk > 0.5 and GpsInputConfig().max_integrity_risk > good.risk  # the good one is sent


def test_a_jump_over_several_windows_is_riskier_than_over_one():
    one, nine = _monitor(), _monitor()
    for m, n in ((one, 1), (nine, 9)):
        m.on_jump(_fix(0.4, sigma_m=300.0), n_windows=n)
    assert nine.risk > 3 * one.risk


def test_the_offset_test_trips_on_a_shifted_map_and_clears_on_a_right_one():
    def run(offset_m: float) -> float:
        a = AnchorCheck(accel_psd=5.0, max_speed_mps=25.0, vel_tau_s=30.0, offset_sigma_m=100.0, prior_risk=0.05)
        a.reset(0, 0.0, 0.0, np.eye(2) * 200.0, vel_var=25.0)
        for k in range(6):  # six confident fixes 5 s apart along a straight line at 8 m/s
            a.on_fix(k * 5_000_000, (8.0 * 5 * k + offset_m, 0.0), np.eye(2) * 12.0, pf=0.01,
                     placement_m2=250.0 ** 2)
        return a.risk

    assert run(0.0) < 0.005
    assert run(50.0) > 0.1 and run(150.0) > 0.9


def test_the_rule_sends_a_risk_equal_to_the_threshold_and_withholds_one_above():
    assert good_fix("TRACKING", 0.5, 0.03, 0.05, 0.03)
    assert not good_fix("TRACKING", 0.5, 0.0300001, 0.05, 0.03)
    assert not good_fix("TRACKING", 0.5, float("nan"), 0.05, 0.03)
    assert not good_fix("DEGRADED", 0.5, 0.0, 0.05, 0.03)


def test_the_monitor_and_its_threshold_are_validated():
    with pytest.raises(ConfigError, match=r"integrity fix_rate must be in \(0, 1\), got 1.0"):
        _monitor(fix_rate=1.0)
    with pytest.raises(ConfigError, match=r"integrity confidence_lr must be two finite numbers"):
        _monitor(confidence_coeffs=(1.0, float("nan")))
    with pytest.raises(ConfigError, match=r"integrity_accept_rate must be in \(0, 1\), got 0"):
        config_from_dict({"estimator": {"integrity_accept_rate": 0}})
    with pytest.raises(ConfigError, match=r"integrity_confidence_lr must be a table of \[a, b\] pairs"):
        config_from_dict({"estimator": {"integrity_confidence_lr": {"ncc": [1.0]}}})
    with pytest.raises(ConfigError, match=r"vel_tau_s must be > 0, got 0"):
        config_from_dict({"estimator": {"vel_tau_s": 0}})
    with pytest.raises(ConfigError, match=r"max_integrity_risk must be in \[0, 1\], got 2"):
        config_from_dict({"gps_input": {"max_integrity_risk": 2}})
    assert config_from_dict({"gps_input": {"max_integrity_risk": 1.0}}).gps_input.max_integrity_risk == 1.0
