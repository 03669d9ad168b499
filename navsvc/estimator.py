"""The estimator: one frame + telemetry in, one position estimate (or none) out.

Flow per frame: camera model + attitude -> north-up view (``None`` when tilted beyond ``max_tilt_deg``) ->
prior = constant-velocity Kalman filter (:mod:`navsvc.filter`) predicted to the frame time -> search window(s)
(:mod:`navsvc.tracking`: one window of side ``2 n_sigma_window sigma + footprint`` around the prior, clamped to
``[search_side_m, max_search_side_m]``, the localizer's ``window_side_range_m`` and the map's valid extent; a coarse
grid of windows when LOST; each placed on the map and searched even when partly off it, :mod:`navsvc.search`)
-> localizer -> window pixel -> local ENU -> filter update, gated on the innovation's Mahalanobis distance ->
track-integrity update (:mod:`navsvc.integrity`: the probability that the track follows false matches, from the
frame's outcome and the gate's share of the window) -> :class:`Estimate` from the filter's posterior.

Frames and units: positions WGS84 degrees outside, metres in the mosaic's local ENU frame inside
(``mosaic.frame.to_enu``); velocities ENU m/s; covariances m^2 (position) and m^2/s^2 (velocity); time the
autopilot's clock in microseconds. ``sigma_m`` everywhere is the horizontal radial RMS error (DRMS,
``sqrt(var_e + var_n)``); a fix of ``sigma_m`` s enters the filter with ``R = s^2 / 2 I``.

Calibration (both factors per localizer, fitted on the embedded Seneca replay): the localizer's ``sigma_m`` times
``sigma_scale`` (floored at ``min_sigma_m``) is the filter's measurement noise, the scatter of correct matches, which
also sizes the innovation gate; the reported covariance is the filter's posterior times ``report_scale^2``, so that
the reported 1-sigma matches the measured RMS error including the wrong matches that pass the gate (a Gaussian
filter does not model them; inflating ``R`` instead would widen the gate and let more of them in).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from maps import MapError, Mosaic

from .camera import CameraModel
from .config import EstimatorConfig
from .errors import ConfigError
from .filter import ConstantVelocityFilter, FilterState, unknown_vel_var
from .evidence import EvidenceFeed
from .localizers import Fix, Localizer
from .preprocess import UavView, prepare_view
from .search import centre_on_map, fit_to_view, map_extent, placement_area_m2, refusal, side_bounds
from .telemetry import Telemetry
from .tracking import SearchWindow, TrackMonitor, TrackState, coarse_grid, single_window

log = logging.getLogger(__name__)

#: search windows whose centres are closer than this share of their side (and than a quarter of the grid spacing,
#: side - footprint) are one
DUPLICATE_WINDOW_FRAC = 0.05


@dataclass(frozen=True)
class Estimate:
    """A position estimate at autopilot time ``t_us``: WGS84 degrees, horizontal 1-sigma (DRMS) ``sigma_m``,
    ENU velocity in m/s (``None`` until two fixes since the last reset), the localizer's confidence, and the
    telemetry altitudes (m).

    Added for the local-position outputs (all defaulted, so older callers still build it): ``cov_enu_m2`` the 2 x 2
    position covariance as ``(var_e, cov_en, var_n)`` m^2 (default: isotropic from ``sigma_m``); ``vel_cov`` the
    velocity covariance ``(var_ve, cov_ven, var_vn)`` m^2/s^2 or ``None``; ``state`` the track state
    (``INIT``/``TRACKING``/``DEGRADED``/``LOST``); ``reset_counter`` incremented on every jump/re-acquisition;
    ``east_m``/``north_m`` the position in the mosaic's local ENU frame; ``propagated`` True for a filter prediction
    between image fixes; ``integrity_risk`` the probability that the track follows false matches
    (:mod:`navsvc.integrity`)."""

    t_us: int
    lat_deg: float
    lon_deg: float
    sigma_m: float
    confidence: float
    vel_east_mps: float | None
    vel_north_mps: float | None
    alt_msl_m: float | None
    alt_agl_m: float
    cov_enu_m2: tuple[float, float, float] | None = None
    vel_cov: tuple[float, float, float] | None = None
    state: str = "TRACKING"
    reset_counter: int = 0
    east_m: float | None = None
    north_m: float | None = None
    propagated: bool = False
    integrity_risk: float = 0.0

    def __post_init__(self) -> None:
        if self.cov_enu_m2 is None:
            v = float(self.sigma_m) ** 2 / 2.0
            object.__setattr__(self, "cov_enu_m2", (v, 0.0, v))


def _cov3(m: np.ndarray) -> tuple[float, float, float]:
    return float(m[0, 0]), float(0.5 * (m[0, 1] + m[1, 0])), float(m[1, 1])


class Estimator:
    """Tracks the vehicle over a mosaic with a localizer. Not thread-safe: one caller (the daemon's frame loop);
    :meth:`predict_estimate` only reads the filter and may be called from another thread."""

    def __init__(self, mosaic: Mosaic, localizer: Localizer, config: EstimatorConfig,
                 camera: CameraModel | None = None):
        if config.search_side_m <= 0 or config.max_search_side_m < config.search_side_m:
            raise ConfigError(f"search window sides must satisfy 0 < search_side_m <= max_search_side_m, got "
                              f"{config.search_side_m} and {config.max_search_side_m}")
        self.mosaic = mosaic
        self.localizer = localizer
        self.config = config
        self.camera = camera or CameraModel(hfov_deg=config.hfov_deg)
        self.filter = ConstantVelocityFilter(config.accel_psd, config.gate_d2, config.max_speed_mps, config.vel_tau_s)
        self.track = TrackMonitor(config.degrade_after, config.lost_after, config.lost_sigma_m, config.init_fixes)
        self.sigma_scale = float(config.sigma_scale.get(localizer.name, 1.0))
        self.report_scale = float(config.report_scale.get(localizer.name, 1.0))
        self.last_outcome = ""  # accepted / jump / gated / no_fix / map_edge / tilt
        self.last_confidence = 0.0
        self.last_fix_enu: tuple[float, float, float] | None = None  # the best fix of the last frame (diagnostics)
        self.last_d2: float | None = None  # its innovation against the prior, squared Mahalanobis (diagnostics)
        self.last_windows = 0  # windows searched for the last frame (diagnostics)
        self._candidate: tuple[int, float, float, float] | None = None  # a jump waiting for confirmation
        self._false_cov = np.zeros((2, 2))  # the reported covariance's false-match term (m^2), see _false_match_cov
        self._last_R = np.eye(2) * config.min_sigma_m ** 2 / 2.0  # the last accepted fix's R, sizes a miss's gate
        #: the box around the map's valid pixels (local ENU) and the window side bounds it caps
        self.map_extent = map_extent(mosaic)
        self.bounds = side_bounds(config.search_side_m, config.max_search_side_m,
                                  getattr(localizer, "window_side_range_m", None), self.map_extent)
        self.side_lo_m, self.side_hi_m = self.bounds.lo_m, self.bounds.hi_m
        #: the integrity monitors (navsvc/evidence.py): ``integrity`` the track's beliefs, ``anchor`` the offset test
        self.evidence = EvidenceFeed(config, localizer.name, self.map_extent)
        self.integrity, self.anchor = self.evidence.integrity, self.evidence.anchor

    # -- state ------------------------------------------------------------------------------------------------------
    @property
    def initialised(self) -> bool:
        return self.filter.initialised

    @property
    def state(self) -> TrackState:
        return self.track.state

    @property
    def misses(self) -> int:
        return self.track.misses

    def reset(self, lat_deg: float, lon_deg: float, t_us: int, sigma_m: float | None = None) -> None:
        """Start (or restart) tracking from a known WGS84 position (the last good GNSS fix or a configured one) of
        1-sigma ``sigma_m`` (default ``init_sigma_m``); the state goes to INIT."""
        east, north = self.mosaic.frame.to_enu(lat_deg, lon_deg)
        s = self.config.init_sigma_m if sigma_m is None else float(sigma_m)
        self.filter.reset(t_us, float(east), float(north), np.eye(2) * s * s / 2.0,
                          vel_var=self.config.init_vel_sigma_mps ** 2)
        self.track.restart()
        self._false_cov = np.zeros((2, 2))
        self.evidence.reset(t_us, float(east), float(north), np.eye(2) * s * s / 2.0,
                            self.config.init_vel_sigma_mps ** 2)
        self._last_R = np.eye(2) * self.config.min_sigma_m ** 2 / 2.0
        log.info("estimator initialised at lat=%.7f lon=%.7f (1-sigma %.0f m)", lat_deg, lon_deg, s)

    def shift_clock(self, delta_us: int) -> None:
        """Move every held time onto an autopilot clock ``delta_us`` ahead (after an autopilot reboot)."""
        self.filter.shift_clock(delta_us)
        if self._candidate is not None:
            t, e, n, s = self._candidate
            self._candidate = (t + int(delta_us), e, n, s)

    def prior_enu(self, t_us: int) -> tuple[float, float]:
        """Predicted local (east_m, north_m) at autopilot time ``t_us``."""
        p = self.filter.predict(t_us)
        return p.east_m, p.north_m

    # -- one frame --------------------------------------------------------------------------------------------------
    def process(self, image: np.ndarray, t_us: int, telemetry: Telemetry) -> Estimate | None:
        """Localize one frame (RGB image, autopilot-clock time) with the telemetry nearest to it."""
        if not self.filter.initialised:
            raise ConfigError("estimator has no initial position")
        cfg = self.config
        self.last_outcome = ""
        self.last_fix_enu = self.last_d2 = None
        view = prepare_view(image, self.camera, telemetry.yaw_deg, telemetry.roll_deg, telemetry.pitch_deg,
                            telemetry.alt_agl_m, cfg.max_tilt_deg, out_px=cfg.view_px)
        if view is None:
            log.info("frame at t=%d us: camera tilted (roll %.1f, pitch %.1f deg) beyond %.1f deg, skipped", t_us,
                     telemetry.roll_deg, telemetry.pitch_deg, cfg.max_tilt_deg)
            self.last_outcome = "tilt"
            return None
        prior = self.filter.predict(t_us)
        before = self.track.state
        state = self.track.on_prior(prior.sigma_max_m)
        if state is TrackState.LOST and before is not TrackState.LOST:
            self._stop_extrapolating(t_us)
            prior = self.filter.predict(t_us)
        footprint = view.footprint_m
        if state is TrackState.LOST:
            radius = min(cfg.lost_max_radius_m, max(cfg.lost_min_radius_m, cfg.n_sigma_window * prior.sigma_max_m))
            windows = coarse_grid(prior.east_m, prior.north_m, radius,
                                  fit_to_view(self.side_hi_m, footprint, self.bounds), footprint,
                                  cfg.max_search_windows)
        else:
            w = single_window(prior.east_m, prior.north_m, prior.sigma_max_m, cfg.n_sigma_window, footprint,
                              self.side_lo_m, self.side_hi_m)
            windows = [SearchWindow(w.east_m, w.north_m, fit_to_view(w.side_m, footprint, self.bounds))]
        best: tuple[Fix, float, float] | None = None
        searched: list[tuple[float, float]] = []
        placements_m2: list[float] = []  # per searched window: where a view can be placed on valid map
        for w in windows:
            centre = centre_on_map(w.east_m, w.north_m, w.side_m, self.map_extent)
            # near the map's edges grid windows collapse onto (nearly) the same one: on a map about as wide as the
            # window, clamping from either side leaves centres a metre or two apart (the map's ENU bounding box is
            # a little wider than its grid), which search the same placements; grid windows proper are
            # side - footprint apart
            same_m = min(DUPLICATE_WINDOW_FRAC * w.side_m, 0.25 * max(1.0, w.side_m - footprint))
            if any(math.hypot(centre[0] - e, centre[1] - n) < same_m for e, n in searched):
                continue
            searched.append(centre)
            found, area = self._localize(view, SearchWindow(*centre, w.side_m), t_us)
            placements_m2.append(area)
            if found is not None and (best is None or found[0].confidence > best[0].confidence):
                best = found
        self.last_windows = len(searched)
        gated_search = state is not TrackState.LOST
        area0 = placements_m2[0] if placements_m2 else 0.0
        if best is None:
            if gated_search:
                self.evidence.miss(prior, self._last_R, area0, footprint, t_us)
            return self._miss(t_us, "map_edge" if self.last_outcome == "map_edge" else "no_fix")
        fix, fe, fn = best
        self.last_fix_enu = (fe, fn, fix.confidence)
        sigma = max(cfg.min_sigma_m, fix.sigma_m * self.sigma_scale)
        R = np.eye(2) * sigma * sigma / 2.0
        jump = False
        accepted = False
        if state is not TrackState.LOST and fix.confidence >= cfg.accept_confidence:
            d2 = self.filter.mahalanobis2(t_us, (fe, fn), R)
            w = self.evidence.false_prob(prior, (fe, fn), R, fix.confidence, area0)
            if d2 > cfg.gate_d2:
                log.info("frame at t=%d us: fix %.0f m from the prior, Mahalanobis^2 %.1f > %.1f (confidence %.2f)",
                         t_us, math.hypot(fe - prior.east_m, fn - prior.north_m), d2, cfg.gate_d2, fix.confidence)
            elif w > cfg.fuse_max_false_prob:
                log.info("frame at t=%d us: fix %.0f m from the prior not fused: false-match chance %.2f > %.2f "
                         "(confidence %.2f)", t_us, math.hypot(fe - prior.east_m, fn - prior.north_m), w,
                         cfg.fuse_max_false_prob, fix.confidence)
            else:
                accepted = self.filter.update(t_us, (fe, fn), R).accepted
        if not accepted and self.track.jumps_allowed and self._jump_worthy(prior, fe, fn, R, fix.confidence,
                                                                            placements_m2, footprint) \
                and self._confirmed(t_us, fe, fn, sigma):
            log.info("frame at t=%d us: re-acquired %.0f m from the prior at confidence %.2f (%s)", t_us,
                     math.hypot(fe - prior.east_m, fn - prior.north_m), fix.confidence, state)
            self.filter.reset(t_us, fe, fn, R, vel_var=self._unknown_vel_var())
            accepted = jump = True
        outcome = "jump" if jump else "accepted" if accepted else "gated"
        self.last_d2 = self.evidence.fix(t_us, prior, (fe, fn), R, fix.confidence, placements_m2, not gated_search,
                                         outcome, searched, windows[0].side_m, footprint).d2
        if not accepted:
            return self._miss(t_us, "gated")
        self._last_R = R
        self.track.on_fix(jump)
        self._candidate = None
        self.last_outcome = "jump" if jump else "accepted"
        self.last_confidence = fix.confidence
        self._false_cov = np.zeros((2, 2)) if jump else self.evidence.false_match_cov(prior, R)
        return self._estimate(self.filter.state, fix.confidence, telemetry, propagated=False)

    def _jump_worthy(self, prior: FilterState, fe: float, fn: float, R: np.ndarray, confidence: float,
                     placements_m2: list[float], footprint_m: float) -> bool:
        """A re-acquisition needs ``reacquire_confidence``, or at least ``accept_confidence`` and a chance of being a
        false match (as the best of this search, its position against the prior) of at most
        ``reacquire_max_false_prob`` (0: never)."""
        cfg = self.config
        if confidence >= cfg.reacquire_confidence:
            return True
        if cfg.reacquire_max_false_prob <= 0 or confidence < cfg.accept_confidence or not placements_m2:
            return False
        w = self.evidence.false_prob(prior, (fe, fn), R, confidence, float(sum(placements_m2)), len(placements_m2),
                                     footprint_m)
        return w <= cfg.reacquire_max_false_prob

    def _confirmed(self, t_us: int, fe: float, fn: float, sigma_m: float) -> bool:
        """A jump needs two consecutive confident fixes that agree (the second within ``confirm_speed_mps`` x dt
        + 3 sigma of the first); with ``confirm_speed_mps`` 0 one fix suffices. Keeps the candidate otherwise."""
        speed = self.config.confirm_speed_mps
        if speed <= 0:
            return True
        cand, self._candidate = self._candidate, (t_us, fe, fn, sigma_m)
        if cand is None:
            return False
        dt = max(0.0, (t_us - cand[0]) / 1e6)
        ok = math.hypot(fe - cand[1], fn - cand[2]) <= speed * dt + 3.0 * math.hypot(sigma_m, cand[3])
        if ok:
            self._candidate = None
        return ok

    def _localize(self, view: UavView, w: SearchWindow,
                  t_us: int) -> tuple[tuple[Fix, float, float] | None, float]:
        """Localize in one window (already placed on the map, :func:`navsvc.search.centre_on_map`): the fix in
        local ENU metres, or ``None``, and the window's view placements on valid map (m^2, 0 and ``last_outcome``
        "map_edge" when the window is not searched)."""
        lat, lon = self.mosaic.frame.to_latlon(w.east_m, w.north_m)
        try:
            window = self.mosaic.crop(float(lat), float(lon), w.side_m, self.localizer.window_px(w.side_m))
        except MapError as exc:
            log.warning("frame at t=%d us: no map window: %s", t_us, exc)
            self.last_outcome = "map_edge"
            return None, 0.0
        why = refusal(window.valid_fraction, w.east_m, w.north_m, w.side_m, view.footprint_m, self.map_extent,
                      self.config.min_valid_fraction)
        if why is not None:
            log.info("frame at t=%d us: window not searched: %s", t_us, why)
            self.last_outcome = "map_edge"
            return None, 0.0
        area = placement_area_m2(window, view.footprint_m)
        fix = self.localizer.localize(view, window)
        if fix is None:
            return None, area
        fix_lat, fix_lon = window.pixel_to_latlon(fix.row, fix.col)
        fe, fn = self.mosaic.frame.to_enu(fix_lat, fix_lon)
        return (fix, float(fe), float(fn)), area

    def _stop_extrapolating(self, t_us: int) -> None:
        """On losing the track, stop the constant-velocity extrapolation: keep the predicted position and its
        covariance, and restart the velocity at 0 with :meth:`_unknown_vel_var` (a lost vehicle's velocity is not
        known, and flying the last velocity on carries the search off the map)."""
        p = self.filter.predict(t_us)
        self.filter.reset(p.t_us, p.east_m, p.north_m, p.pos_cov, vel_var=self._unknown_vel_var())

    def _unknown_vel_var(self) -> float:
        """The velocity variance (m^2/s^2 per axis) of a track restarted without one (a jump, a lost track): the
        motion model's stationary ``accel_psd x vel_tau_s / 2``, at least ``init_vel_sigma_mps^2``."""
        c = self.config
        return unknown_vel_var(c.accel_psd, c.vel_tau_s, c.init_vel_sigma_mps ** 2)

    def _miss(self, t_us: int, outcome: str) -> None:
        before = self.track.state
        after = self.track.on_miss()
        self.last_outcome = outcome
        if after is TrackState.LOST and before is not TrackState.LOST:
            self._stop_extrapolating(t_us)
        if after is not before:
            log.warning("frame at t=%d us: track %s -> %s after %d frame(s) without a fix", t_us, before, after,
                        self.track.misses)
        return None

    # -- estimates --------------------------------------------------------------------------------------------------
    def _estimate(self, st: FilterState, confidence: float, telemetry: Telemetry | None,
                  propagated: bool) -> Estimate:
        lat, lon = self.mosaic.frame.to_latlon(st.east_m, st.north_m)
        has_vel = self.track.fixes_since_reset >= 2
        k2 = self.report_scale ** 2
        pos_cov = st.pos_cov * k2 + self._false_cov
        return Estimate(
            t_us=int(st.t_us), lat_deg=float(lat), lon_deg=float(lon),
            sigma_m=max(self.config.min_sigma_m, math.sqrt(max(0.0, float(np.trace(pos_cov))))),
            confidence=float(confidence),
            vel_east_mps=float(st.x[2]) if has_vel else None, vel_north_mps=float(st.x[3]) if has_vel else None,
            alt_msl_m=None if telemetry is None else telemetry.alt_msl_m,
            alt_agl_m=float("nan") if telemetry is None else telemetry.alt_agl_m,
            cov_enu_m2=_cov3(pos_cov), vel_cov=_cov3(st.vel_cov * k2) if has_vel else None,
            state=str(self.track.state), reset_counter=int(self.track.reset_counter),
            east_m=st.east_m, north_m=st.north_m, propagated=propagated,
            integrity_risk=float(self.integrity.risk))

    def predict_estimate(self, t_us: int, telemetry: Telemetry | None = None) -> Estimate | None:
        """The filter's prediction at ``t_us`` (growing covariance) for outputs sent between image fixes;
        ``None`` before the first accepted fix, while the track is LOST, or once the prediction is as uncertain as
        a lost track's (1-sigma beyond ``lost_sigma_m``: no frame has come to say so, e.g. a stalled camera)."""
        if not self.filter.initialised or self.track.fixes_since_reset < 1 or self.track.state is TrackState.LOST:
            return None
        prior = self.filter.predict(t_us)
        if prior.sigma_max_m > self.config.lost_sigma_m:
            return None
        return self._estimate(prior, self.last_confidence, telemetry, propagated=True)
