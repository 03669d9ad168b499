"""The evidence a re-acquisition takes from the last searched frame's unfused best fix (navsvc/evidence.py's lead,
navsvc/integrity.py's :class:`LeadEvidence`): small made-up geometry, no map or localizer."""

from __future__ import annotations

import numpy as np
import pytest

from navsvc.config import EstimatorConfig
from navsvc.evidence import EvidenceFeed
from navsvc.filter import FilterState
from navsvc.integrity import FixEvidence, LeadEvidence, TrackIntegrity, seconded_position_lr
from navsvc.search import MapExtent

CFG = EstimatorConfig()
COEFFS = tuple(CFG.integrity_confidence_lr["ncc"])
FOOTPRINT_M = 60.0
SECOND_US = 1_000_000


def _monitor() -> TrackIntegrity:
    return TrackIntegrity(CFG.integrity_accept_rate, CFG.integrity_fix_rate, CFG.integrity_init_map_risk,
                          CFG.false_match_prob, CFG.gate_d2, confidence_coeffs=COEFFS,
                          false_match_prob_after_miss=CFG.false_match_prob_after_miss, init_offset_risk=0.0)


def _feed() -> EvidenceFeed:
    feed = EvidenceFeed(CFG, "ncc", MapExtent(0.0, 0.0, 600.0, 500.0))
    feed.reset(0, 300.0, 250.0, np.eye(2) * 200.0, CFG.init_vel_sigma_mps ** 2)
    return feed


def _lost_prior(t_us: int, sigma_m: float = 200.0) -> FilterState:
    """A lost track's prior: standing still in the middle of the map, as vague as the map."""
    P = np.zeros((4, 4))
    P[:2, :2] = np.eye(2) * sigma_m ** 2
    P[2:, 2:] = np.eye(2) * 75.0
    return FilterState(t_us, np.array([300.0, 250.0, 0.0, 0.0]), P)


def _lost_frame(feed: EvidenceFeed, t_us: int, fix_enu_m: tuple[float, float], confidence: float,
                outcome: str) -> None:
    R = np.eye(2) * 4.0
    feed.fix(t_us, _lost_prior(t_us), fix_enu_m, R, confidence, [500.0 * 400.0], True, outcome,
             [(300.0, 250.0)], 587.0, FOOTPRINT_M)


def test_the_mixture_is_the_prior_alone_without_a_lead_and_the_lead_alone_with_a_sure_one():
    assert seconded_position_lr(2.0, 0.01, 0.0) == pytest.approx(2.0)
    assert seconded_position_lr(2.0, 0.01, 1.0) == pytest.approx(0.01)
    assert seconded_position_lr(2.0, 0.01, 0.5) == pytest.approx(1.0 / (0.25 + 50.0))
    assert seconded_position_lr(2.0, 0.01, 7.0) == pytest.approx(0.01)  # a share is clamped into [0, 1]


def test_a_jump_that_an_earlier_fix_agrees_with_is_less_suspect_and_one_it_contradicts_is_not():
    wide = FixEvidence(0.45, (40.0, 30.0), np.eye(2) * 200.0 ** 2, 200_000.0)
    near = LeadEvidence(FixEvidence(0.45, (3.0, -2.0), np.eye(2) * 45.0 ** 2, 200_000.0), share=0.8)
    far = LeadEvidence(FixEvidence(0.45, (250.0, 180.0), np.eye(2) * 45.0 ** 2, 200_000.0), share=0.8)
    alone, seconded, contradicted = _monitor(), _monitor(), _monitor()
    alone.on_jump(wide, n_windows=2)
    seconded.on_jump(wide, n_windows=2, lead=near)
    contradicted.on_jump(wide, n_windows=2, lead=far)
    assert seconded.risk < 0.3 * alone.risk
    assert contradicted.risk >= alone.risk
    unsure = _monitor()
    unsure.on_jump(wide, n_windows=2, lead=LeadEvidence(near.evidence, share=0.0))
    assert unsure.risk == pytest.approx(alone.risk)


def test_a_lost_frame_leaves_a_lead_that_a_fused_fix_or_a_new_start_clears():
    feed = _feed()
    _lost_frame(feed, 10 * SECOND_US, (100.0, 100.0), 0.35, "gated")
    lead = feed.lead
    assert lead is not None and (lead.east_m, lead.north_m) == (100.0, 100.0) and 0.0 < lead.true_prob < 1.0
    _lost_frame(feed, 14 * SECOND_US, (130.0, 110.0), 0.55, "jump")
    assert feed.lead is None
    _lost_frame(feed, 18 * SECOND_US, (100.0, 100.0), 0.35, "gated")
    feed.reset(20 * SECOND_US, 300.0, 250.0, np.eye(2) * 200.0, 25.0)
    assert feed.lead is None


def test_a_lead_counts_with_its_chance_of_being_true_and_the_independence_of_the_views():
    feed = _feed()
    _lost_frame(feed, 10 * SECOND_US, (100.0, 100.0), 0.35, "gated")
    R = np.eye(2) * 4.0
    moved = feed.lead_evidence(14 * SECOND_US, (100.0 + FOOTPRINT_M, 100.0), R, 0.5, 200_000.0, FOOTPRINT_M)
    hover = feed.lead_evidence(14 * SECOND_US, (100.0, 100.0), R, 0.5, 200_000.0, FOOTPRINT_M)
    assert moved is not None and moved.share == pytest.approx(feed.lead.true_prob)
    assert hover is not None and hover.share == 0.0  # the same view again: the agreement is no evidence
    # the lead is propagated with an unknown velocity: four seconds widen it to tens of metres
    assert float(np.sqrt(moved.evidence.S[0, 0])) > 25.0
    weak = _feed()
    _lost_frame(weak, 10 * SECOND_US, (100.0, 100.0), 0.05, "gated")
    assert weak.lead.true_prob < 0.2 * feed.lead.true_prob  # a fix of no confidence says little
    assert weak.lead_evidence(8 * SECOND_US, (100.0, 100.0), R, 0.5, 200_000.0, FOOTPRINT_M) is None
