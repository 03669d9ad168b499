"""An autopilot emulator that speaks MAVLink over a real socket, the way ArduPilot/PX4 SITL does.

It announces itself with HEARTBEAT (an ArduPilot or PX4 copter, ``flavour``), streams the vehicle state it is given
(ATTITUDE, GLOBAL_POSITION_INT, GPS_RAW_INT while GNSS is available), records every GPS_INPUT it receives
(:attr:`AutopilotEmulator.gps_inputs`) and judges every GPS_INPUT, HIL_GPS, ODOMETRY and VISION_POSITION_ESTIMATE by
that flight stack's rules (:mod:`sim.acceptance`): :attr:`AutopilotEmulator.verdicts`, and every judged message
decoded to WGS84 with its verdict in :attr:`AutopilotEmulator.positions`. GLOBAL_POSITION_INT carries the last
position the emulated EKF *accepted* (or the GNSS position before denial), never the replay's ground truth, unless
the caller streams its own navigation estimate (``send_state(..., position_latlon=...)``, the closed loop).
ODOMETRY / VISION_POSITION_ESTIMATE positions are NED metres from the EKF origin: the first GNSS position streamed,
or a SET_GPS_GLOBAL_ORIGIN received.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Callable, Mapping

from pyproj import Geod

from navsvc.link import MavlinkConnection, mav, wait_for

from .acceptance import JUDGED_TYPES, JudgeContext, Verdict, judges_for
from .errors import EmulatorError

log = logging.getLogger(__name__)

COMPANION_COMPONENT_ID = 191
HEARTBEAT_AUTOPILOT = {"ardupilot": mav.MAV_AUTOPILOT_ARDUPILOTMEGA, "px4": mav.MAV_AUTOPILOT_PX4}
_GEOD = Geod(ellps="WGS84")


@dataclass(frozen=True)
class ReceivedGpsInput:
    """A GPS_INPUT as decoded by pymavlink, with the local receipt time."""

    rx_monotonic_s: float
    time_usec: int
    gps_id: int
    fix_type: int
    lat_deg: float
    lon_deg: float
    horiz_accuracy_m: float
    hdop: float
    satellites_visible: int
    ignore_flags: int


@dataclass(frozen=True)
class ReceivedPosition:
    """A judged position message (GPS_INPUT, HIL_GPS, ODOMETRY, VISION_POSITION_ESTIMATE) decoded to WGS84, with the
    local receipt time (``time.monotonic``) and the verdict. ``accuracy_m``: the reported horizontal 1-sigma
    (GPS_INPUT ``horiz_accuracy``; HIL_GPS ``eph`` / 100; ODOMETRY / VISION_POSITION_ESTIMATE
    ``sqrt(var_north + var_east)`` from the pose covariance), ``None`` when unknown; ``good``: the message claims a
    usable fix (fix_type >= 3; ODOMETRY quality > 0). ODOMETRY / VISION_POSITION_ESTIMATE NED positions are
    placed from the EKF origin; before one is known ``lat_deg``/``lon_deg`` are ``None``."""

    msg_type: str
    rx_monotonic_s: float
    time_usec: int
    lat_deg: float | None
    lon_deg: float | None
    accuracy_m: float | None
    good: bool
    verdict: Verdict


class AutopilotEmulator:
    """``address`` is where the emulator listens (``udpin:127.0.0.1:0`` picks a free port, see :attr:`port`).

    ``flavour``: 'ardupilot' or 'px4' (HEARTBEAT autopilot type and acceptance rules); ``params`` override the
    flavour's defaults (:data:`sim.acceptance_ardupilot.DEFAULT_PARAMS`, :data:`sim.acceptance_px4.DEFAULT_PARAMS`),
    e.g. ``{"EK3_CHECK_SCALE": 200}`` or ``{"MAV_USEHILGPS": 1}``; unknown names are refused."""

    def __init__(self, address: str = "udpin:127.0.0.1:0", system_id: int = 1, flavour: str = "ardupilot",
                 params: Mapping[str, float] | None = None):
        defaults, self._judges = judges_for(flavour)
        if flavour == "px4":
            defaults["MAV_SYS_ID"] = system_id
        unknown = sorted(set(params or {}) - set(defaults))
        if unknown:
            raise EmulatorError(f"unknown {flavour} parameter(s) {', '.join(unknown)}; known: "
                                f"{', '.join(sorted(defaults))}")
        self.flavour = flavour
        self.params: dict[str, float] = {**defaults, **dict(params or {})}
        self._ctx = JudgeContext(self.params, system_id)
        self.connection = MavlinkConnection.open(
            address, system_id=system_id, component_id=1, heartbeat_hz=1.0,
            heartbeat_type=mav.MAV_TYPE_QUADROTOR, heartbeat_autopilot=HEARTBEAT_AUTOPILOT[flavour])
        self.connection.add_listener(self._on_message)
        self._lock = threading.Lock()
        self.gps_inputs: list[ReceivedGpsInput] = []  # every GPS_INPUT received, accepted or not
        self.verdicts: list[Verdict] = []  # one per judged message, in arrival order
        self.positions: list[ReceivedPosition] = []  # the same messages, decoded, in arrival order
        self.companion_heartbeats = 0
        self._ekf_latlon: tuple[float, float] | None = None
        self.origin: tuple[float, float] | None = None  # EKF origin (lat, lon) for NED positions

    @property
    def port(self) -> int:
        return int(self.connection.transport.local_port)  # type: ignore[attr-defined]

    def start(self) -> "AutopilotEmulator":
        self.connection.start()
        return self

    def close(self) -> None:
        self.connection.close()

    def __enter__(self) -> "AutopilotEmulator":
        return self.start()

    def __exit__(self, *exc_info) -> None:
        self.close()

    def _on_message(self, msg) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == COMPANION_COMPONENT_ID:
            self.companion_heartbeats += 1
        elif kind == "SET_GPS_GLOBAL_ORIGIN":
            with self._lock:
                self.origin = (msg.latitude / 1e7, msg.longitude / 1e7)
                self._ctx.origin_known = True
        if kind == "GPS_INPUT":
            rec = ReceivedGpsInput(time.monotonic(), int(msg.time_usec), int(msg.gps_id), int(msg.fix_type),
                                   msg.lat / 1e7, msg.lon / 1e7, float(msg.horiz_accuracy), float(msg.hdop),
                                   int(msg.satellites_visible), int(msg.ignore_flags))
            with self._lock:
                self.gps_inputs.append(rec)
        if kind in JUDGED_TYPES:
            self._judge(kind, msg)

    def _judge(self, kind: str, msg) -> None:
        with self._lock:
            verdict = self._judges[kind](msg, self._ctx)
            if verdict.accepted and kind in ("ODOMETRY", "VISION_POSITION_ESTIMATE") and self.origin is None:
                verdict = Verdict.reject(kind, verdict.time_usec, "no_origin", f"{kind} not used: EKF origin not set")
            self.verdicts.append(verdict)
            self.positions.append(self._decode(kind, msg, verdict))
            if not verdict.accepted:
                log.debug("%s rejected: %s", kind, verdict.text)
                return
            if kind in ("GPS_INPUT", "HIL_GPS"):
                self._ekf_latlon = (msg.lat / 1e7, msg.lon / 1e7)
            else:
                self._ekf_latlon = ned_to_latlon(self.origin, float(msg.x), float(msg.y))

    def _decode(self, kind: str, msg, verdict: Verdict) -> ReceivedPosition:
        """The message as a :class:`ReceivedPosition` (caller holds the lock)."""
        rx = time.monotonic()
        t = int(verdict.time_usec)
        if kind == "GPS_INPUT":
            return ReceivedPosition(kind, rx, t, msg.lat / 1e7, msg.lon / 1e7, float(msg.horiz_accuracy),
                                    int(msg.fix_type) >= 3, verdict)
        if kind == "HIL_GPS":
            eph = int(msg.eph)
            return ReceivedPosition(kind, rx, t, msg.lat / 1e7, msg.lon / 1e7, None if eph >= 65535 else eph / 100.0,
                                    int(msg.fix_type) >= 3, verdict)
        cov = list(getattr(msg, "pose_covariance", None) or getattr(msg, "covariance", None) or [])
        acc = math.sqrt(cov[0] + cov[6]) if len(cov) >= 7 and all(math.isfinite(c) for c in cov[:7]) \
            and cov[0] + cov[6] >= 0 else None
        lat = lon = None
        if self.origin is not None and math.isfinite(msg.x) and math.isfinite(msg.y):
            lat, lon = ned_to_latlon(self.origin, float(msg.x), float(msg.y))
        good = int(getattr(msg, "quality", 100)) > 0 if kind == "ODOMETRY" else True
        return ReceivedPosition(kind, rx, t, lat, lon, acc, good, verdict)

    def rejected(self, msg_types: tuple[str, ...] = JUDGED_TYPES) -> dict[str, int]:
        """Rejections so far by reason code, for messages of ``msg_types``."""
        with self._lock:
            out: dict[str, int] = {}
            for v in self.verdicts:
                if not v.accepted and v.msg_type in msg_types:
                    out[v.reason or "?"] = out.get(v.reason or "?", 0) + 1
        return out

    def wait_for_companion(self, timeout_s: float = 5.0) -> None:
        """Block until the companion's HEARTBEAT has been heard (so the emulator knows where to send)."""
        if not wait_for(lambda: self.companion_heartbeats > 0, timeout_s):
            raise EmulatorError(f"no HEARTBEAT from a companion (component {COMPANION_COMPONENT_ID}) on port "
                                f"{self.port} within {timeout_s} s")

    def wait_for_gps_inputs(self, count: int, timeout_s: float = 2.0) -> bool:
        return wait_for(lambda: len(self.gps_inputs) >= count, timeout_s)

    def wait_for_verdicts(self, count: int, timeout_s: float = 2.0) -> bool:
        return wait_for(lambda: len(self.verdicts) >= count, timeout_s)

    def position_count(self) -> int:
        with self._lock:
            return len(self.positions)

    def positions_of(self, msg_type: str) -> list[ReceivedPosition]:
        """The received position messages of one type, in arrival order (a copy)."""
        with self._lock:
            return [p for p in self.positions if p.msg_type == msg_type]

    def wait_for_position(self, match: Callable[[ReceivedPosition], bool], start: int = 0,
                          timeout_s: float = 2.0) -> ReceivedPosition | None:
        """The first received position message from index ``start`` on for which ``match`` is true, waiting up to
        ``timeout_s`` for it; ``None`` if none came."""
        found: list[ReceivedPosition] = []

        def look() -> bool:
            with self._lock:
                hit = next((p for p in self.positions[start:] if match(p)), None)
            if hit is not None:
                found.append(hit)
            return hit is not None

        wait_for(look, timeout_s, poll_s=0.001)
        return found[0] if found else None

    @property
    def ekf_latlon(self) -> tuple[float, float] | None:
        """The emulated EKF's position (what GLOBAL_POSITION_INT reports), None before any."""
        with self._lock:
            return self._ekf_latlon

    def send_state(self, t_boot_us: int, yaw_deg: float, alt_agl_m: float, alt_msl_m: float | None,
                   gnss_latlon: tuple[float, float] | None, roll_deg: float = 0.0, pitch_deg: float = 0.0,
                   position_latlon: tuple[float, float] | None = None) -> None:
        """Stream one state sample: ATTITUDE, then GPS_RAW_INT (when ``gnss_latlon`` is given), then
        GLOBAL_POSITION_INT. Yaw is degrees clockwise from north; MAVLink gets radians in (-pi, pi].
        ``position_latlon`` (WGS84): the position GLOBAL_POSITION_INT reports instead of the emulated EKF's (a
        caller-run navigation filter, :mod:`sim.closed_loop`)."""
        ms = int(t_boot_us // 1000)
        yaw_rad = math.atan2(math.sin(math.radians(yaw_deg)), math.cos(math.radians(yaw_deg)))
        c = self.connection
        c.send(c.codec.attitude_encode(ms, math.radians(roll_deg), math.radians(pitch_deg), yaw_rad, 0.0, 0.0, 0.0))
        alt_mm = int(round((alt_msl_m or 0.0) * 1000))
        if gnss_latlon is not None:
            lat, lon = gnss_latlon
            c.send(c.codec.gps_raw_int_encode(int(t_boot_us), 3, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                              alt_mm, 80, 120, 0, 65535, 12))
            with self._lock:
                self._ekf_latlon = gnss_latlon
                self._ctx.note_real_gnss(int(t_boot_us))  # the GNSS state (sim.ekf3_gps) knows the receiver had a fix
                if self.origin is None:
                    self.origin = gnss_latlon
        with self._lock:
            ekf = position_latlon or self._ekf_latlon or (0.0, 0.0)
        hdg_cdeg = int(round(yaw_deg % 360.0 * 100)) % 36000
        c.send(c.codec.global_position_int_encode(ms, int(round(ekf[0] * 1e7)), int(round(ekf[1] * 1e7)), alt_mm,
                                                  int(round(alt_agl_m * 1000)), 0, 0, 0, hdg_cdeg))


def ned_to_latlon(origin: tuple[float, float], north_m: float, east_m: float) -> tuple[float, float]:
    """WGS84 position ``north_m``/``east_m`` from ``origin`` (geodesic, like the EKF's origin-relative frame)."""
    dist = math.hypot(north_m, east_m)
    if dist == 0.0:
        return origin
    lon, lat, _ = _GEOD.fwd(origin[1], origin[0], math.degrees(math.atan2(east_m, north_m)), dist)
    return (float(lat), float(lon))
