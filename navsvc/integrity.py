"""Track integrity: the probability that the track follows false matches (its *integrity risk*).

A per-fix false-match term (``Estimator._false_match_cov``) covers one false match slipping through the gate of a
correct track. It cannot cover a track that is *itself* wrong: a re-acquisition on a look-alike place, a fix taken
through a gate as wide as the window, or a map that does not show what the camera sees (a wrong or outdated map),
where every later fix is a false match too and the filter, following them, reports a small covariance around the
wrong place. This monitor carries two beliefs across frames:

- ``risk`` = P(the track is wrong): the filter follows false matches;
- ``map_risk`` = P(the localizer gives false matches here, e.g. the map is wrong): never reset by a re-acquisition,
  so a map that kept disagreeing makes the next re-acquisition suspect too.

Hypotheses and rates (the defaults measured on the embedded Seneca flight, over its own ortho and over the ortho
rotated 180 degrees, outside LOST): on a right track a frame's fix is accepted at ``accept_rate`` (95 of 131);
on a wrong one the localizer returns a fix at ``fix_rate`` (33 of 40), landing anywhere among the window's view
placements, so inside the gate only with the gate's share ``q`` of the placement area (:func:`gate_share`).

Evidence per frame searched around the prior (Bayes on the odds, the same likelihood ratios for both beliefs):

- an accepted fix: likelihood ratio wrong/right ``fix_rate q / accept_rate`` (a fix inside a tight gate is strong
  evidence for the track, one inside a gate as wide as the window is none, or even slightly against it: 1.14 with
  the defaults); then the chance that this fix itself is
  a false match that the gate let in, ``w`` (:func:`false_match_weight` with the false-match rate
  ``map_risk + (1 - map_risk) false_match_prob``), moves the track onto a false fix: ``risk += (1 - risk) w``;
- a miss (no fix, or a fix outside the gate): ``(1 - fix_rate q) / (1 - accept_rate)``;
- a re-acquisition (a jump from a wide search of ``n`` windows, no gate): ``risk = 1 - (1 - w)^n`` with ``w`` at
  ``q = 1``: a wrong map or a false match in any of the windows;
- the initial position (GNSS): ``risk = 0``, ``map_risk = init_map_risk`` (the prior that the map is wrong).

Frames searched while LOST carry no evidence about a track that is already given up; nor do frames without a
search (camera tilted) or whose window is off the map. Frames are treated as independent, which they are not
(a wrong map can give a short run of mutually consistent false matches): the threshold's margin is measured, not
derived (docs/reliability.md). The rule built on it (:func:`good_fix`): a good fix only while
``risk <= max_integrity_risk``.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ConfigError

MIN_PROB = 1e-6  # keeps the odds finite: no amount of evidence makes a track or a map certain


def gate_share(S: np.ndarray, gate_d2: float, side_m: float, footprint_m: float) -> float:
    """The share ``q`` of a window's view placements (``(side - footprint)^2`` m^2) inside the innovation gate
    ``v^T S^-1 v <= gate_d2`` (innovation covariance ``S``, m^2, of area ``pi gate_d2 sqrt(det S)``), capped at 1."""
    reach_m = max(1.0, side_m - footprint_m)
    area = math.pi * gate_d2 * math.sqrt(max(0.0, float(np.linalg.det(S))))
    return min(1.0, area / (reach_m * reach_m))


def false_match_weight(p: float, q: float, gate_d2: float) -> float:
    """The chance that a fix which passed the gate is a false match: ``p q / (p q + (1 - p) (1 - exp(-gate_d2/2)))``
    for a false-match rate ``p`` (false matches land uniformly over the placements, a share ``q`` of them in the
    gate; a true match is in the gate with the chi-square(2) probability of ``gate_d2``)."""
    if p <= 0:
        return 0.0
    inside = (1.0 - p) * (1.0 - math.exp(-gate_d2 / 2.0))
    return p * q / (p * q + inside)


def good_fix(state: str, confidence: float, integrity_risk: float, min_confidence: float,
             max_integrity_risk: float) -> bool:
    """The integrity rule, one place for every output: a good fix (GPS_INPUT/HIL_GPS ``fix_type`` 3, ODOMETRY
    ``quality`` > 0, a VISION_POSITION_ESTIMATE at all) only for a TRACKING estimate whose confidence (finite) is at
    least ``min_confidence`` and whose integrity risk is at most ``max_integrity_risk``."""
    c, r = float(confidence), float(integrity_risk)
    return state == "TRACKING" and math.isfinite(c) and c >= min_confidence and math.isfinite(r) \
        and r <= max_integrity_risk


def _bayes(prob: float, lr_wrong: float) -> float:
    p = min(1.0 - MIN_PROB, max(MIN_PROB, prob))
    odds = p / (1.0 - p) * lr_wrong
    return min(1.0 - MIN_PROB, max(MIN_PROB, odds / (1.0 + odds)))


class TrackIntegrity:
    """The integrity beliefs of one track. Not thread-safe (the estimator's frame loop)."""

    def __init__(self, accept_rate: float, fix_rate: float, init_map_risk: float, false_match_prob: float,
                 gate_d2: float):
        for name, v in (("accept_rate", accept_rate), ("fix_rate", fix_rate), ("init_map_risk", init_map_risk)):
            if not (math.isfinite(v) and 0.0 < v < 1.0):
                raise ConfigError(f"integrity {name} must be in (0, 1), got {v!r}")
        if not (math.isfinite(false_match_prob) and 0.0 <= false_match_prob < 1.0):
            raise ConfigError(f"integrity false_match_prob must be in [0, 1), got {false_match_prob!r}")
        if not (math.isfinite(gate_d2) and gate_d2 > 0):
            raise ConfigError(f"integrity gate_d2 must be > 0, got {gate_d2!r}")
        self.accept_rate = float(accept_rate)
        self.fix_rate = float(fix_rate)
        self.init_map_risk = float(init_map_risk)
        self.false_match_prob = float(false_match_prob)
        self.gate_d2 = float(gate_d2)
        self.risk = 0.0
        self.map_risk = self.init_map_risk

    def _false_rate(self) -> float:
        return self.map_risk + (1.0 - self.map_risk) * self.false_match_prob

    def restart(self) -> None:
        """A new initial position (GNSS or configured): the track is right, the map as likely wrong as ever."""
        self.risk = 0.0
        self.map_risk = self.init_map_risk

    def on_jump(self, n_windows: int = 1) -> None:
        """The track was restarted at the most confident fix of a wide search over ``n_windows`` windows (no gate:
        ``q = 1`` in each)."""
        w = false_match_weight(self._false_rate(), 1.0, self.gate_d2)
        self.risk = 1.0 - (1.0 - w) ** max(1, int(n_windows))

    def on_accept(self, q: float) -> None:
        """A fix was accepted through a gate of share ``q`` (:func:`gate_share`)."""
        lr = self.fix_rate * q / self.accept_rate
        self.risk = _bayes(self.risk, lr)
        self.map_risk = _bayes(self.map_risk, lr)
        w = false_match_weight(self._false_rate(), q, self.gate_d2)
        self.risk = self.risk + (1.0 - self.risk) * w

    def on_miss(self, q: float) -> None:
        """A window was searched around the prior (gate share ``q``) without an accepted fix."""
        lr = (1.0 - self.fix_rate * q) / (1.0 - self.accept_rate)
        self.risk = _bayes(self.risk, lr)
        self.map_risk = _bayes(self.map_risk, lr)
