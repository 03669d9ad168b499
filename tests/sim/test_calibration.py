"""The calibration's estimators on samples made up here (sim.calibration): the confidence likelihood ratio, the
sigma scale and the rates from localizer-alone samples; the false-match rates by moment matching, shrunk towards the
pooled rate; the prior's tail."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.calibration_fit import SHRINK_FIXES, _solve_rate, fit, fit_track
from sim.calibration_data import Sample
from sim.errors import SimConfigError
from sim.offline import TrackFrame


def _sample(case: str, conf: float | None, err: float | None, sigma: float | None, label: bool | None, k: int):
    return Sample("f", "real", case, k, conf, err, sigma, label)


def test_moment_matching_recovers_a_plain_rate_and_shrinks_a_small_context():
    items = [(1.0, 1)] * 50  # L = 1: a fix's chance of being false is the rate itself
    assert _solve_rate(items, 5) == pytest.approx(0.1, abs=1e-6)
    assert _solve_rate(items, 0) == 0.0
    # k pseudo-fixes at p0: (N p + k p) = n_false + k p0
    assert _solve_rate(items, 5, 0.02, SHRINK_FIXES) == pytest.approx((5 + SHRINK_FIXES * 0.02) / (50 + SHRINK_FIXES),
                                                                    abs=1e-6)
    small = [(0.01, 1)] * 12 + [(3.0, 1)]  # one false match among 13, the rest confident true ones
    assert _solve_rate(small, 1) > 0.5  # unshrunk, one false match decides
    assert _solve_rate(small, 1, 0.08, SHRINK_FIXES) < 0.2


def test_moment_matching_prices_fixes_as_the_estimator_does():
    # a re-acquisition priced as the best of 2 calibrated windows: 1 - (1 - p)^2 = 0.1 for the same 5 false in 50
    assert _solve_rate([(1.0, 2)] * 50, 5) == pytest.approx(1.0 - math.sqrt(0.9), abs=1e-6)


def test_fit_separates_confident_true_fixes_from_weak_false_ones():
    rng = np.random.default_rng(0)
    samples = []
    for k in range(200):
        c = float(np.clip(rng.normal(0.6, 0.12), 0.05, 1.0))
        samples.append(_sample("right", c, abs(rng.normal(0, 2.0)), 2.0, True, k))
    for k in range(200):
        c = float(np.clip(rng.normal(0.15, 0.08), 0.0, 1.0))
        samples.append(_sample("other", c, 150.0, 8.0, False, k))
    f = fit(samples, "ncc", accept_confidence=0.2)
    a, b = f.confidence_lr
    assert b < 0 and a + b * 0.15 > 0 > a + b * 0.6  # weak fixes likelier false, confident ones likelier true
    assert f.sigma_scale == pytest.approx(1.0, abs=0.15)  # errors N(0, 2 m) per axis-ish against sigma 2 m
    assert 0 < f.fix_rate < 0.5 and f.accept_rate > 0.9 and f.false_match_prob == 0.0
    with pytest.raises(SimConfigError, match="needs true and false fixes"):
        fit([s for s in samples if s.label], "ncc", 0.2)


def _frame(k: int, outcome: str, err: float, lr: float, after_miss: bool, d2: float) -> TrackFrame:
    return TrackFrame(k, float(k), "TRACKING", "TRACKING", outcome, 0.5, err, err, 3.0, 0.0, 0.0, 0.0, 0.0, True,
                      lr=lr, after_miss=after_miss, windows=1, d2=d2)


def test_fit_track_counts_every_reacquisition_at_the_rate_it_is_priced_at():
    frames = [_frame(k, "accepted", 2.0, 0.05, False, 1.0) for k in range(20)]
    # re-acquired after a weak frame, priced as 2 windows (the estimator's search_count, not the 1 window searched)
    frames += [dataclasses.replace(_frame(20 + k, "jump", 300.0 if k == 0 else 2.0, 3.0 if k == 0 else 0.05, True,
                                          0.0), rate_windows=2) for k in range(5)]
    frames += [_frame(30 + k, "accepted", 2.0, 0.05, True, 1.0) for k in range(7)]
    out = fit_track([{"case": "right", "frames": frames}])
    assert out["false_match_prob_counts"] == [25, 1] and out["false_match_prob_after_miss_counts"] == [7, 0]
    once = [dataclasses.replace(x, rate_windows=1) for x in frames]
    assert fit_track([{"case": "right", "frames": once}])["false_match_prob_unshrunk"] > out["false_match_prob_unshrunk"]


def test_fit_track_counts_contexts_and_fits_a_tail():
    rng = np.random.default_rng(1)
    frames = [_frame(k, "accepted", 2.0, 0.05, False, float(rng.chisquare(2))) for k in range(300)]
    frames += [_frame(300 + k, "accepted", 2.0, 0.05, False, float(9 * rng.chisquare(2))) for k in range(30)]
    frames += [_frame(400 + k, "accepted", 200.0 if k < 2 else 2.0, 2.0 if k < 2 else 0.05, True, 1.0)
               for k in range(15)]
    out = fit_track([{"case": "right", "frames": frames}])
    assert out["false_match_prob_counts"] == [330, 0] and out["false_match_prob_after_miss_counts"] == [15, 2]
    assert out["false_match_prob_after_miss"] < out["false_match_prob_after_miss_unshrunk"]
    assert out["false_match_prob"] > 0  # shrunk towards the pooled rate, not 0 from no false match
    eps, kappa = out["integrity_prior_tail"]
    assert 0.03 < eps < 0.3 and 2.0 < kappa < 4.5 and math.isfinite(kappa)  # 30 of 330 drawn 3x wider
