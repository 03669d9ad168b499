"""Closed loop: the emulated vehicle's own navigation, dead reckoning corrected by the fixes its autopilot accepted.

The vehicle flies the sequence's ground-truth path (WGS84 positions at the frames' times, straight lines in the
local ENU frame between them). Its navigation integrates a measured velocity: the true velocity plus a velocity
error made of a constant bias (``bias_mps`` towards ``bias_azimuth_deg``, drawn from ``seed`` when not given) and a
random walk (``random_walk_mps_per_sqrt_s``, seeded), in steps of ``step_s``. Two estimates share that one
measured velocity (one drift realisation):

- ``navsvc``: a small linear Kalman filter in the spirit of an autopilot EKF's position / velocity states, with the
  state [position, velocity error] per horizontal axis (east, north; the two axes are independent and have the same
  covariance, so one 2 x 2 covariance ``P`` serves both). Prediction, every step: the position integrates the
  measured velocity minus the estimated velocity error; the velocity error is a random walk, so
  ``F = [[1, -dt], [0, 1]]`` and ``Q = q^2 [[dt^3/3, -dt^2/2], [-dt^2/2, dt]]`` with ``q`` =
  ``random_walk_mps_per_sqrt_s``. Initial covariance: position ``init_sigma_m^2 / 2`` per axis (a DRMS sigma),
  velocity error ``bias_mps^2 / 2`` per axis (a bias of that size in an unknown direction), no correlation. The
  filter therefore knows the drift model's statistics exactly (not its realisation); it is the model a real EKF is
  tuned towards, with the IMU, attitude and wind states left out. Update, for each fix the emulated autopilot
  *accepted* (:mod:`sim.acceptance`): measurement = the fix's position (``H = [1, 0]``), ``R = sigma^2 / 2`` per axis
  from the reported 1-sigma (DRMS). Before the update the fix passes EKF3's position innovation consistency check:
  ``(innov_e^2 + innov_n^2) / (gate^2 (S_e + S_n)) < 1`` with ``S = P_pos + R`` per axis and ``gate`` =
  ``pos_gate_sigma`` (EK3_POS_I_GATE / 100, default 500 -> 5). A fix that fails it is not fused and is counted in
  ``fixes_gated``; EKF3's reset to the measurement after its position-check timeout (and its GPS glitch radius) is
  not modelled, so a long run of gated fixes leaves the filter on dead reckoning (with its learnt velocity error)
  while its covariance, and with it the gate, grows.
- ``dead_reckoning``: the same measured velocity integrated with no correction.

The navsvc estimate's DRMS sigma (``sqrt(2 P_pos)``) is the emulated EKF's reported accuracy
(``position_sigma_m`` per frame, ``position_sigma_max_m``), and ArduCopter's EKF failsafe is evaluated over the
filter (:mod:`sim.ekf_failsafe`: true 7 s + 1 s after the last fused fix; ``ekf_failsafe`` per frame and its first
time in the summary).

The drift is the horizontal distance (local ENU metres, :class:`maps.LocalFrame` at the first frame) from the truth,
sampled at every integration step and after each fused fix; the report's ``closed_loop`` block gives the max drift,
the time it happened at (``max_drift_t_s``) and the final drift of each estimate, whether it stayed within
``corridor_m``, ``fixes_used`` / ``fixes_gated``, and the filter's end state (``filter``: the estimated and the true
velocity error, east / north m/s, and the 1-sigma of position (DRMS) and velocity error (per axis)). ``per_frame``
has one sample per frame (after its fix, if any) with ``fix`` = ``"used"``, ``"gated"`` or ``None``. The navsvc
estimate is what the emulator streams in GLOBAL_POSITION_INT (the daemon itself does not read the autopilot's
position after initialisation, so the loop closes at the autopilot).
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

from maps import LocalFrame

from .ekf_failsafe import CopterEkfFailsafe
from .errors import SimConfigError
from .sequence import SequenceItem

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Drift model, filter gate and corridor. Speeds m/s, random walk m/s/sqrt(s), azimuth degrees clockwise from
    north, ``pos_gate_sigma`` in standard deviations (``math.inf``: no gate)."""

    bias_mps: float = 0.3
    bias_azimuth_deg: float | None = None
    random_walk_mps_per_sqrt_s: float = 0.02
    seed: int = 0
    step_s: float = 0.1
    corridor_m: float = 20.0
    init_sigma_m: float = 2.0
    pos_gate_sigma: float = 5.0

    def __post_init__(self) -> None:
        for name in ("bias_mps", "random_walk_mps_per_sqrt_s", "init_sigma_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise SimConfigError(f"closed loop {name} must be >= 0, got {v!r}")
        for name in ("step_s", "corridor_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise SimConfigError(f"closed loop {name} must be > 0, got {v!r}")
        if not (self.pos_gate_sigma > 0):  # also refuses NaN; inf is allowed (no gate)
            raise SimConfigError(f"closed loop pos_gate_sigma must be > 0, got {self.pos_gate_sigma!r}")
        if self.bias_azimuth_deg is not None and not math.isfinite(self.bias_azimuth_deg):
            raise SimConfigError(f"closed loop bias_azimuth_deg must be finite, got {self.bias_azimuth_deg!r}")


class ClosedLoop:
    """Run alongside a replay: :meth:`advance` to each frame's time (returns the navsvc-corrected estimate for
    GLOBAL_POSITION_INT), :meth:`correct` with each accepted fix, :meth:`record` once per frame, :meth:`summary`
    for the report."""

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
        self.bias_est = np.zeros(2)  # the filter's estimate of the velocity error (bias + walk), east / north m/s
        # covariance of [position, velocity error], the same for each axis
        self.P = np.diag([config.init_sigma_m ** 2 / 2.0, config.bias_mps ** 2 / 2.0])
        self.fixes_used = 0
        self.fixes_gated = 0
        self.ekf = CopterEkfFailsafe(self._t)  # ArduCopter's EKF failsafe over this filter (sim.ekf_failsafe)
        self._sigma_max = self.position_sigma_m
        self._frame_fix: str | None = None
        self._max = {"navsvc": (0.0, self._t), "dead_reckoning": (0.0, self._t)}
        self.samples: list[dict] = []

    @property
    def position_sigma_m(self) -> float:
        """The emulated EKF's reported horizontal accuracy: DRMS 1-sigma of the navsvc estimate, m."""
        return math.sqrt(2.0 * max(float(self.P[0, 0]), 0.0))

    @property
    def var_m2(self) -> float:
        """The navsvc estimate's position variance per axis, m^2."""
        return float(self.P[0, 0])

    @property
    def velocity_error_mps(self) -> np.ndarray:
        """The drift realisation's current velocity error (bias + walk), east / north m/s: what the filter estimates."""
        return self._bias + self._walk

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
            d = float(np.hypot(*(est - truth)))
            if d > self._max[name][0]:
                self._max[name] = (d, t_s)

    def advance(self, item: SequenceItem) -> tuple[float, float]:
        """Integrate both estimates (and propagate the filter's covariance) to the item's time; the navsvc estimate
        as WGS84 (lat, lon)."""
        q2 = self.config.random_walk_mps_per_sqrt_s ** 2
        t_end = item.t_us / 1e6
        while self._t < t_end - 1e-9:
            dt = min(self.config.step_s, t_end - self._t)
            _, vel = self._truth_at(self._t)
            measured = vel + self._bias + self._walk
            self.nav = self.nav + (measured - self.bias_est) * dt
            self.dr = self.dr + measured * dt
            self._walk = self._walk + self.config.random_walk_mps_per_sqrt_s * math.sqrt(dt) \
                * self._rng.standard_normal(2)
            f = np.array([[1.0, -dt], [0.0, 1.0]])
            q = q2 * np.array([[dt ** 3 / 3.0, -dt ** 2 / 2.0], [-dt ** 2 / 2.0, dt]])
            self.P = f @ self.P @ f.T + q
            self._t += dt
            self._note(self._t)
            self.ekf.advance(self._t)
        self._sigma_max = max(self._sigma_max, self.position_sigma_m)
        return self.latlon()

    def latlon(self) -> tuple[float, float]:
        lat, lon = self.frame.to_latlon(float(self.nav[0]), float(self.nav[1]))
        return float(lat), float(lon)

    def correct(self, lat_deg: float, lon_deg: float, sigma_m: float | None) -> bool:
        """Fuse an accepted fix (WGS84, reported 1-sigma DRMS) into the navsvc estimate unless it fails the position
        innovation gate; True when it was fused."""
        if sigma_m is None or not (math.isfinite(sigma_m) and sigma_m > 0):
            log.debug("closed loop: fix without a usable sigma (%r) not fused", sigma_m)
            return False
        east, north = self.frame.to_enu(lat_deg, lon_deg)
        innov = np.array([float(east), float(north)]) - self.nav
        r = sigma_m ** 2 / 2.0
        s = self.P[0, 0] + r  # innovation variance per axis
        ratio = float(innov @ innov) / (self.config.pos_gate_sigma ** 2 * 2.0 * s)
        self.ekf.tested(ratio)
        if ratio >= 1.0:
            self.fixes_gated += 1
            self._frame_fix = "gated"
            log.debug("closed loop: fix gated at t=%.1f s, innovation %.1f m, test ratio %.2f", self._t,
                      float(np.hypot(*innov)), ratio)
            return False
        gain = self.P[:, 0] / s  # Kalman gain [position, velocity error] for each axis
        self.nav = self.nav + gain[0] * innov
        self.bias_est = self.bias_est + gain[1] * innov  # P's position / velocity-error term is negative: F's -dt
        self.P = self.P - np.outer(gain, self.P[0, :])
        self.P = (self.P + self.P.T) / 2.0
        self.fixes_used += 1
        self.ekf.fused(self._t)
        self._frame_fix = "used"
        self._note(self._t)
        return True

    def record(self) -> None:
        """Keep the current drifts (after the frame's correction, if any) as one per-frame sample."""
        truth, _ = self._truth_at(self._t)
        self.samples.append({"t_s": self._t, "navsvc_m": float(np.hypot(*(self.nav - truth))),
                             "dead_reckoning_m": float(np.hypot(*(self.dr - truth))), "fix": self._frame_fix,
                             "position_sigma_m": self.position_sigma_m, "ekf_failsafe": self.ekf.failsafe})
        self._frame_fix = None

    def summary(self) -> dict:
        """The report's ``closed_loop`` block."""
        c = self.config
        truth, _ = self._truth_at(self._t)
        out: dict = {"corridor_m": c.corridor_m, "drift": {**asdict(c), "bias_azimuth_deg": self.bias_azimuth_deg},
                     "fixes_used": self.fixes_used, "fixes_gated": self.fixes_gated,
                     "filter": {"velocity_error_estimate_mps": [float(v) for v in self.bias_est],
                                "velocity_error_true_mps": [float(v) for v in self.velocity_error_mps],
                                "position_sigma_m": math.sqrt(2.0 * max(self.P[0, 0], 0.0)),
                                "velocity_error_sigma_mps": math.sqrt(max(self.P[1, 1], 0.0))},
                     "position_sigma_max_m": self._sigma_max,
                     "ekf_failsafe": {"first_t_s": self.ekf.first_failsafe_t_s,
                                      "frames": sum(1 for x in self.samples if x["ekf_failsafe"])}}
        for name, est in (("navsvc", self.nav), ("dead_reckoning", self.dr)):
            final = float(np.hypot(*(est - truth)))
            peak, t_peak = self._max[name]
            if final > peak:
                peak, t_peak = final, self._t
            out[name] = {"max_drift_m": peak, "max_drift_t_s": round(t_peak, 3), "final_drift_m": final,
                         "within_corridor": peak <= c.corridor_m}
        out["per_frame"] = self.samples
        return out
