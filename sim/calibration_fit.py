"""The calibration's estimators (:mod:`sim.calibration`): from localizer-alone samples the sigma scale, the
confidence likelihood ratio and the rates; from track replays the false-match rates by moment matching and the
prior's tail; and how each is written into a :class:`navsvc.config.NavConfig`."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from navsvc.config import NavConfig

from .calibration_data import Sample
from .errors import SimConfigError

BINS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.01)


@dataclass(frozen=True)
class Fit:
    """The fitted values (module docstring) and the sample counts behind them."""

    localizer: str
    sigma_scale: float
    confidence_lr: tuple[float, float]
    fix_rate: float
    accept_rate: float
    false_match_prob: float
    n_true: int
    n_false_right: int
    n_false_wrong: int
    accept_lr_factor: float = 1.0


def _logistic(x: np.ndarray, y: np.ndarray, w: np.ndarray, iters: int = 50) -> tuple[float, float]:
    """Weighted logistic regression ``P(y = 1 | x) = sigmoid(a + b x)`` by Newton's method (tiny ridge)."""
    X = np.column_stack([np.ones_like(x), x])
    beta = np.zeros(2)
    for _ in range(iters):
        p = 1.0 / (1.0 + np.exp(-np.clip(X @ beta, -30, 30)))
        g = X.T @ (w * (y - p)) - 1e-6 * beta
        H = (X * (w * p * (1 - p))[:, None]).T @ X + 1e-6 * np.eye(2)
        step = np.linalg.solve(H, g)
        beta = beta + step
        if np.abs(step).max() < 1e-9:
            break
    return float(beta[0]), float(beta[1])


def _classes(samples: list[Sample]) -> tuple[list[Sample], list[Sample], list[Sample], list[Sample]]:
    """(true, false on the right map, false on wrong maps, right-map frames): the true class, the right map's false
    fixes and its frames from the real flights when the set has any (rendered flights match their own map's
    pixels: their true fixes are far easier than a camera's), the wrong maps' false fixes from all."""
    real = [s for s in samples if s.kind == "real"] or samples
    return ([s for s in real if s.label is True], [s for s in real if s.label is False and s.case == "right"],
            [s for s in samples if s.label is False and s.case != "right"], [s for s in real if s.case == "right"])


def fit(samples: list[Sample], localizer: str, accept_confidence: float) -> Fit:
    """The fitted values from a set's samples (module docstring, :func:`_classes`)."""
    true, false_right, false_wrong, right = _classes(samples)
    if not true or not (false_right or false_wrong):
        raise SimConfigError(f"calibration needs true and false fixes, got {len(true)} true, "
                             f"{len(false_right) + len(false_wrong)} false")
    ratios = [(s.error_m / s.sigma_m) ** 2 for s in true if s.sigma_m]
    scale = math.sqrt(sum(ratios) / len(ratios)) if ratios else 1.0
    groups = [g for g in (false_right, false_wrong) if g]
    x = np.array([s.confidence for s in true] + [s.confidence for g in groups for s in g])
    y = np.array([0.0] * len(true) + [1.0] * sum(len(g) for g in groups))
    w = np.array([0.5 / len(true)] * len(true) + [0.5 / len(groups) / len(g) for g in groups for _ in g])
    wrong = [s for s in samples if s.case in ("other", "mirrored")]
    right_fixes = [s for s in right if s.confidence is not None and s.confidence >= accept_confidence]
    return Fit(localizer, scale, _logistic(x, y, w),
               fix_rate=_share(wrong, lambda s: s.confidence is not None and s.confidence >= accept_confidence),
               accept_rate=_share(right, lambda s: s.label is True and s.confidence >= accept_confidence),
               false_match_prob=_share(right_fixes, lambda s: s.label is False),
               n_true=len(true), n_false_right=len(false_right), n_false_wrong=len(false_wrong),
               accept_lr_factor=_share(wrong, lambda s: s.confidence is not None)
               / max(1e-9, _share(right, lambda s: s.label is True)))


def _share(items: list, pred) -> float:
    return sum(1 for s in items if pred(s)) / len(items) if items else 0.0


def sigma_coverage(samples: list[Sample], scale: float) -> dict:
    """The true fixes' errors against ``scale`` x the localizer's sigma: share within 1 / 2 / 3 sigma (a DRMS sigma
    holds 63 / 98 / 99.99 % of a normal error) and RMS error / sigma."""
    r = [s.error_m / (scale * s.sigma_m) for s in _classes(samples)[0] if s.sigma_m]
    if not r:
        return {"n": 0}
    return {"n": len(r), "within_1": _share(r, lambda v: v <= 1), "within_2": _share(r, lambda v: v <= 2),
            "within_3": _share(r, lambda v: v <= 3), "rms_ratio": math.sqrt(sum(v * v for v in r) / len(r))}


def confidence_bins(samples: list[Sample], coeffs: tuple[float, float]) -> list[dict]:
    """Per confidence bin: true and false fixes, the measured density ratio false / true and the fitted one."""
    t, fr, fw, _ = _classes(samples)
    true, false = [s.confidence for s in t], [s.confidence for s in fr + fw]
    rows = []
    for lo, hi in zip(BINS[:-1], BINS[1:]):
        nt = sum(1 for c in true if lo <= c < hi)
        nf = sum(1 for c in false if lo <= c < hi)
        measured = (nf / len(false)) / (nt / len(true)) if nt and false and true else None
        mid = 0.5 * (lo + min(hi, 1.0))
        rows.append({"bin": [lo, min(hi, 1.0)], "true": nt, "false": nf, "lr_measured": measured,
                     "lr_fitted": math.exp(coeffs[0] + coeffs[1] * mid)})
    return rows


def apply_fit(config: NavConfig, f: Fit) -> NavConfig:
    """``config`` with the fitted confidence likelihood ratio and rates for ``f.localizer``. The filter's
    ``sigma_scale`` is left as configured: the fitted one is the scatter of true matches alone, while the filter's
    measurement noise also stands for what its motion model misses (README, "Track integrity")."""
    e = config.estimator
    lr = {**e.integrity_confidence_lr, f.localizer: list(f.confidence_lr)}
    return dataclasses.replace(config, estimator=dataclasses.replace(
        e, integrity_confidence_lr=lr, integrity_fix_rate=min(0.99, max(0.01, f.fix_rate)),
        integrity_accept_rate=min(0.99, max(0.01, f.accept_rate)), false_match_prob=f.false_match_prob))


#: pseudo-fixes at the pooled rate that each context's false-match rate is shrunk towards (a context met on a few
#: dozen fixes, e.g. after a weak frame, would otherwise take its rate from one or two false matches)
SHRINK_FIXES = 20.0


def _solve_rate(items: list[tuple[float, int]], n_false: int, prior_rate: float = 0.0,
                prior_fixes: float = 0.0) -> float:
    """The false-match rate ``p`` with ``sum_i w_i(p) + k p = n_false + k p0``, ``w_i = p_n L / (p_n L + 1 -
    p_n)``, ``p_n = 1 - (1 - p)^n`` over ``items`` = (L, n windows as the estimator priced the fix,
    :meth:`navsvc.integrity.TrackIntegrity.false_prob`), shrunk by ``k = prior_fixes`` pseudo-fixes towards ``p0 =
    prior_rate`` (bisection; 0 without false ones and without a prior)."""
    target = n_false + prior_fixes * prior_rate
    if target <= 0:
        return 0.0

    def expected(p: float) -> float:
        total = prior_fixes * p
        for L, n in items:
            pn = 1.0 - (1.0 - p) ** max(1, n)
            total += pn * L / (pn * L + 1.0 - pn)
        return total

    lo, hi = 0.0, 0.999
    if expected(hi) < target:
        return hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if expected(mid) < target else (lo, mid)
    return 0.5 * (lo + hi)


def fit_track(runs: list[dict]) -> dict:
    """From track replays on right maps: the false-match rates after an accepted frame (with every re-acquisition)
    and after one without, by moment matching (the model's chances that the accepted fixes are false, each priced as
    the estimator priced it: ``rate_windows`` of :class:`sim.offline.TrackFrame`, add up to the false ones
    counted, error > ``FALSE_M``), each shrunk towards the rate of both contexts pooled by ``SHRINK_FIXES`` pseudo-fixes
    (the track depends on the rates only through ``fuse_max_false_prob``, so one pass suffices), and the prior's tail ``(eps, kappa)``,
    an exponential mixture fitted by EM to ``d2 / 2`` of the true fixes (error < ``TRUE_M``) met while TRACKING."""
    from .calibration_data import FALSE_M, TRUE_M

    out: dict = {}
    frames = [x for r in runs if r["case"] == "right" for x in r["frames"]]
    fixed = [x for x in frames if x.outcome in ("accepted", "jump") and x.lr is not None]
    def items_and_false(group: list) -> tuple[list[tuple[float, int]], int]:
        n_false = sum(1 for x in group if x.fix_error_m is not None and x.fix_error_m > FALSE_M)
        return [(x.lr, x.rate_windows) for x in group], n_false

    pooled = _solve_rate(*items_and_false(fixed))
    out["false_match_prob_pooled"] = pooled
    for key, ctx in (("false_match_prob", False), ("false_match_prob_after_miss", True)):
        # a re-acquisition is priced at false_match_prob whatever came before it (TrackIntegrity._jump_rate)
        group = [x for x in fixed if (not ctx if x.outcome == "jump" else x.after_miss == ctx)]
        items, n_false = items_and_false(group)
        out[key] = _solve_rate(items, n_false, pooled, SHRINK_FIXES)
        out[f"{key}_unshrunk"] = _solve_rate(items, n_false)
        out[f"{key}_counts"] = [len(group), n_false]
    y = np.array([0.5 * x.d2 for x in frames if x.state_before == "TRACKING" and x.d2 is not None
                  and x.fix_error_m is not None and x.fix_error_m < TRUE_M])
    eps, scale = 0.2, 9.0
    for _ in range(200):
        if y.size < 10:
            break
        a = (1 - eps) * np.exp(-y)
        b = eps / scale * np.exp(-y / scale)
        r = b / np.maximum(a + b, 1e-300)
        eps = float(np.clip(r.mean(), 1e-3, 0.9))
        scale = float(max(1.0, (r * y).sum() / max(1e-9, r.sum())))
    out["integrity_prior_tail"] = [eps, math.sqrt(scale)]
    out["tail_samples"] = int(y.size)
    return out


def apply_track_fit(config: NavConfig, t: dict) -> NavConfig:
    e = config.estimator
    return dataclasses.replace(config, estimator=dataclasses.replace(
        e, false_match_prob=t["false_match_prob"], false_match_prob_after_miss=t["false_match_prob_after_miss"],
        integrity_prior_tail=list(t["integrity_prior_tail"])))
