"""The offset test: is the map's georeference off? Two filters from the initial position.

A map shifted by ``delta`` (right content, wrong coordinates) gives fixes that agree with each other, so no run of
consistent fixes can rule it out; only the initial position (GNSS before denial, or a configured one) can. With a
motion model that does not care where it starts, "the map is offset by ``delta ~ N(0, offset_sigma_m^2 I)``" is
the same as "the initial position has covariance ``P0 + offset_sigma_m^2 I``" (so the test is also the one that
trips on a GNSS position far off). So :class:`AnchorCheck` runs two Kalman filters
(:class:`navsvc.filter.ConstantVelocityFilter`, the estimator's motion model, no gate) on the same confident fixes:
``F0`` from ``P0`` ("no offset") and ``F1`` from ``P0 + offset_sigma_m^2 I`` ("offset"), and updates
``P(offset)`` by the ratio of each fix's predictive likelihoods, ``p1(z) / p0(z)``. Each likelihood is robust to
false matches: ``(1 - pf) N(z; prediction, S) + pf / A`` (``pf`` the chance the fix is a false match from its
confidence alone, ``A`` the placements it was drawn from), and a filter takes the fix only where the fix is likelier
true than false under it. A shifted map's fixes are outliers to ``F0`` and consistent to ``F1``: the odds grow with
every one. A right map's fixes agree with both, ``F1`` is the wider, and the odds fall, until the two filters have
forgotten their start (their covariances within ``CONVERGED_RATIO``) and the fixes no longer tell them apart. The
test also ends, before a fix, once ``F0`` alone is as vague as the offset (its worst-axis variance beyond
``offset_sigma_m^2``): the initial position has faded and nothing can be told any more. Either way ``risk`` then
stays as it is until the next initial position, so a flight whose first confident fix comes only after the start
has faded (about 20 s after GNSS with the default 5 m/s velocity uncertainty) keeps the prior ``P(offset)``.

Frames: the mosaic's local ENU frame, metres; time the autopilot's clock in microseconds.
"""

from __future__ import annotations

import math

import numpy as np

from .filter import ConstantVelocityFilter

#: the test ends once trace(P1) <= this x trace(P0): the fixes no longer tell the two starts apart
CONVERGED_RATIO = 1.05
#: bounds on P(offset): no amount of evidence makes it certain
MIN_RISK, MAX_RISK = 1e-6, 1.0 - 1e-6


def _likelihood(flt: ConstantVelocityFilter, t_us: int, z: np.ndarray, R: np.ndarray, pf: float,
                uniform: float) -> tuple[float, bool]:
    """The robust predictive likelihood of fix ``z`` under ``flt`` and whether it is likelier true than false."""
    prior = flt.predict(t_us)
    S = prior.pos_cov + R
    v = z - prior.x[:2]
    d2 = float(v @ np.linalg.solve(S, v))
    normal = math.exp(-0.5 * min(d2, 200.0)) / (2.0 * math.pi * math.sqrt(max(1e-12, float(np.linalg.det(S)))))
    true, false = (1.0 - pf) * normal, pf * uniform
    return true + false, true > false


class AnchorCheck:
    """``risk`` = P(the map's georeference is off), from the fixes after an initial position. Not thread-safe."""

    def __init__(self, accel_psd: float, max_speed_mps: float, vel_tau_s: float, offset_sigma_m: float,
                 prior_risk: float):
        self._args = (accel_psd, 1.0, max_speed_mps, vel_tau_s)
        self.offset_var = float(offset_sigma_m) ** 2
        self.prior_risk = float(prior_risk)
        self.risk = self.prior_risk
        self.active = False
        self._f0 = ConstantVelocityFilter(*self._args)
        self._f1 = ConstantVelocityFilter(*self._args)

    def reset(self, t_us: int, east_m: float, north_m: float, pos_cov: np.ndarray, vel_var: float) -> None:
        """A new initial position (local ENU, covariance ``pos_cov`` m^2): the test starts again at the prior."""
        self.risk = self.prior_risk
        self.active = self.prior_risk > 0
        self._f0.reset(t_us, east_m, north_m, pos_cov, vel_var=vel_var)
        self._f1.reset(t_us, east_m, north_m, np.asarray(pos_cov) + np.eye(2) * self.offset_var, vel_var=vel_var)

    def on_fix(self, t_us: int, z_enu_m: tuple[float, float], R: np.ndarray, pf: float, placement_m2: float) -> None:
        """A fix (local ENU, covariance ``R``) with false-match chance ``pf`` from ``placement_m2`` of placements."""
        if not self.active:
            return
        if float(np.linalg.eigvalsh(self._f0.predict(t_us).pos_cov).max()) > self.offset_var:
            self.active = False  # the initial position has faded: F0 is as vague as an offset, nothing to tell
            return
        z = np.asarray(z_enu_m, dtype=np.float64)
        R = np.asarray(R, dtype=np.float64)
        uniform = 1.0 / max(1.0, float(placement_m2))
        p0, take0 = _likelihood(self._f0, t_us, z, R, pf, uniform)
        p1, take1 = _likelihood(self._f1, t_us, z, R, pf, uniform)
        odds = self.risk / (1.0 - self.risk) * p1 / max(1e-300, p0)
        self.risk = min(MAX_RISK, max(MIN_RISK, odds / (1.0 + odds)))
        if take0:
            self._f0.update(t_us, (float(z[0]), float(z[1])), R, gate=False)
        if take1:
            self._f1.update(t_us, (float(z[0]), float(z[1])), R, gate=False)
        tr0 = float(np.trace(self._f0.predict(t_us).pos_cov))
        tr1 = float(np.trace(self._f1.predict(t_us).pos_cov))
        if take0 and take1 and tr1 <= CONVERGED_RATIO * tr0:
            self.active = False
