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
