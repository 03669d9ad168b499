"""Output selection: which MAVLink messages the daemon sends for an estimate, chosen in ``[outputs] enabled``
(several at once). The message contents are pure functions in :mod:`navsvc.outputs`; this module only maps an
:class:`Estimate` plus the vehicle context onto their arguments, and sends.

Frames: the estimate's position is WGS84; the local-position outputs (ODOMETRY, VISION_POSITION_ESTIMATE) are NED
metres from the EKF origin: the autopilot's GPS_GLOBAL_ORIGIN when heard (:meth:`Publisher.set_origin`), otherwise
the first estimate, which is then sent once as SET_GPS_GLOBAL_ORIGIN. Position covariance ENU -> NED via
:func:`navsvc.outputs.cov_enu_to_ned` (the filter's ENU and the origin's tangent frame differ by well under a
degree over a mosaic, so the covariance is not rotated further). Time: GPS_INPUT/ODOMETRY/VISION take
``time_usec`` on the clock the autopilot expects (``local_time_us(t_ap_us)``: our monotonic clock, which PX4
converts through TIMESYNC); HIL_GPS takes UTC.

Time order of the local-position outputs: ODOMETRY / VISION_POSITION_ESTIMATE form one stream whose ``time_usec``
strictly increases (ArduPilot's ExternalNav jitter correction and PX4's EV fusion expect monotonic sample times).
Filter predictions are sent between image fixes stamped "now", and an image fix is ready only a processing delay
after its frame's capture, so the daemon does not send a fix's local outputs at the capture time: it passes
``local_estimate``, the filter state after the fix propagated to the time of sending
(:meth:`navsvc.daemon.NavDaemon.process_frame`), and :meth:`Publisher.publish` enforces the order: an image fix's
local stamp is raised to 1 us after the last one sent if it is not later (only when a prediction computed a
moment later won the race to the lock: the pose is then that moment older than its stamp), and a prediction whose stamp is not later than the last one sent is
dropped (counted in :attr:`Publisher.late_predictions`). The pose in these messages is the filter's state at
``time_usec``, so the autopilot's delay parameters (``VISO_DELAY_MS``, ``EKF2_EV_DELAY``) only cover the link.
GPS_INPUT (and NAMED_VALUE_FLOAT) keep the capture time: a GNSS receiver reports the time of its measurement, that
stream carries image fixes only, and the latest-frame policy never hands over an older frame, so it stays in order.

Integrity: one rule (:func:`trustworthy`; :func:`navsvc.outputs.gps_input_fields` applies the same one) decides
whether an output may claim a good fix: GPS_INPUT and HIL_GPS ``fix_type`` 3 and ODOMETRY ``quality`` > 0 only for
a TRACKING estimate whose confidence reaches ``[gps_input] min_confidence_3d`` and whose integrity risk (the
probability that the track follows false matches, :mod:`navsvc.integrity`) is at most ``[gps_input]
max_integrity_risk``; otherwise GPS_INPUT/HIL_GPS say
"no fix" (1), ODOMETRY says "failed" (-1) and VISION_POSITION_ESTIMATE (which has no quality field) is not sent.
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass
from typing import Callable

import numpy as np

from maps.georef import LocalFrame

from . import outputs as out
from .config import NavConfig
from .errors import ConfigError
from .estimator import Estimate
from .integrity import good_fix
from .telemetry import Telemetry

log = logging.getLogger(__name__)

LOCAL_OUTPUTS = ("odometry", "vision_position_estimate")
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_INFO = 6
#: velocity variance sent while the filter has no velocity yet (m^2/s^2): large, finite, never NaN
UNKNOWN_VEL_VAR = 100.0


@dataclass(frozen=True)
class OutputContext:
    """What the outputs need besides the estimate: the autopilot's system id, UTC now, the clock map from autopilot
    time to the time stamp the autopilot expects (microseconds), and the attitude nearest the estimate."""

    target_system: Callable[[], int]
    unix_time_us: Callable[[], int]
    local_time_us: Callable[[int], int]
    telemetry: Callable[[], Telemetry | None]


def trustworthy(estimate: Estimate, min_confidence: float, max_integrity_risk: float) -> bool:
    """Whether an estimate may be sent as a good fix (:func:`navsvc.integrity.good_fix`)."""
    return good_fix(estimate.state, estimate.confidence, estimate.integrity_risk, min_confidence, max_integrity_risk)


class Publisher:
    """Encodes and sends the selected outputs over ``connection`` (a started ``MavlinkConnection``). Thread-safe:
    the frame loop and the propagation thread share it."""

    def __init__(self, config: NavConfig, connection, context: OutputContext):
        self.config = config
        self.connection = connection
        self.context = context
        self.enabled = tuple(config.outputs.enabled)
        unknown = [n for n in self.enabled if n not in ("gps_input", "hil_gps", "statustext", "named_value_float",
                                                         *LOCAL_OUTPUTS)]
        if unknown:
            raise ConfigError(f"[outputs] enabled: unknown output(s) {unknown}")
        self._origin: LocalFrame | None = None
        self._origin_alt_m = 0.0
        self._origin_sent = False
        self._lock = threading.Lock()
        self.sent: dict[str, int] = {}
        self._last_local_time_us: int | None = None  # time_usec of the last ODOMETRY / VISION_POSITION_ESTIMATE
        #: ``time_usec`` of the local-position outputs sent for the last image fix (``None`` before one)
        self.last_fix_local_time_us: int | None = None
        #: predictions not sent because a local output with a later or equal stamp had already gone out
        self.late_predictions = 0

    @property
    def wants_propagation(self) -> bool:
        return any(n in LOCAL_OUTPUTS for n in self.enabled) and self.config.outputs.propagate_hz > 0

    def set_origin(self, lat_deg: float, lon_deg: float, alt_msl_m: float) -> None:
        """The autopilot's EKF origin (GPS_GLOBAL_ORIGIN), WGS84 degrees and metres AMSL."""
        with self._lock:
            self._origin = LocalFrame(float(lat_deg), float(lon_deg))
            self._origin_alt_m = float(alt_msl_m)
            self._origin_sent = True  # the autopilot has one: never overwrite it

    def _send(self, name: str, fields) -> None:
        self.connection.send_fields(fields)
        self.sent[name] = self.sent.get(name, 0) + 1

    def publish(self, estimate: Estimate, local_estimate: Estimate | None = None) -> bool:
        """Every selected output for an image-fix estimate; only the local ones for a propagated one.

        ``local_estimate`` (image fixes only): what the local-position outputs carry instead of ``estimate``, the
        filter state after the fix at the time of sending (see the module docstring, time order). Returns False
        when a prediction was dropped because its stamp was not later than the last local output's."""
        fix = not estimate.propagated
        local = local_estimate if (fix and local_estimate is not None) else estimate
        with self._lock:
            t_local_us = self._local_stamp(local, fix) if any(n in LOCAL_OUTPUTS for n in self.enabled) else None
            if t_local_us is None and not fix:
                return False
            for name in self.enabled:
                if not fix and name not in LOCAL_OUTPUTS:
                    continue
                try:
                    if name in LOCAL_OUTPUTS:
                        self._publish_local(name, local, t_local_us)
                    else:
                        self._publish_one(name, estimate)
                except ValueError as exc:  # an output refusing a value: log it, keep the others going
                    log.error("%s for t=%d us not sent: %s", name, estimate.t_us, exc)
            if t_local_us is not None:
                self._last_local_time_us = t_local_us
                if fix:
                    self.last_fix_local_time_us = t_local_us
        return True

    def _local_stamp(self, e: Estimate, fix: bool) -> int | None:
        """The local outputs' ``time_usec`` for ``e``: strictly after the last one sent (a fix is moved up to 1 us
        after it; a prediction that is not later is dropped: ``None``). Caller holds the lock."""
        t_local = int(self.context.local_time_us(e.t_us))
        last = self._last_local_time_us
        if last is None or t_local > last:
            return t_local
        if fix:
            log.debug("image fix local time %d us raised to %d us (after the last local output)", t_local, last + 1)
            return last + 1
        self.late_predictions += 1
        log.debug("prediction at %d us dropped: a local output at %d us was already sent", t_local, last)
        return None

    def _publish_one(self, name: str, e: Estimate) -> None:
        ctx = self.context
        if name == "gps_input":
            self._send(name, out.gps_input_fields(e, self.config.gps_input, ctx.unix_time_us()))
        elif name == "hil_gps":
            g = self.config.gps_input
            good = trustworthy(e, g.min_confidence_3d, g.max_integrity_risk)
            self._send(name, out.hil_gps_fields(
                ctx.unix_time_us(), e.lat_deg, e.lon_deg, e.alt_msl_m if e.alt_msl_m is not None else 0.0,
                e.sigma_m, e.vel_north_mps, e.vel_east_mps, fix_type=3 if good else 1,
                satellites_visible=g.satellites_visible, gps_id=g.gps_id))
        elif name == "named_value_float":
            ms = int(e.t_us // 1000)
            self._send(name, out.named_value_float_fields("vn_conf", float(e.confidence), ms))
            self._send(name, out.named_value_float_fields("vn_sigma", float(e.sigma_m), ms))
            self._send(name, out.named_value_float_fields("vn_risk", float(e.integrity_risk), ms))

    def _publish_local(self, name: str, e: Estimate, t_local: int) -> None:
        if self._origin is None:
            self._origin = LocalFrame(e.lat_deg, e.lon_deg)
            self._origin_alt_m = e.alt_msl_m if e.alt_msl_m is not None else 0.0
        if not self._origin_sent:
            target = self.context.target_system()
            if target >= 1:
                self._send("set_gps_global_origin", out.set_gps_global_origin_fields(
                    target, self._origin.origin_lat_deg, self._origin.origin_lon_deg, self._origin_alt_m))
                self._origin_sent = True
        east, north = (float(v) for v in self._origin.to_enu(e.lat_deg, e.lon_deg))
        up = (e.alt_msl_m - self._origin_alt_m) if e.alt_msl_m is not None else \
            (e.alt_agl_m if math.isfinite(e.alt_agl_m) else 0.0)
        n, ea, d = out.enu_to_ned(east, north, up)
        ve, cen, vn = e.cov_enu_m2
        cov_ne = out.cov_enu_to_ned(np.array([[ve, cen], [cen, vn]]))
        tel = self.context.telemetry()
        yaw = out.yaw_deg_to_ned_rad(tel.yaw_deg) if tel is not None else 0.0
        roll = math.radians(tel.roll_deg) if tel is not None else 0.0
        pitch = math.radians(tel.pitch_deg) if tel is not None else 0.0
        if name == "vision_position_estimate":
            # no quality field to say "untrusted": an untrusted estimate is not sent at all
            if not trustworthy(e, self.config.gps_input.min_confidence_3d, self.config.gps_input.max_integrity_risk):
                return
            self._send(name, out.vision_position_estimate_fields(t_local, n, ea, d, yaw, cov_ne, roll_rad=roll,
                                                                 pitch_rad=pitch, reset_counter=e.reset_counter))
            return
        if e.vel_cov is not None and e.vel_east_mps is not None and e.vel_north_mps is not None:
            a, b, c = e.vel_cov
            vcov_ne = out.cov_enu_to_ned(np.array([[a, b], [b, c]]))
            vel_n, vel_e = e.vel_north_mps, e.vel_east_mps
        else:
            vcov_ne, vel_n, vel_e = np.eye(2) * UNKNOWN_VEL_VAR, 0.0, 0.0
        healthy = trustworthy(e, self.config.gps_input.min_confidence_3d, self.config.gps_input.max_integrity_risk)
        self._send(name, out.odometry_fields(t_local, n, ea, d, vel_n, vel_e, 0.0, yaw, cov_ne, vcov_ne,
                                             roll_rad=roll, pitch_rad=pitch, reset_counter=e.reset_counter % 256,
                                             quality=out.quality_from_confidence(e.confidence, healthy)))

    def status(self, text: str, warning: bool = False) -> None:
        """A STATUSTEXT (when selected) for a track-state change; always logged."""
        (log.warning if warning else log.info)("%s", text)
        if "statustext" in self.enabled and self.connection is not None:
            with self._lock:
                severity = MAV_SEVERITY_WARNING if warning else MAV_SEVERITY_INFO
                self._send("statustext", out.statustext_fields(severity, text))
