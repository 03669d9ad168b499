"""Track integrity: the probability that the estimate follows false matches or a map that is off (its *integrity
risk*).

A per-fix false-match term (``Estimator._false_match_cov``) covers one false match slipping through the gate of a
correct track. It cannot cover a track that is *itself* wrong: a re-acquisition on a look-alike place, a fix taken
through a gate as wide as the window, a map that does not show what the camera sees (a wrong or outdated map), or a
map whose georeference is off (right content, shifted), where every later fix agrees with the last and the filter
reports a small covariance around the wrong place. This monitor carries three beliefs:

- ``track_risk`` = P(the track is wrong): the filter follows false matches;
- ``map_risk`` = P(the localizer gives false matches here, e.g. the map shows another place): never reset by a
  re-acquisition, so a map that kept disagreeing makes the next re-acquisition suspect too;
- ``offset_risk`` = P(the map's georeference is off): the one thing a run of mutually consistent fixes cannot
  rule out. It is tested against the initial position (below) and kept until the next one.

The published ``risk`` is ``1 - (1 - track_risk)(1 - offset_risk)``; the rule built on it (:func:`good_fix`): a
good fix only while ``risk <= max_integrity_risk``.

**Per-fix evidence** (:class:`FixEvidence`): how much likelier a fix is under "false match" than under "true
match", ``L = L_conf L_pos``:

- ``L_conf = exp(a + b c)`` of the localizer's confidence ``c`` (:func:`confidence_lr`; ``(a, b)`` per localizer,
  ``[estimator] integrity_confidence_lr``, fitted by ``python -m sim.calibration`` on the densities of the
  confidence of false and of true matches);
- ``L_pos`` of where it lies (:func:`position_lr`): a false match is uniform over the window's view placements on
  valid map pixels (area ``A``, m^2, :func:`navsvc.search.placement_area_m2`), a true one normal around the prior
  (innovation ``v``, covariance ``S``, ``d2 = v^T S^-1 v``) restricted to the window:
  ``L_pos = (1 - exp(-u)) / u exp(d2 / 2)`` with ``u = A / (2 pi sqrt(det S))``. A fix near the prediction of a
  tight prior is strong evidence for the track; with a prior as wide as the window (``u -> 0``) the position says
  nothing, and only the confidence does. The prior itself is not always right (a turn between sparse photos, a
  velocity learnt across a gap): a true match is normal around it with ``S`` at ``1 - eps`` and with ``kappa^2 S``
  at ``eps`` (:func:`robust_position_lr`; ``[estimator] integrity_prior_tail = [eps, kappa]``, fitted by
  ``python -m sim.calibration`` on the innovations of true fixes), so a true fix at the edge of an overconfident
  prior is not taken for a false one.

**Per-frame updates** of ``track_risk`` and ``map_risk`` (Bayes on the odds; frames treated as independent), for
frames searched around the prior:

- an accepted fix: likelihood ratio wrong/right ``L`` (the chance of some fix on a wrong map over that of a true
  fix on a right one, which would multiply it, measured 1.1 by ``python -m sim.calibration``, is taken as 1: the
  confidence's own likelihood ratio already says how likely a fix of that confidence is); then the chance that this
  fix itself is a false match,
  ``w = p L / (p L + 1 - p)`` with the false-match rate ``p = map_risk + (1 - map_risk) p0``, moves
  the track onto it: ``track_risk += (1 - track_risk) w``;
- a miss (no fix, or one outside the gate or below ``accept_confidence``): ``(1 - fix_rate q) / (1 - accept_rate)``
  (``fix_rate``: the share of frames with a fix of at least ``accept_confidence`` on a wrong map; ``accept_rate``:
  the share of frames with an accepted fix on a right track), ``q`` the gate's share of the placements
  (:func:`gate_share`);
- a re-acquisition (a jump to the most confident fix of ``n`` windows, no gate): ``track_risk = w`` with
  ``p = 1 - (1 - p)^n`` and ``L`` from the fix's confidence and its position against the prior over the placements
  of all ``n`` windows, and against the last searched frame's best fix where that one was not fused (below, "A
  re-acquisition's lead");
- the initial position (GNSS): ``track_risk = 0``, ``map_risk = init_map_risk``, ``offset_risk =
  init_offset_risk``.

**A re-acquisition's lead.** The frames before a re-acquisition often localized the vehicle already, too weakly to
be fused or jumped to (a LOST search's best fix below ``reacquire_confidence``, a fix outside the gate): a prior
standing still where the track was lost says nothing of that. The best fix of the last frame searched, when it was
not fused, is kept as the *lead* (:class:`navsvc.evidence.LeadFix`; a fused fix, a jump or a new initial position
clears it, a frame without a fix keeps it), with the chance ``pi`` that it is a true match, priced as a
re-acquisition of its search would have been. A re-acquisition is then weighed against both: a true match lies,
at ``s = pi x lambda``, where the lead and the motion since put the vehicle (the lead propagated by the estimator's
motion model from an unknown velocity, as a jump restarts the track), and otherwise around the prior, so
``L_pos = 1 / ((1 - s) / L_prior + s / L_lead)`` (:func:`seconded_position_lr`); ``lambda`` is the two views'
independence (:func:`view_independence`), since a false match seen again from the same ground agrees with itself.
A false match stays uniform over the placements. A re-acquisition that agrees with its lead is less suspect, one
that contradicts a likely true lead more.

**The offset test** (:class:`navsvc.anchor.AnchorCheck`, run by the estimator): a map shifted by ``delta`` gives
fixes that agree with each other and disagree with the initial position by ``delta``; two filters from the initial
position, one allowing an offset, tell them apart; ``offset_risk`` is its result.

**False matches come in runs.** Ground the localizer cannot match (a featureless field, a changed patch) spans
several frames: the false-match rate ``p0`` of a fix is ``false_match_prob_after_miss`` after a *weak* frame (the
localizer found nothing there, or nothing above ``WEAK_CONFIDENCE``), else ``false_match_prob`` (after an accepted
fix, a confident fix outside the gate, or for a re-acquisition); both fitted by ``python -m sim.calibration``
(embedded flight, default settings: 1 false in 77 accepted fixes after an accepted one, 5 in 15 after a weak frame,
none in 14 re-acquisitions).

**Overlapping views are not independent.** Two frames that see mostly the same ground give the same match, false or
true: a wrong map gives runs of mutually consistent false matches along a slow or video-rate flight, and a hovering
vehicle's fixes agree because its views do. Each frame's evidence therefore counts with its *independence*
``lambda = 1 - overlap`` (:func:`view_independence`: the share of its view's ground not seen by the previous frame
that gave evidence): the likelihood ratio is raised to ``lambda`` and the chance ``w`` scaled by it. A frame of new
ground counts fully, the same view again not at all.

**Frames searched while LOST** carry no evidence about a track that is already given up, but they do about the
map (:meth:`TrackIntegrity.on_lost_search`): on a right map the searched windows hold the truth with probability
``pi``, the prior's mass over the searched placements, or, where they cover the map, ``on_map_prob`` (the vehicle
flies over its map) times the share of the map they cover, and then give a true match at ``accept_rate``, so the
best fix's confidence ``c`` has the likelihood ratio wrong/right ``L_conf / (pi a + (1 - pi a) L_conf)``
(``a = accept_rate``); the frame that re-acquires the track is left to :meth:`TrackIntegrity.on_jump`. Frames
without a search (camera tilted) or whose window is off the map carry none. The rates and the threshold are measured
(``python -m sim.calibration``, README "Track integrity").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError

#: a frame whose best fix is below this confidence (or that has none) is weak: the next fix is likelier false
WEAK_CONFIDENCE = 0.3
MIN_PROB = 1e-6  # keeps the odds finite: no amount of evidence makes a track or a map certain
#: bounds on a likelihood ratio's logarithm (one frame never decides more than this)
MAX_LOG_LR = 20.0


def _det_sqrt(S: np.ndarray) -> float:
    return math.sqrt(max(1e-12, float(np.linalg.det(np.asarray(S, dtype=np.float64)))))


def gate_share(S: np.ndarray, gate_d2: float, placement_m2: float) -> float:
    """The share ``q`` of a window's view placements (``placement_m2``, m^2) inside the innovation gate
    ``v^T S^-1 v <= gate_d2`` (innovation covariance ``S``, m^2, of area ``pi gate_d2 sqrt(det S)``), capped at 1."""
    area = math.pi * gate_d2 * _det_sqrt(S)
    return min(1.0, area / max(1.0, placement_m2))


def position_lr(d2: float, S: np.ndarray, placement_m2: float) -> float:
    """``L_pos``: the density of a false match (uniform over ``placement_m2``) over that of a true one (normal
    around the prior, innovation covariance ``S``, restricted to the placements) at squared Mahalanobis distance
    ``d2``: ``(1 - exp(-u)) / u exp(d2 / 2)``, ``u = placement_m2 / (2 pi sqrt(det S))``."""
    u = max(1e-9, placement_m2) / (2.0 * math.pi * _det_sqrt(S))
    log_lr = math.log(-math.expm1(-u) / u) + 0.5 * max(0.0, float(d2))
    return math.exp(min(MAX_LOG_LR, max(-MAX_LOG_LR, log_lr)))


def prior_mass(S: np.ndarray, placement_m2: float) -> float:
    """The probability of a normal prior of covariance ``S`` (m^2) over a region of ``placement_m2`` around its mean,
    as for the equal-area ellipse: ``1 - exp(-A / (2 pi sqrt(det S)))``."""
    return -math.expm1(-max(0.0, placement_m2) / (2.0 * math.pi * _det_sqrt(S)))


def robust_position_lr(d2: float, S: np.ndarray, placement_m2: float, tail: tuple[float, float]) -> float:
    """:func:`position_lr` with a true match drawn from ``S`` at ``1 - eps`` and from ``kappa^2 S`` at ``eps``
    (``tail = (eps, kappa)``; ``eps = 0``: the normal prior alone)."""
    eps, kappa = tail
    core = position_lr(d2, S, placement_m2)
    if eps <= 0:
        return core
    k2 = kappa * kappa
    broad = position_lr(d2 / k2, np.asarray(S) * k2, placement_m2)
    return 1.0 / ((1.0 - eps) / core + eps / broad)


def seconded_position_lr(prior_lr: float, lead_lr: float, share: float) -> float:
    """``L_pos`` of a fix whose true position follows, at ``share``, from an earlier fix that was not fused (its
    likelihood ratio ``lead_lr``, :func:`robust_position_lr` against where that fix and the motion since put the
    vehicle) and otherwise from the prior (``prior_lr``): ``1 / ((1 - share) / prior_lr + share / lead_lr)``."""
    s = min(1.0, max(0.0, float(share)))
    return 1.0 / ((1.0 - s) / prior_lr + s / lead_lr)


def confidence_lr(confidence: float, coeffs: tuple[float, float]) -> float:
    """``L_conf = exp(a + b c)``: how much likelier confidence ``c`` is for a false match than for a true one."""
    a, b = coeffs
    c = float(confidence) if math.isfinite(confidence) else 0.0
    return math.exp(min(MAX_LOG_LR, max(-MAX_LOG_LR, a + b * c)))


def false_match_weight(p: float, lr: float) -> float:
    """The chance that a fix is a false match at a false-match rate ``p`` and a likelihood ratio ``lr`` (false over
    true) of its confidence and position: ``p lr / (p lr + 1 - p)``."""
    if p <= 0:
        return 0.0
    return p * lr / (p * lr + (1.0 - p))


def good_fix(state: str, confidence: float, integrity_risk: float, min_confidence: float,
             max_integrity_risk: float) -> bool:
    """The integrity rule, one place for every output: a good fix (GPS_INPUT/HIL_GPS ``fix_type`` 3, ODOMETRY
    ``quality`` > 0, a VISION_POSITION_ESTIMATE at all) only for a TRACKING estimate whose confidence (finite) is at
    least ``min_confidence`` and whose integrity risk is at most ``max_integrity_risk``."""
    c, r = float(confidence), float(integrity_risk)
    return state == "TRACKING" and math.isfinite(c) and c >= min_confidence and math.isfinite(r) \
        and r <= max_integrity_risk


def view_independence(prev_enu_m: tuple[float, float] | None, cur_enu_m: tuple[float, float],
                      footprint_m: float) -> float:
    """``1 - overlap`` of two north-up square views of side ``footprint_m`` centred on local ENU ``prev_enu_m`` and
    ``cur_enu_m`` (metres); 1 without a previous view."""
    if prev_enu_m is None or not footprint_m > 0:
        return 1.0
    fx = max(0.0, 1.0 - abs(cur_enu_m[0] - prev_enu_m[0]) / footprint_m)
    fy = max(0.0, 1.0 - abs(cur_enu_m[1] - prev_enu_m[1]) / footprint_m)
    return 1.0 - fx * fy


def _bayes(prob: float, lr_wrong: float) -> float:
    p = min(1.0 - MIN_PROB, max(MIN_PROB, prob))
    odds = p / (1.0 - p) * lr_wrong
    return min(1.0 - MIN_PROB, max(MIN_PROB, odds / (1.0 + odds)))


@dataclass(frozen=True)
class FixEvidence:
    """One fix as the monitor sees it: the localizer's confidence, the innovation against the prior (``v_m``, east
    and north metres), the innovation covariance ``S`` (2 x 2, m^2) and the view placements it was drawn from
    (``placement_m2``, m^2 of valid map)."""

    confidence: float
    v_m: tuple[float, float]
    S: np.ndarray
    placement_m2: float

    @property
    def d2(self) -> float:
        v = np.asarray(self.v_m, dtype=np.float64)
        return float(v @ np.linalg.solve(self.S, v))


@dataclass(frozen=True)
class LeadEvidence:
    """An earlier fix that was not fused (the best of the last frame searched, :meth:`TrackIntegrity.on_jump`) as
    the monitor weighs a re-acquisition against it: ``evidence`` the re-acquired fix against where the earlier fix
    and the motion since put the vehicle (innovation and covariance, the re-acquisition's placements), ``share``
    the chance that the earlier fix was a true match, times the independence of the two views."""

    evidence: FixEvidence
    share: float


class TrackIntegrity:
    """The integrity beliefs of one track. Not thread-safe (the estimator's frame loop)."""

    def __init__(self, accept_rate: float, fix_rate: float, init_map_risk: float, false_match_prob: float,
                 gate_d2: float, confidence_coeffs: tuple[float, float] = (0.0, 0.0),
                 false_match_prob_after_miss: float | None = None,
                 init_offset_risk: float = 0.01, prior_tail: tuple[float, float] = (0.0, 1.0)):
        for name, v in (("accept_rate", accept_rate), ("fix_rate", fix_rate), ("init_map_risk", init_map_risk)):
            if not (math.isfinite(v) and 0.0 < v < 1.0):
                raise ConfigError(f"integrity {name} must be in (0, 1), got {v!r}")
        after_miss = false_match_prob if false_match_prob_after_miss is None else false_match_prob_after_miss
        for name, v in (("false_match_prob", false_match_prob), ("false_match_prob_after_miss", after_miss)):
            if not (math.isfinite(v) and 0.0 <= v < 1.0):
                raise ConfigError(f"integrity {name} must be in [0, 1), got {v!r}")
        if not (math.isfinite(init_offset_risk) and 0.0 <= init_offset_risk < 1.0):
            raise ConfigError(f"integrity init_offset_risk must be in [0, 1), got {init_offset_risk!r}")
        if not (math.isfinite(gate_d2) and gate_d2 > 0):
            raise ConfigError(f"integrity gate_d2 must be > 0, got {gate_d2!r}")
        tail = tuple(float(x) for x in prior_tail)
        if len(tail) != 2 or not (0.0 <= tail[0] < 1.0 and math.isfinite(tail[1]) and tail[1] >= 1.0):
            raise ConfigError(f"integrity prior_tail must be [eps in [0, 1), kappa >= 1], got {prior_tail!r}")
        self.prior_tail = tail
        coeffs = tuple(float(x) for x in confidence_coeffs)
        if len(coeffs) != 2 or not all(math.isfinite(x) for x in coeffs):
            raise ConfigError(f"integrity confidence_lr must be two finite numbers [a, b], got {confidence_coeffs!r}")
        self.accept_rate = float(accept_rate)
        self.fix_rate = float(fix_rate)
        self.init_map_risk = float(init_map_risk)
        self.false_match_prob = float(false_match_prob)
        self.false_match_prob_after_miss = float(after_miss)
        self.after_miss = False  # the context of the next fix: the last frame searched was weak
        self.gate_d2 = float(gate_d2)
        self.confidence_coeffs = coeffs
        self.init_offset_risk = float(init_offset_risk)
        self.last_w = 0.0  # the chance that the last accepted fix was a false match (for the reported covariance)
        self.last_lr = 1.0  # its likelihood ratio L (false / true)
        #: the calibrated windows the last accepted or jumped-to fix's false-match rate was priced as (1: a gated fix;
        #: a re-acquisition: :meth:`navsvc.evidence.EvidenceFeed.search_count`), for the calibration to price it alike
        self.last_windows = 1
        self.restart()

    @property
    def risk(self) -> float:
        """The published integrity risk: the track is wrong, or the map's georeference is off."""
        return 1.0 - (1.0 - self.track_risk) * (1.0 - self.offset_risk)

    def _false_rate(self) -> float:
        p0 = self.false_match_prob_after_miss if self.after_miss else self.false_match_prob
        return self.map_risk + (1.0 - self.map_risk) * p0

    def confidence_false(self, confidence: float) -> float:
        """The chance that a fix of this confidence is a false match, from its confidence alone."""
        return false_match_weight(self._false_rate(), confidence_lr(confidence, self.confidence_coeffs))

    def fix_lr(self, fix: FixEvidence, lead: LeadEvidence | None = None) -> float:
        """``L = L_conf L_pos`` of one fix (module docstring); with ``lead``, ``L_pos`` also from the earlier unfused
        fix it agrees or disagrees with (:func:`seconded_position_lr`)."""
        pos = robust_position_lr(fix.d2, fix.S, fix.placement_m2, self.prior_tail)
        if lead is not None and lead.share > 0:
            ev = lead.evidence
            pos = seconded_position_lr(pos, robust_position_lr(ev.d2, ev.S, ev.placement_m2, self.prior_tail),
                                       lead.share)
        return confidence_lr(fix.confidence, self.confidence_coeffs) * pos

    def false_prob(self, fix: FixEvidence, n_windows: int = 0, lead: LeadEvidence | None = None) -> float:
        """The chance ``w`` that this fix is a false match at the current false-match rate (read only); with
        ``n_windows`` > 0, as the most confident fix of a wide search over that many windows (:meth:`on_jump`,
        ``lead`` as there)."""
        p = self._jump_rate(n_windows) if n_windows > 0 else self._false_rate()
        return false_match_weight(p, self.fix_lr(fix, lead))

    def _jump_rate(self, n_windows: int) -> float:
        """The false-match rate of the most confident fix of ``n_windows`` windows (a re-acquisition: the context of
        a fix after an accepted one, since it is the most confident of a wide search)."""
        p = self.map_risk + (1.0 - self.map_risk) * self.false_match_prob
        return 1.0 - (1.0 - p) ** max(1, int(n_windows))

    def restart(self) -> None:
        """A new initial position (GNSS or configured): the track is right, the map as likely wrong as ever, and
        the offset test starts again."""
        self.track_risk = 0.0
        self.map_risk = self.init_map_risk
        self.offset_risk = self.init_offset_risk
        self.after_miss = False

    def on_lost_search(self, confidence: float, prior_mass: float, independence: float = 1.0) -> None:
        """A LOST search whose best fix (confidence ``confidence``) did not re-acquire the track; ``prior_mass``:
        the prior's probability over the searched placements (:func:`prior_mass`)."""
        lam = min(1.0, max(0.0, float(independence)))
        lc = confidence_lr(confidence, self.confidence_coeffs)
        pa = min(1.0, max(0.0, float(prior_mass))) * self.accept_rate
        self.map_risk = _bayes(self.map_risk, (lc / (pa + (1.0 - pa) * lc)) ** lam)
        self.after_miss = not float(confidence) >= WEAK_CONFIDENCE

    def on_jump(self, fix: FixEvidence, n_windows: int = 1, lead: LeadEvidence | None = None) -> None:
        """The track was restarted at the most confident fix of a wide search over ``n_windows`` windows (no gate;
        ``fix.placement_m2`` the placements of all of them); ``lead``: the last searched frame's best fix, not
        fused, against which this one is also weighed (module docstring, "A re-acquisition's lead")."""
        self.last_lr = self.fix_lr(fix, lead)
        self.last_windows = max(1, int(n_windows))
        self.last_w = false_match_weight(self._jump_rate(n_windows), self.last_lr)
        self.track_risk = self.last_w
        self.after_miss = False

    def on_accept(self, fix: FixEvidence, independence: float = 1.0) -> None:
        """A fix was accepted through the gate; ``independence``: :func:`view_independence` from the previous frame
        that gave evidence."""
        lam = min(1.0, max(0.0, float(independence)))
        L = self.fix_lr(fix)
        lr = L ** lam
        self.track_risk = _bayes(self.track_risk, lr)
        self.map_risk = _bayes(self.map_risk, lr)
        self.last_lr = L
        self.last_windows = 1
        self.last_w = lam * false_match_weight(self._false_rate(), L)
        self.track_risk = self.track_risk + (1.0 - self.track_risk) * self.last_w
        self.after_miss = False

    def on_miss(self, q: float, independence: float = 1.0, confidence: float | None = None) -> None:
        """A window was searched around the prior (gate share ``q``) without an accepted fix (``confidence``: its
        best fix's, ``None`` without one)."""
        lam = min(1.0, max(0.0, float(independence)))
        lr = ((1.0 - self.fix_rate * q) / (1.0 - self.accept_rate)) ** lam
        self.track_risk = _bayes(self.track_risk, lr)
        self.map_risk = _bayes(self.map_risk, lr)
        self.after_miss = confidence is None or not confidence >= WEAK_CONFIDENCE
