"""The navigation daemon: camera frames + autopilot telemetry in, the selected MAVLink outputs out.

It owns no transport or camera of its own: it is handed a :class:`FrameSource` and a started
:class:`MavlinkConnection`, so the same code runs against a real camera and autopilot, a replay, or a test.
One bad frame or packet never stops it: failures are logged and counted in :class:`DaemonStats`.

Latest-frame policy: a frame older than ``[camera] max_frame_age_s`` when the loop reaches it (local/UTC clock:
against this computer's clock; autopilot clock: against the newest telemetry) is dropped and counted as ``stale``;
frames are never queued (sources hand over their newest frame, see :class:`navsvc.camera.LatestFrameReader`).
Between image fixes a propagation thread sends filter predictions at ``[outputs] propagate_hz`` for the
local-position outputs (ODOMETRY / VISION_POSITION_ESTIMATE), with the covariance growing over time.

Time order: those predictions are stamped with the time they are sent, and an image fix is ready only after its
frame has been localized, so a fix stamped with its capture time would follow predictions with later stamps and
the autopilot would see time go backwards. For the local-position outputs an image fix is therefore sent as the
filter state after the fix propagated to the current autopilot time (never earlier than the capture time); its
``time_usec`` is the time of sending, and :class:`~navsvc.publish.Publisher` keeps the stream strictly increasing
(a prediction that lost the race to a fix is dropped, ``late_predictions``). GPS_INPUT, HIL_GPS, NAMED_VALUE_FLOAT
and the track log keep the image fix at its capture time (a GNSS receiver reports the time of its measurement).

Hostile or broken input is dropped and counted, never trusted: a frame that is not an 8-bit image
(``bad_frames``; grey frames are expanded to RGB), telemetry with a non-finite attitude or a height above ground
that is not positive (``bad_telemetry``), and, once the autopilot's HEARTBEAT has been heard, telemetry from any
other system id (``foreign_telemetry``). When the autopilot's clock starts again (a reboot,
:class:`~navsvc.telemetry.TelemetryBuffer`) the estimator's time is moved onto the new clock
(``clock_resets``), so the track and the output time stamps carry on.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from dataclasses import dataclass

from maps import MapError, Mosaic

from .camera import CameraModel, Frame, FrameSource, as_rgb8
from .companion import CompanionServices
from .config import NavConfig
from .errors import FrameError, NavsvcError
from .estimator import Estimate, Estimator
from .link import MavlinkConnection, wait_for
from .localizers import Localizer
from .preprocess import ground_width_m
from .publish import LOCAL_OUTPUTS, OutputContext, Publisher
from .search import footprint_problem, start_position_problem
from .telemetry import GnssFix, Telemetry, TelemetryBuffer, local_monotonic_us
from .tracking import TrackState
from .tracklog import TrackLog

log = logging.getLogger(__name__)

_DOWNWARD = 25  # MAV_SENSOR_ROTATION_PITCH_270: a rangefinder looking down
#: messages whose content the daemon uses: only taken from the autopilot's system once it has been heard
_TELEMETRY = frozenset({"ATTITUDE", "GLOBAL_POSITION_INT", "DISTANCE_SENSOR", "GPS_RAW_INT", "SYSTEM_TIME",
                        "GPS_GLOBAL_ORIGIN"})


@dataclass
class DaemonStats:
    """Counters since start. ``fixes_sent``: image-fix estimates published; ``stale``: frames dropped as too old;
    ``tilted``: frames skipped for roll/pitch beyond the limit; ``gated``: fixes rejected by the gate;
    ``jumps``: re-acquisitions; ``propagated``: filter predictions published between fixes; ``bad_frames``: frames
    refused as unusable images (also counted in ``errors``); ``bad_telemetry``: frames skipped because the attitude
    was not finite or the height above ground not positive; ``foreign_telemetry``: telemetry messages ignored
    because another system than the autopilot sent them; ``clock_resets``: autopilot clock restarts followed;
    ``late_predictions``: predictions not sent because an image fix with a later stamp had already gone out;
    ``switched_off``: estimates not published because the ``NAV_OUT_ENABLE`` parameter was 0;
    ``withheld_integrity``: published estimates whose integrity risk was above ``[gps_input] max_integrity_risk``
    (sent as "no fix", counted in ``fixes_sent`` too)."""

    frames: int = 0
    fixes_sent: int = 0
    withheld_integrity: int = 0
    no_fix: int = 0
    no_telemetry: int = 0
    not_initialised: int = 0
    errors: int = 0
    stale: int = 0
    tilted: int = 0
    gated: int = 0
    jumps: int = 0
    propagated: int = 0
    bad_frames: int = 0
    bad_telemetry: int = 0
    foreign_telemetry: int = 0
    clock_resets: int = 0
    late_predictions: int = 0
    switched_off: int = 0


class NavDaemon:
    """One frame at a time through the estimator; ``tracklog`` (optional) records every image-fix estimate."""

    def __init__(self, config: NavConfig, mosaic: Mosaic, localizer: Localizer, connection: MavlinkConnection,
                 source: FrameSource, tracklog: TrackLog | None = None):
        self.config = config
        self.connection = connection
        self.source = source
        self.tracklog = tracklog
        self.telemetry = TelemetryBuffer()
        camera = CameraModel.from_config(dataclasses.replace(config.camera, hfov_deg=config.estimator.hfov_deg))
        self.estimator = Estimator(mosaic, localizer, config.estimator, camera=camera)
        self.publisher = Publisher(config, connection, OutputContext(
            target_system=lambda: connection.system_id, unix_time_us=self.unix_time_us,
            local_time_us=self.autopilot_to_local_us, telemetry=self.telemetry.latest))
        self.stats = DaemonStats()
        #: time.monotonic() when the frame loop started on the current frame; None while it waits for one
        self.busy_since_s: float | None = None
        self.companion = CompanionServices(self, config.link.statustext_interval_s, config.link.statustext_repeat_s)
        self.last_estimate: Estimate | None = None
        self._unix_offset_us: int | None = None  # SYSTEM_TIME unix time - local monotonic
        self._stop = threading.Event()
        self._last_state = self.estimator.state
        self._clock_shift_us = 0  # the telemetry's clock_shift_us the estimator has followed
        e = config.estimator
        self._init_latlon: tuple[float, float] | None = \
            (float(e.init_lat_deg), float(e.init_lon_deg)) if e.init_lat_deg is not None else None
        bounds = self.estimator.bounds
        (log.warning if bounds.map_capped else log.info)("%s: %s", mosaic.label, bounds.describe())
        if self._init_latlon is not None:
            self._check_start(*self._init_latlon, "configured")
        self._footprint_checked = False
        connection.add_listener(self.on_message)

    # -- telemetry in ----------------------------------------------------------------------------------------------
    def on_message(self, msg) -> None:
        kind = msg.get_type()
        autopilot = self.connection.autopilot_sysid
        if kind in _TELEMETRY and autopilot is not None and msg.get_srcSystem() != autopilot:
            self.stats.foreign_telemetry += 1
            log.debug("%s from system %d ignored (the autopilot is system %d)", kind, msg.get_srcSystem(), autopilot)
            return
        if kind == "ATTITUDE":
            self.telemetry.update_attitude(msg.time_boot_ms * 1000, math.degrees(msg.yaw), math.degrees(msg.roll),
                                           math.degrees(msg.pitch))
        elif kind == "GLOBAL_POSITION_INT":
            self.telemetry.update_height(msg.time_boot_ms * 1000, msg.relative_alt / 1000.0, msg.alt / 1000.0)
            self._check_footprint(msg.relative_alt / 1000.0)
        elif kind == "DISTANCE_SENSOR":
            lo, hi, d = msg.min_distance, msg.max_distance, msg.current_distance  # centimetres
            if msg.orientation == _DOWNWARD and lo < d < hi:
                self.telemetry.update_rangefinder(msg.time_boot_ms * 1000, d / 100.0)
                self._check_footprint(d / 100.0)
        elif kind == "GPS_RAW_INT":
            if msg.fix_type >= 3 and not self.estimator.initialised:
                self.telemetry.update_gnss(GnssFix(int(msg.time_usec), msg.lat / 1e7, msg.lon / 1e7, msg.fix_type))
        elif kind == "SYSTEM_TIME" and msg.time_unix_usec > 0:
            self._unix_offset_us = int(msg.time_unix_usec) - local_monotonic_us()
        elif kind == "GPS_GLOBAL_ORIGIN":
            self.publisher.set_origin(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)

    def autopilot_to_local_us(self, t_us: int) -> int:
        """Autopilot time -> this computer's monotonic clock (what PX4 maps through TIMESYNC); unchanged before
        any telemetry."""
        zero = self.telemetry.local_to_autopilot_us(0)
        return int(t_us) if zero is None else int(t_us) - zero

    def unix_time_us(self) -> int:
        """UTC now: from the autopilot's SYSTEM_TIME when heard, else this computer's clock."""
        if self._unix_offset_us is not None:
            return local_monotonic_us() + self._unix_offset_us
        return time.time_ns() // 1000

    def set_initial_position(self, lat_deg: float, lon_deg: float) -> None:
        """Initialise from this WGS84 position (instead of the autopilot's GNSS) at the next frame's time."""
        self._init_latlon = (float(lat_deg), float(lon_deg))
        self._check_start(*self._init_latlon, "given")

    # -- start-up checks against the map ---------------------------------------------------------------------------
    def _check_start(self, lat_deg: float, lon_deg: float, source: str) -> None:
        """Warn when the start position (WGS84 degrees; ``source``: where it came from) is off the map."""
        problem = start_position_problem(self.estimator.mosaic, self.estimator.map_extent, lat_deg, lon_deg)
        if problem is not None:
            log.warning("%s %s: the search starts off the map", source, problem)

    def _check_footprint(self, alt_agl_m: float) -> None:
        """Once, at the first usable height above ground (m): warn when the map is smaller than the camera's
        ground footprint (``[camera] hfov_deg`` at that height)."""
        if self._footprint_checked or not (math.isfinite(alt_agl_m) and alt_agl_m > 0):
            return
        self._footprint_checked = True
        problem = footprint_problem(self.estimator.map_extent,
                                    ground_width_m(alt_agl_m, self.estimator.camera.hfov_deg))
        if problem is not None:
            log.warning("at %.0f m above ground %s", alt_agl_m, problem)

    # -- frames ----------------------------------------------------------------------------------------------------
    def _frame_time_us(self, frame: Frame) -> int | None:
        """The frame's capture time on the autopilot clock, or ``None`` (no telemetry yet / stale, counted)."""
        max_age_us = self.config.camera.max_frame_age_s * 1e6
        if frame.clock == "autopilot":
            latest = self.telemetry.latest()
            if latest is not None and latest.t_us - frame.t_capture_us > max_age_us:
                return self._stale(frame, (latest.t_us - frame.t_capture_us) / 1e6)
            return frame.t_capture_us
        t_local = frame.t_capture_us
        if frame.clock == "unix":
            offset = self._unix_offset_us if self._unix_offset_us is not None else \
                time.time_ns() // 1000 - local_monotonic_us()
            t_local = frame.t_capture_us - offset
        age_us = local_monotonic_us() - t_local
        if age_us > max_age_us:
            return self._stale(frame, age_us / 1e6)
        t_us = self.telemetry.local_to_autopilot_us(t_local)
        if t_us is None:  # at start-up the camera may be ahead of the link: give telemetry a moment
            wait_for(lambda: self.telemetry.local_to_autopilot_us(0) is not None, self.config.estimator.telemetry_wait_s)
            t_us = self.telemetry.local_to_autopilot_us(t_local)
        if t_us is None:
            self.stats.no_telemetry += 1
            log.warning("frame %s: no telemetry received yet", frame.name)
        return t_us

    def _stale(self, frame: Frame, age_s: float) -> None:
        self.stats.stale += 1
        log.info("frame %s: %.2f s old, dropped (latest-frame policy)", frame.name, age_s)
        return None

    def _follow_clock_reset(self) -> None:
        """Move the estimator onto the autopilot's new clock after a reboot (frame thread only)."""
        shift = self.telemetry.clock_shift_us
        if shift == self._clock_shift_us:
            return
        delta, self._clock_shift_us = shift - self._clock_shift_us, shift
        self.stats.clock_resets += 1
        if self.estimator.initialised:
            self.estimator.shift_clock(delta)
        if self.last_estimate is not None:
            self.last_estimate = dataclasses.replace(self.last_estimate, t_us=self.last_estimate.t_us + delta)
        log.warning("autopilot clock restarted: estimator time moved by %.3f s onto the new clock", delta / 1e6)

    def process_frame(self, frame: Frame) -> Estimate | None:
        """Localize one frame and publish the estimate; returns the estimate published, if any."""
        self.stats.frames += 1
        cfg = self.config.estimator
        try:
            image = as_rgb8(frame.image)
        except FrameError as exc:
            self.stats.bad_frames += 1
            self.stats.errors += 1
            log.error("frame %s: %s", frame.name, exc)
            return None
        self._follow_clock_reset()
        t_us = self._frame_time_us(frame)
        if t_us is None:
            return None
        tel = self.telemetry.at(t_us, wait_s=cfg.telemetry_wait_s)
        if tel is None:
            self.stats.no_telemetry += 1
            log.warning("frame %s: no telemetry near t=%d us", frame.name, t_us)
            return None
        if not _usable(tel):
            self.stats.bad_telemetry += 1
            log.warning("frame %s: unusable telemetry at t=%d us (yaw %r, roll %r, pitch %r deg, height above "
                        "ground %r m), skipped", frame.name, t_us, tel.yaw_deg, tel.roll_deg, tel.pitch_deg,
                        tel.alt_agl_m)
            return None
        if not self.estimator.initialised and self._init_latlon is not None:
            self.estimator.reset(self._init_latlon[0], self._init_latlon[1], t_us)
        if not self.estimator.initialised:
            gnss = self.telemetry.wait_gnss(cfg.telemetry_wait_s)
            if gnss is None:
                self.stats.not_initialised += 1
                log.warning("frame %s: no initial position yet (waiting for a GNSS fix)", frame.name)
                return None
            self._check_start(gnss.lat_deg, gnss.lon_deg, "GNSS")
            self.estimator.reset(gnss.lat_deg, gnss.lon_deg, t_us)
        try:
            estimate = self.estimator.process(image, t_us, tel)
        finally:
            self._note_state()
        outcome = self.estimator.last_outcome
        if estimate is None:
            if outcome == "tilt":
                self.stats.tilted += 1
            else:
                self.stats.no_fix += 1
                self.stats.gated += outcome == "gated"
            return None
        self.stats.jumps += outcome == "jump"
        if not self.companion.outputs_enabled:
            self.stats.switched_off += 1
            return None
        self.publisher.publish(estimate, local_estimate=self._local_estimate(estimate))
        if self.tracklog is not None:
            self.tracklog.write(estimate)
        self.stats.fixes_sent += 1
        self.stats.withheld_integrity += estimate.integrity_risk > self.config.gps_input.max_integrity_risk
        self.last_estimate = estimate
        return estimate

    def _note_state(self) -> None:
        """STATUSTEXT / log on a track-state change (and at the map edge)."""
        new, old = self.estimator.state, self._last_state
        if self.estimator.last_outcome == "map_edge":
            self.companion.status("navsvc: map edge", warning=True)
        if new is old:
            return
        self._last_state = new
        self.companion.update_status()
        text = {TrackState.TRACKING: "navsvc: position acquired", TrackState.DEGRADED: "navsvc: position degraded",
                TrackState.LOST: "navsvc: position lost", TrackState.INIT: "navsvc: initialising"}[new]
        self.companion.status(text, warning=new in (TrackState.DEGRADED, TrackState.LOST))

    def _local_estimate(self, fix: Estimate) -> Estimate | None:
        """The filter state after ``fix`` at the current autopilot time (not before the capture time), for the
        local-position outputs; ``None`` (send the fix itself) when none are enabled or the filter has none."""
        if not any(n in LOCAL_OUTPUTS for n in self.publisher.enabled):
            return None
        now_us = self.telemetry.local_to_autopilot_us(local_monotonic_us())
        t_us = fix.t_us if now_us is None else max(fix.t_us, int(now_us))
        if t_us == fix.t_us:
            return None
        est = self.estimator.predict_estimate(t_us, self.telemetry.latest())
        if est is None:
            return None
        return dataclasses.replace(est, confidence=fix.confidence, state=fix.state, reset_counter=fix.reset_counter)

    # -- propagation between fixes ---------------------------------------------------------------------------------
    def _propagate_loop(self) -> None:
        period = 1.0 / self.config.outputs.propagate_hz
        while not self._stop.wait(period):
            t_us = self.telemetry.local_to_autopilot_us(local_monotonic_us())
            if t_us is None or self.telemetry.clock_shift_us != self._clock_shift_us:
                continue  # no clock yet, or the autopilot rebooted and the frame loop has not followed yet
            try:
                est = self.estimator.predict_estimate(t_us, self.telemetry.latest())
                if est is not None and self.companion.outputs_enabled:
                    if self.publisher.publish(est):
                        self.stats.propagated += 1
                    else:
                        self.stats.late_predictions += 1
            except (NavsvcError, MapError) as exc:
                log.error("propagation at t=%d us: %s", t_us, exc)
            except Exception as exc:  # noqa: BLE001 - the propagation thread must outlive any one failure
                log.exception("propagation at t=%d us: unexpected failure: %s", t_us, exc)

    def run(self) -> DaemonStats:
        """Process frames until the source ends or :meth:`stop` is called."""
        prop = None
        if self.publisher.wants_propagation:
            prop = threading.Thread(target=self._propagate_loop, name="navsvc-propagate", daemon=True)
            prop.start()
        try:
            for frame in self.source:
                if self._stop.is_set():
                    break
                self.busy_since_s = time.monotonic()
                try:
                    self.process_frame(frame)
                except (NavsvcError, MapError) as exc:
                    self.stats.errors += 1
                    self.stats.bad_frames += isinstance(exc, FrameError)
                    log.error("frame %s: %s", frame.name, exc)
                except Exception as exc:  # noqa: BLE001 - one bad frame never stops the daemon
                    self.stats.errors += 1
                    log.exception("frame %s: unexpected failure: %s", frame.name, exc)
                finally:
                    self.busy_since_s = None
        finally:
            self._stop.set()
            if prop is not None:
                prop.join(timeout=2.0)
        return self.stats

    def stop(self) -> None:
        self._stop.set()
        self.source.close()


def _usable(tel: Telemetry) -> bool:
    """Telemetry a frame can be placed with: a finite attitude and a positive, finite height above ground."""
    angles = (tel.yaw_deg, tel.roll_deg, tel.pitch_deg)
    return all(math.isfinite(a) for a in angles) and math.isfinite(tel.alt_agl_m) and tel.alt_agl_m > 0
