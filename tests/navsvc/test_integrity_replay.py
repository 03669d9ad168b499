"""The integrity rule on whole replays (project issue 9): of the fixes the emulated autopilot received as GPS_INPUT
with fix_type >= 3, at most 1 % have a true error beyond 3 x their reported 1-sigma (horiz_accuracy), and none comes
while the daemon's track state after the frame is LOST. Three replays through the real daemon (``sim.integrity``):
the embedded Seneca flight, a synthetic flight with 60 s over featureless (uniform grey) terrain, and the Seneca
flight over a map of the same georeference with other content (the ortho rotated 180 degrees; ``python -m
sim.integrity --other-site`` adds a real other site). The full-flight
numbers: ``python -m sim.integrity`` (docs/reliability.md). Slow (~20-40 s each)."""

from __future__ import annotations

import pytest

from sim import integrity
from sim.replay import replay
from sim.scoring import ReplayReport
from sim.sequence import FolderCsvSequence
from tests.conftest import SENECA


def _check(row: integrity.IntegrityRow, report: ReplayReport) -> None:
    fixed = [r for r in report.per_frame if r.fixed]
    assert report.daemon_errors == 0
    # the emulator's received GPS_INPUTs, against the daemon's state after each frame
    assert [r.index for r in fixed if r.state == "LOST"] == [] and row.fixes_while_lost == 0
    over = [(r.index, round(r.error_m), round(r.sigma_m, 1)) for r in fixed if r.error_m > 3.0 * r.sigma_m]
    assert len(over) == row.overconfident
    assert row.overconfident_share <= integrity.MAX_OVERCONFIDENT_SHARE, over


@pytest.mark.timeout(300)
def test_the_seneca_flight_sends_no_confident_wrong_fix():
    report = replay(FolderCsvSequence(SENECA), SENECA / integrity.SENECA_MAP, localizer="ncc")
    row = integrity.integrity_row("seneca", report)
    _check(row, report)
    # and the good fixes are still sent: 106 fixes before the integrity monitor, 84 with it (the rest withheld while
    # the track's integrity risk is above [gps_input] max_integrity_risk, mostly just after re-acquisitions)
    assert row.fixes >= 80 and row.within_10m >= 0.45


@pytest.mark.timeout(300)
def test_a_featureless_stretch_sends_no_confident_wrong_fix(tmp_path):
    blank = integrity.write_featureless_map(SENECA / integrity.SENECA_MAP, tmp_path / "featureless.tif",
                                            integrity.FEATURELESS_S * integrity.FEATURELESS_SPEED_MPS)
    with integrity.SyntheticSequence(blank, integrity.featureless_flight(blank), cache_dir=tmp_path / "frames",
                                     name="featureless") as seq:
        report = replay(seq, blank, localizer="ncc")
    row = integrity.integrity_row("featureless", report)
    _check(row, report)
    assert row.fixes >= 80  # textured parts of the flight are still tracked
    assert any(r.state == "LOST" for r in report.per_frame)  # and the featureless ones are not


@pytest.fixture(scope="module")
def wrong_map_report(tmp_path_factory) -> ReplayReport:
    rotated = integrity.write_rotated_map(SENECA / integrity.SENECA_MAP,
                                          tmp_path_factory.mktemp("wrong_map") / "rotated.tif")
    return replay(FolderCsvSequence(SENECA), rotated, localizer="ncc")


@pytest.mark.timeout(300)
def test_the_wrong_map_never_sends_a_good_fix_while_lost(wrong_map_report):
    fixed = [r for r in wrong_map_report.per_frame if r.fixed]
    assert wrong_map_report.daemon_errors == 0
    assert [r.index for r in fixed if r.state == "LOST"] == []
    assert len(fixed) <= 20  # few frames of 164 give a fix at all


@pytest.mark.timeout(300)
def test_the_wrong_map_sends_no_confident_wrong_fix(wrong_map_report):
    row = integrity.integrity_row("wrong_map", wrong_map_report)
    _check(row, wrong_map_report)


# -- the knobs on their own ---------------------------------------------------------------------------------------
def test_false_match_prob_and_min_texture_std_are_validated():
    from navsvc.config import config_from_dict
    from navsvc.errors import ConfigError
    from navsvc.localizers import create_localizer

    assert config_from_dict({"estimator": {"false_match_prob": 0.0}}).estimator.false_match_prob == 0.0
    with pytest.raises(ConfigError, match=r"false_match_prob must be in \[0, 1\), got 1.5"):
        config_from_dict({"estimator": {"false_match_prob": 1.5}})
    with pytest.raises(ConfigError, match=r"min_texture_std must be >= 0 grey levels, got -1"):
        create_localizer("ncc", min_texture_std=-1.0)


def test_the_false_match_term_grows_with_the_prior_and_vanishes_for_a_tight_one(textured_map):
    import dataclasses

    import numpy as np

    from maps import Mosaic
    from navsvc.config import EstimatorConfig
    from navsvc.estimator import Estimator
    from navsvc.filter import FilterState
    from navsvc.localizers import create_localizer

    from navsvc.integrity import FixEvidence

    placement_m2 = 300.0 ** 2  # a 400 m window, 100 m footprint
    with Mosaic(textured_map) as mosaic:
        R = np.eye(2) * 8.0 ** 2 / 2.0

        def term_m(prior_sigma_m: float, config: EstimatorConfig = EstimatorConfig()) -> float:
            est = Estimator(mosaic, create_localizer("ncc"), config)
            P = np.zeros((4, 4))
            P[:2, :2] = np.eye(2) * prior_sigma_m ** 2
            prior = FilterState(0, np.zeros(4), P)
            # an accepted fix of middling confidence 10 m east of the prior
            est.integrity.on_accept(FixEvidence(0.35, (10.0, 0.0), prior.pos_cov + R, placement_m2))
            return float(np.sqrt(np.trace(est.evidence.false_match_cov(prior, R))))

        assert term_m(5.0) < 1.0 < term_m(60.0) < term_m(140.0)
        off = dataclasses.replace(EstimatorConfig(), false_match_prob=0.0, false_match_prob_after_miss=0.0)
        assert term_m(140.0, off) == 0.0
