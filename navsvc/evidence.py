"""What each frame tells the integrity monitors: the estimator's outcomes turned into evidence for
:class:`navsvc.integrity.TrackIntegrity` and :class:`navsvc.anchor.AnchorCheck`.

:class:`EvidenceFeed` holds both monitors and what they need between frames: the last view that gave evidence (for
the views' independence, :func:`navsvc.integrity.view_independence`), the last searched frame's best fix when it
was not fused (:class:`LeadFix`, what a re-acquisition is weighed against besides the prior: :mod:`navsvc.integrity`,
"A re-acquisition's lead"), and the false-match term of the reported covariance. Frames: the mosaic's local ENU
frame, metres; covariances m^2; time the autopilot clock in microseconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .anchor import AnchorCheck
from .config import EstimatorConfig
from .filter import ConstantVelocityFilter, FilterState, unknown_vel_var
from .integrity import FixEvidence, LeadEvidence, TrackIntegrity, gate_share, prior_mass, view_independence
from .search import MapExtent, extent_coverage

#: only fixes at most this likely to be false matches (from their confidence) take part in the offset test
ANCHOR_MAX_FALSE = 0.1


@dataclass(frozen=True)
class LeadFix:
    """The best fix of the last frame searched when it was not fused (a LOST search's, or one gated): local ENU
    position (m), covariance ``R`` (m^2), time, and the chance ``true_prob`` that it is a true match, priced as a
    re-acquisition would have been."""

    t_us: int
    east_m: float
    north_m: float
    R: np.ndarray
    true_prob: float


class EvidenceFeed:
    """The integrity monitors of one estimator. Not thread-safe (the estimator's frame loop)."""

    def __init__(self, config: EstimatorConfig, localizer_name: str, extent: MapExtent):
        c = self.config = config
        self.extent = extent
        self.integrity = TrackIntegrity(
            c.integrity_accept_rate, c.integrity_fix_rate, c.integrity_init_map_risk, c.false_match_prob, c.gate_d2,
            confidence_coeffs=tuple(c.integrity_confidence_lr.get(localizer_name, (0.0, 0.0))),
            false_match_prob_after_miss=c.false_match_prob_after_miss,
            init_offset_risk=c.integrity_init_offset_risk, prior_tail=tuple(c.integrity_prior_tail))
        self.anchor = AnchorCheck(c.accel_psd, c.max_speed_mps, c.vel_tau_s, c.integrity_offset_sigma_m,
                                  c.integrity_init_offset_risk)
        self._last_view: tuple[float, float] | None = None
        self._last_view_t_us: int | None = None
        #: the last searched frame's best fix when it was not fused (none after a fused one or a new start)
        self.lead: LeadFix | None = None

    def reset(self, t_us: int, east_m: float, north_m: float, pos_cov: np.ndarray, vel_var: float) -> None:
        """A new initial position: both monitors start again."""
        self.integrity.restart()
        self.anchor.reset(t_us, east_m, north_m, pos_cov, vel_var)
        self._last_view, self._last_view_t_us = None, None
        self.lead = None

    def lead_evidence(self, t_us: int, fix_enu_m: tuple[float, float], R: np.ndarray, confidence: float,
                      placement_m2: float, footprint_m: float) -> LeadEvidence | None:
        """A re-acquisition's fix (local ENU, covariance ``R``, drawn from ``placement_m2``) against :attr:`lead`:
        the lead propagated to ``t_us`` by the estimator's motion model from an unknown velocity (as a jump
        restarts the track), its chance of being true times the two views' independence; ``None`` without one."""
        lead = self.lead
        if lead is None or lead.t_us > t_us:
            return None
        c = self.config
        flt = ConstantVelocityFilter(c.accel_psd, c.gate_d2, c.max_speed_mps, c.vel_tau_s)
        flt.reset(lead.t_us, lead.east_m, lead.north_m, lead.R,
                  vel_var=unknown_vel_var(c.accel_psd, c.vel_tau_s, c.init_vel_sigma_mps ** 2))
        pred = flt.predict(t_us)
        v = (fix_enu_m[0] - pred.east_m, fix_enu_m[1] - pred.north_m)
        share = lead.true_prob * view_independence((lead.east_m, lead.north_m), fix_enu_m, footprint_m)
        return LeadEvidence(FixEvidence(confidence, v, pred.pos_cov + np.asarray(R), placement_m2), share)

    def _independence(self, east_m: float, north_m: float, footprint_m: float, t_us: int) -> float:
        """This frame's view against the last one that gave evidence; this one becomes the last."""
        lam = view_independence(self._last_view, (east_m, north_m), footprint_m)
        self._last_view, self._last_view_t_us = (east_m, north_m), t_us
        return lam

    def _lost_independence(self, t_us: int, footprint_m: float) -> float:
        """While LOST the view's position is not known: it is taken to have moved ``init_vel_sigma_mps`` x the time
        since the last frame that gave evidence (the prior's mean stands still)."""
        if self._last_view is None or self._last_view_t_us is None:
            self._last_view, self._last_view_t_us = (0.0, 0.0), t_us
            return 1.0
        moved_m = self.config.init_vel_sigma_mps * max(0.0, (t_us - self._last_view_t_us) / 1e6)
        e, n = self._last_view
        lam = view_independence((e, n), (e + moved_m, n), footprint_m)
        self._last_view, self._last_view_t_us = (e + moved_m, n), t_us
        return lam

    def miss(self, prior: FilterState, R: np.ndarray, placement_m2: float, footprint_m: float, t_us: int,
             confidence: float | None = None) -> None:
        """A window searched around the prior (not LOST) gave no accepted fix (``R``: the fix's, or the last one's;
        ``confidence``: the fix's, ``None`` without one)."""
        if placement_m2 <= 0:
            return
        q = gate_share(prior.pos_cov + R, self.config.gate_d2, placement_m2)
        self.integrity.on_miss(q, self._independence(prior.east_m, prior.north_m, footprint_m, t_us), confidence)

    def fix(self, t_us: int, prior: FilterState, fix_enu_m: tuple[float, float], R: np.ndarray, confidence: float,
            placements_m2: list[float], lost: bool, outcome: str, searched: list[tuple[float, float]],
            side_m: float, footprint_m: float) -> FixEvidence:
        """A frame with a best fix (local ENU, covariance ``R``) of ``confidence`` from windows of ``side_m``
        centred on ``searched`` with ``placements_m2`` each; ``outcome``: ``accepted``, ``jump`` or ``gated``. The
        offset test sees every confident fix; a LOST search that did not re-acquire tells about the map; a gated
        search's outcome about the track."""
        fe, fn = fix_enu_m
        v = (fe - prior.east_m, fn - prior.north_m)
        total = float(sum(placements_m2))
        evidence = FixEvidence(confidence, v, prior.pos_cov + R, placements_m2[0] if placements_m2 else 0.0)
        n_search = self.search_count(total, len(searched), footprint_m)
        lead = self.lead_evidence(t_us, fix_enu_m, R, confidence, total, footprint_m) if outcome == "jump" else None
        self.lead = None
        if outcome not in ("accepted", "jump") and total > 0:
            wide = FixEvidence(confidence, v, prior.pos_cov + R, total)
            self.lead = LeadFix(int(t_us), float(fe), float(fn), np.asarray(R, dtype=np.float64),
                                1.0 - self.integrity.false_prob(wide, n_search))
        pf = self.integrity.confidence_false(confidence)
        if pf <= ANCHOR_MAX_FALSE and self.anchor.active:
            self.anchor.on_fix(t_us, fix_enu_m, R, pf, total)
            self.integrity.offset_risk = self.anchor.risk
        if outcome == "jump":
            self.integrity.on_jump(FixEvidence(confidence, v, prior.pos_cov + R, total), n_search, lead)
            self._last_view, self._last_view_t_us = (fe, fn), t_us
        elif lost:
            mass = max(prior_mass(prior.pos_cov, total),
                       self.config.integrity_on_map_prob * extent_coverage(self.extent, searched, side_m))
            self.integrity.on_lost_search(confidence, mass, self._lost_independence(t_us, footprint_m))
        elif outcome == "accepted":
            self.integrity.on_accept(evidence, self._independence(fe, fn, footprint_m, t_us))
        else:
            self.miss(prior, R, evidence.placement_m2, footprint_m, t_us, confidence)
        return evidence

    def false_prob(self, prior: FilterState, fix_enu_m: tuple[float, float], R: np.ndarray, confidence: float,
                   placement_m2: float, n_windows: int = 0, footprint_m: float = 0.0) -> float:
        """The chance that a fix (local ENU, covariance ``R``) drawn from ``placement_m2`` of placements around the
        prior is a false match, before it is fused or jumped to: the monitor's ``w`` (:mod:`navsvc.integrity`;
        ``n_windows`` > 0: the best of a wide search over that many windows, ``placement_m2`` all of theirs, weighed
        against :attr:`lead` too, as a re-acquisition)."""
        v = (fix_enu_m[0] - prior.east_m, fix_enu_m[1] - prior.north_m)
        n = self.search_count(placement_m2, n_windows, footprint_m) if n_windows > 0 else 0
        lead = self.lead_evidence(prior.t_us, fix_enu_m, R, confidence, placement_m2, footprint_m) if n else None
        return self.integrity.false_prob(FixEvidence(confidence, v, prior.pos_cov + R, placement_m2), n, lead)

    def search_count(self, placement_m2: float, n_windows: int, footprint_m: float) -> int:
        """How many windows of the calibrated size (``search_side_m``, where the false-match rate and the confidence
        likelihood ratio were measured) a wide search amounts to: at least its own window count, more where its
        windows are larger (the best of more placements is a stronger false peak)."""
        ref_m2 = max(1.0, self.config.search_side_m - footprint_m) ** 2
        return max(1, int(n_windows), int(math.ceil(placement_m2 / ref_m2 - 1e-9)))

    def false_match_cov(self, prior: FilterState, R: np.ndarray) -> np.ndarray:
        """The false-match term of the reported covariance after a gated update (m^2).

        ``w`` is the chance that the accepted fix is a false match (:mod:`navsvc.integrity`: the false-match rate,
        the fix's confidence and where it lies against the prior, over the window's view placements on valid map);
        such a fix, uniform inside the gate ``v^T S^-1 v <= gate_d2``, is off the prior by a covariance of
        ``gate_d2 / 4 S``: the term is ``w gate_d2 / 4 S``. It matters where the prior is vague (after a gap the
        gate covers most of the window and cannot tell a false match from a true one) and vanishes for a tight
        prior or a confident fix."""
        if self.config.false_match_prob <= 0 and self.config.false_match_prob_after_miss <= 0:
            return np.zeros((2, 2))
        return self.integrity.last_w * self.config.gate_d2 / 4.0 * (prior.pos_cov + R)
