"""Closed loop: the emulated vehicle's own navigation, dead reckoning corrected by the fixes its autopilot accepted.

The vehicle flies the sequence's ground-truth path (WGS84 positions at the frames' times, straight lines in the
local ENU frame between them). Its navigation integrates the true velocity plus a velocity error: a constant bias
(``bias_mps`` towards ``bias_azimuth_deg``, drawn from ``seed`` when not given) plus a random walk
(``random_walk_mps_per_sqrt_s``, seeded), in steps of ``step_s``. Two estimates share that one drift realisation:

- ``navsvc``: after each frame, a fix the emulated autopilot *accepted* (:mod:`sim.acceptance`) pulls the estimate
  towards it with a scalar Kalman-like gain ``K = P / (P + R)``, ``R = sigma^2 / 2`` per axis from the reported
  1-sigma (DRMS) and ``P`` the estimate's per-axis variance, which grows as ``(sqrt(P) + sigma_v dt)^2 +
  q^2 dt^3 / 3`` (``sigma_v = bias_mps / sqrt(2)``, ``q`` the random walk) and shrinks to ``(1 - K) P`` at a fix.
  The filter has no velocity state, so it never learns the bias (a real EKF would, and would do better).
- ``dead_reckoning``: the same integration with no correction.

The drift is the horizontal distance (local ENU metres, :class:`maps.LocalFrame` at the first frame) from the truth,
sampled at every integration step; the report's ``closed_loop`` block gives the max and final drift of each and
whether it stayed within ``corridor_m``. The navsvc estimate is what the emulator streams in GLOBAL_POSITION_INT
(the daemon itself does not read the autopilot's position after initialisation, so the loop closes at the autopilot).
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

from maps import LocalFrame

from .errors import SimConfigError
from .sequence import SequenceItem

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Drift model and corridor. Speeds m/s, random walk m/s/sqrt(s), azimuth degrees clockwise from north."""

    bias_mps: float = 0.3
    bias_azimuth_deg: float | None = None
    random_walk_mps_per_sqrt_s: float = 0.02
    seed: int = 0
    step_s: float = 0.1
    corridor_m: float = 20.0
    init_sigma_m: float = 2.0

    def __post_init__(self) -> None:
        for name in ("bias_mps", "random_walk_mps_per_sqrt_s", "init_sigma_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise SimConfigError(f"closed loop {name} must be >= 0, got {v!r}")
        for name in ("step_s", "corridor_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise SimConfigError(f"closed loop {name} must be > 0, got {v!r}")
        if self.bias_azimuth_deg is not None and not math.isfinite(self.bias_azimuth_deg):
            raise SimConfigError(f"closed loop bias_azimuth_deg must be finite, got {self.bias_azimuth_deg!r}")


class ClosedLoop:
    """Run alongside a replay: :meth:`advance` to each frame's time (returns the navsvc-corrected estimate for
    GLOBAL_POSITION_INT), :meth:`correct` with each accepted fix, :meth:`summary` for the report."""

    def __init__(self, config: ClosedLoopConfig, items: Sequence[SequenceItem]):
        if not items:
            raise SimConfigError("closed loop needs a sequence with at least one frame, got none")
        self.config = config
        first = items[0]
        self.frame = LocalFrame(first.truth_lat_deg, first.truth_lon_deg)
        self._t_s = np.array([it.t_us / 1e6 for it in items])
        east, north = self.frame.to_enu(np.array([it.truth_lat_deg for it in items]),
                                        np.array([it.truth_lon_deg for it in items]))
        self._truth = np.stack([np.asarray(east, float), np.asarray(north, float)], axis=1)
        rng = np.random.default_rng(config.seed)
        az = config.bias_azimuth_deg if config.bias_azimuth_deg is not None else float(rng.uniform(0.0, 360.0))
        self.bias_azimuth_deg = float(az % 360.0)
        self._bias = config.bias_mps * np.array([math.sin(math.radians(az)), math.cos(math.radians(az))])
        self._rng = rng
        self._walk = np.zeros(2)
        self._t = float(self._t_s[0])
        self.nav = self._truth[0].copy()
        self.dr = self._truth[0].copy()
        self.var_m2 = config.init_sigma_m ** 2 / 2.0
        self.fixes_used = 0
        self._max = {"navsvc": 0.0, "dead_reckoning": 0.0}
        self.samples: list[dict[str, float]] = []

    def _truth_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Truth position (ENU m) and velocity (m/s) at ``t_s``: linear between frames."""
        i = int(np.clip(np.searchsorted(self._t_s, t_s, side="right") - 1, 0, len(self._t_s) - 1))
        if i >= len(self._t_s) - 1:
            return self._truth[-1].copy(), np.zeros(2)
        dt = self._t_s[i + 1] - self._t_s[i]
        if dt <= 0:
            return self._truth[i + 1].copy(), np.zeros(2)
        vel = (self._truth[i + 1] - self._truth[i]) / dt
        return self._truth[i] + vel * (t_s - self._t_s[i]), vel

    def _note(self, t_s: float) -> None:
        truth, _ = self._truth_at(t_s)
        for name, est in (("navsvc", self.nav), ("dead_reckoning", self.dr)):
            self._max[name] = max(self._max[name], float(np.hypot(*(est - truth))))

    def advance(self, item: SequenceItem) -> tuple[float, float]:
        """Integrate both estimates to the item's time; the navsvc estimate as WGS84 (lat, lon)."""
        c = self.config
        t_end = item.t_us / 1e6
        sigma_v = c.bias_mps / math.sqrt(2.0)
        while self._t < t_end - 1e-9:
            dt = min(c.step_s, t_end - self._t)
            _, vel = self._truth_at(self._t)
            step = (vel + self._bias + self._walk) * dt
            self.nav = self.nav + step
            self.dr = self.dr + step
            self._walk = self._walk + c.random_walk_mps_per_sqrt_s * math.sqrt(dt) * self._rng.standard_normal(2)
            self.var_m2 = (math.sqrt(self.var_m2) + sigma_v * dt) ** 2 + c.random_walk_mps_per_sqrt_s ** 2 * dt ** 3 / 3
            self._t += dt
            self._note(self._t)
        return self.latlon()

    def latlon(self) -> tuple[float, float]:
        lat, lon = self.frame.to_latlon(float(self.nav[0]), float(self.nav[1]))
        return float(lat), float(lon)

    def correct(self, lat_deg: float, lon_deg: float, sigma_m: float | None) -> None:
        """Blend an accepted fix (WGS84, reported 1-sigma DRMS) into the navsvc estimate."""
        if sigma_m is None or not (math.isfinite(sigma_m) and sigma_m > 0):
            log.debug("closed loop: fix without a usable sigma (%r) not blended", sigma_m)
            return
        east, north = self.frame.to_enu(lat_deg, lon_deg)
        z = np.array([float(east), float(north)])
        r = sigma_m ** 2 / 2.0
        gain = self.var_m2 / (self.var_m2 + r)
        self.nav = self.nav + gain * (z - self.nav)
        self.var_m2 = (1.0 - gain) * self.var_m2
        self.fixes_used += 1
        self._note(self._t)

    def record(self) -> None:
        """Keep the current drifts (after the frame's correction, if any) as one per-frame sample."""
        truth, _ = self._truth_at(self._t)
        self.samples.append({"t_s": self._t, "navsvc_m": float(np.hypot(*(self.nav - truth))),
                             "dead_reckoning_m": float(np.hypot(*(self.dr - truth)))})

    def summary(self) -> dict:
        """The report's ``closed_loop`` block."""
        c = self.config
        truth, _ = self._truth_at(self._t)
        out: dict = {"corridor_m": c.corridor_m, "drift": {**asdict(c), "bias_azimuth_deg": self.bias_azimuth_deg},
                     "fixes_used": self.fixes_used}
        for name, est in (("navsvc", self.nav), ("dead_reckoning", self.dr)):
            final = float(np.hypot(*(est - truth)))
            peak = max(self._max[name], final)
            out[name] = {"max_drift_m": peak, "final_drift_m": final, "within_corridor": peak <= c.corridor_m}
        out["per_frame"] = self.samples
        return out
