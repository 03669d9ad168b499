"""GPS_INPUT (MAVLink #232) fields from an estimate — for ArduPilot's AP_GPS_MAV (``GPS1_TYPE=14``).

A pure function: tests check the values without a socket; the daemon encodes them with pymavlink's codec.
Choices: ``fix_type`` 3 (3D) only while the track is TRACKING, the localizer's confidence is at least
``min_confidence_3d`` and the track's integrity risk at most ``max_integrity_risk``
(:func:`navsvc.integrity.good_fix`), else 1 (no fix: DEGRADED/LOST/INIT or untrusted estimates never reach the EKF
as a fix);
``horiz_accuracy`` is the estimate's 1-sigma error; ``hdop`` = sigma x ``hdop_per_m`` (0.2 by default, so
ArduPilot's EKF3 HDOP limit of 2.5 is reached at 12.5 m 1-sigma); vertical quantities are ignored (altitude is the
autopilot's own barometric/AMSL value fed back); horizontal velocity is sent once two fixes exist.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import ClassVar

from ..config import GpsInputConfig
from ..estimator import Estimate
from ..integrity import good_fix
from .gps_time import gps_week_ms

# GPS_INPUT_IGNORE_FLAGS (MAVLink common.xml)
IGNORE_ALT = 1
IGNORE_HDOP = 2
IGNORE_VDOP = 4
IGNORE_VEL_HORIZ = 8
IGNORE_VEL_VERT = 16
IGNORE_SPEED_ACCURACY = 32
IGNORE_HORIZONTAL_ACCURACY = 64
IGNORE_VERTICAL_ACCURACY = 128

FIX_NONE = 1
FIX_3D = 3


@dataclass(frozen=True)
class GpsInputFields:
    """The GPS_INPUT payload, in MAVLink's units (degE7, m, m/s)."""

    msg_name: ClassVar[str] = "gps_input"

    time_usec: int
    gps_id: int
    ignore_flags: int
    time_week_ms: int
    time_week: int
    fix_type: int
    lat: int
    lon: int
    alt: float
    hdop: float
    vdop: float
    vn: float
    ve: float
    vd: float
    speed_accuracy: float
    horiz_accuracy: float
    vert_accuracy: float
    satellites_visible: int
    yaw: int = 0

    def as_kwargs(self) -> dict:
        """Keyword arguments for pymavlink's ``gps_input_encode``."""
        return asdict(self)


def gps_input_fields(estimate: Estimate, config: GpsInputConfig, time_unix_us: int) -> GpsInputFields:
    """Build GPS_INPUT for ``estimate``; ``time_unix_us`` is the UTC time of the estimate (for GPS week/ms)."""
    flags = IGNORE_VDOP | IGNORE_VEL_VERT | IGNORE_SPEED_ACCURACY | IGNORE_VERTICAL_ACCURACY
    alt = estimate.alt_msl_m
    if alt is None:
        flags |= IGNORE_ALT
        alt = 0.0
    vn = ve = 0.0
    if estimate.vel_north_mps is None or estimate.vel_east_mps is None:
        flags |= IGNORE_VEL_HORIZ
    else:
        vn, ve = float(estimate.vel_north_mps), float(estimate.vel_east_mps)
    week, week_ms = gps_week_ms(time_unix_us)
    good = good_fix(estimate.state, estimate.confidence, estimate.integrity_risk, config.min_confidence_3d,
                    config.max_integrity_risk)
    return GpsInputFields(
        time_usec=int(estimate.t_us),
        gps_id=int(config.gps_id),
        ignore_flags=flags,
        time_week_ms=week_ms,
        time_week=week,
        fix_type=FIX_3D if good else FIX_NONE,
        lat=int(round(estimate.lat_deg * 1e7)),
        lon=int(round(estimate.lon_deg * 1e7)),
        alt=float(alt),
        hdop=float(min(99.0, max(0.01, estimate.sigma_m * config.hdop_per_m))),
        vdop=0.0,
        vn=vn,
        ve=ve,
        vd=0.0,
        speed_accuracy=0.0,
        horiz_accuracy=float(estimate.sigma_m),
        vert_accuracy=0.0,
        satellites_visible=int(config.satellites_visible) if good else 0,
    )

