"""ArduPilot's acceptance rules for GPS_INPUT, HIL_GPS, ODOMETRY and VISION_POSITION_ESTIMATE.

Each rule names the ArduPilot source it comes from (paths under ArduPilot/ardupilot, master unless noted; the GNSS
state between samples and its commits: :mod:`sim.ekf3_gps`). Checks run in the order the firmware runs them; the
first failure is the verdict.

Recommended (:data:`RECOMMENDED_PARAMS`, ``navsvc replay --autopilot ardupilot`` default output ``odometry``):
ODOMETRY through ExternalNav — ``VISO_TYPE = 1``, ``EK3_SRC1_POSXY = 6`` (ArduPilot's non-GPS navigation page calls
it the preferred input and GPS_INPUT "not recommended"); navsvc sets the EKF origin (SET_GPS_GLOBAL_ORIGIN) if none.
GPS_INPUT (``GPS1_TYPE = 14``, or ``GPS2_TYPE = 14`` with ``gps_id = 1`` beside a real receiver and
``GPS_AUTO_SWITCH = 1``) where a user needs GPS semantics (GPS modes, geofence on a GPS fix, a GPS failsafe).
"""

from __future__ import annotations

import dataclasses
import math

from .acceptance import JudgeContext, Verdict, check_rate, finite, message_time_usec
from .ekf3_gps import Ekf3GpsState, GpsSample

# -- parameters (names as in ArduPilot; EMU_* are the emulator's own) -----------------------------------------------
DEFAULT_PARAMS: dict[str, float] = {
    "GPS1_TYPE": 14,        # 14 = MAV: AP_GPS_MAV is the driver for instance 0 (libraries/AP_GPS/AP_GPS.cpp)
    "GPS2_TYPE": 0,         # 0 = none; 14 makes instance 1 a MAV GPS as well
    "EK3_CHECK_SCALE": 100,  # % scaler on EKF3's GPS check thresholds (AP_NavEKF3.cpp, _gpsCheckScaler)
    "EK3_GPS_CHECK": 31,    # bitmask of EKF3 GPS checks, default 31 (AP_NavEKF3.cpp, _gpsCheck)
    "EK3_POSNE_M_NSE": 0.5,  # m, floor of the GPS position noise (AP_NavEKF3.cpp @ 00858cb6, POSNE_M_NSE_DEFAULT)
    "EK3_POS_I_GATE": 500,  # % sigma, position innovation gate (POS_I_GATE_DEFAULT; applied by sim.closed_loop)
    "GPS_AUTO_SWITCH": 1,   # 0 none, 1 use best, 2 blend, 3 primary if 3D (AP_GPS.cpp, update_primary)
    "GPS_PRIMARY": 0,       # zero-based instance GPS_AUTO_SWITCH = 0 keeps
    "EK3_SRC1_POSXY": 3,    # 3 = GPS, 6 = ExternalNav (libraries/AP_NavEKF/AP_NavEKF_Source.h, SourceXY)
    "VISO_TYPE": 0,         # 0 = none, 1 = MAVLink (libraries/AP_VisualOdom/AP_VisualOdom.cpp)
    "VISO_QUAL_MIN": 0,     # samples with quality below this are not passed to the EKF (AP_VisualOdom.cpp)
    "EMU_EXTNAV_MIN_HZ": 4.0,  # ArduPilot's ExternalNav documentation: "at least 4 Hz"
    "EMU_EKF_ALIGNED": 1,   # 1: EKF3 navigated on the real receiver until denial (AID_ABSOLUTE); 0: unaligned
    "EMU_PREARM_GPS_CHECKS": 0,  # 1: every GPS sample must pass calcGpsGoodToAlign (pre-arm; the old rule)
}

# the recommended set for navsvc (module docstring); the replay's output_params adds it for 'odometry'
RECOMMENDED_OUTPUT = "odometry"
RECOMMENDED_PARAMS: dict[str, float] = {"VISO_TYPE": 1, "EK3_SRC1_POSXY": 6}

# GPS_INPUT_IGNORE_FLAGS (MAVLink common.xml), as AP_GPS_MAV::handle_msg tests them
IGNORE_HDOP = 2
IGNORE_HORIZONTAL_ACCURACY = 64
IGNORE_VEL_HORIZ = 8

GPS_TYPE_MAV = 14
SOURCE_XY_GPS = 3
SOURCE_XY_EXTNAV = 6
GPS_UNKNOWN_DOP = 65535  # AP_GPS.h: unknown DOP is UINT16_MAX (in 1/100); a GPS_INPUT without HDOP leaves it there
SATS_UNKNOWN = 255       # HIL_GPS: 255 = unknown, AP_GPS_MAV keeps the previous count (0 at start)
MAV_FRAME_LOCAL_FRD = 20
MAV_FRAME_BODY_FRD = 12


def mav_instances(ctx: JudgeContext) -> list[int]:
    """Zero-based GPS instances whose driver is AP_GPS_MAV (GPSn_TYPE = 14)."""
    return [i for i, name in enumerate(("GPS1_TYPE", "GPS2_TYPE")) if int(ctx.params.get(name, 0)) == GPS_TYPE_MAV]


def _gps_driver_rules(kind: str, t: int, gps_id: int | None, ctx: JudgeContext) -> Verdict | None:
    instances = mav_instances(ctx)
    # libraries/AP_GPS/AP_GPS.cpp, AP_GPS::handle_msg: only drivers of type MAV get GPS_INPUT / HIL_GPS
    if not instances:
        return Verdict.reject(kind, t, "gps_type",
                              f"{kind} ignored: no GPSn_TYPE = {GPS_TYPE_MAV} (GPS1_TYPE={int(ctx.p('GPS1_TYPE'))})")
    # libraries/AP_GPS/AP_GPS_MAV.cpp, AP_GPS_MAV::handle_msg: "if (state.instance != packet.gps_id) return;" in
    # current releases (AP_GPS::handle_msg hands every message to every MAV driver); the stored copies read here
    # (@ 0033c49a60a92901e8fc647b8a37eb781f83abd9, 0fd5fbf2) predate that test and let any gps_id through
    if gps_id is not None and gps_id not in instances:
        return Verdict.reject(kind, t, "gps_id", f"gps_id {gps_id} != instance {instances[0]}")
    # libraries/AP_NavEKF/AP_NavEKF_Source.h: EKF3 fuses GPS position only while EK3_SRC1_POSXY = 3 (GPS)
    if int(ctx.p("EK3_SRC1_POSXY")) != SOURCE_XY_GPS:
        return Verdict.reject(kind, t, "posxy_source",
                              f"{kind} not used: EK3_SRC1_POSXY={int(ctx.p('EK3_SRC1_POSXY'))} (GPS is {SOURCE_XY_GPS})")
    return None


def judge_gps_input(msg, ctx: JudgeContext) -> Verdict:
    """GPS_INPUT through AP_GPS_MAV and EKF3. AP_GPS_MAV::handle_msg reads ``horiz_accuracy`` only when
    ``ignore_flags`` lacks HORIZONTAL_ACCURACY (else ``have_horizontal_accuracy`` stays false and EKF3 skips the hAcc
    check), and ``hdop`` only when it lacks HDOP (else the HDOP stays unknown = 655.35 and fails the HDOP check)."""
    kind, t = "GPS_INPUT", message_time_usec(msg)
    early = _gps_driver_rules(kind, t, int(msg.gps_id), ctx)
    if early is not None:
        return early
    flags = int(msg.ignore_flags)
    hacc = None if flags & IGNORE_HORIZONTAL_ACCURACY else float(msg.horiz_accuracy)
    hdop = GPS_UNKNOWN_DOP / 100.0 if flags & IGNORE_HDOP else float(msg.hdop)
    if hacc is not None and not math.isfinite(hacc):
        hacc = math.inf
    instance = int(msg.gps_id) if int(msg.gps_id) in mav_instances(ctx) else mav_instances(ctx)[0]
    sample = GpsSample(kind, t, instance, int(msg.fix_type), hacc, hdop, int(msg.satellites_visible),
                       not flags & IGNORE_VEL_HORIZ)
    return Ekf3GpsState.of(ctx).judge(sample, ctx)


def judge_hil_gps(msg, ctx: JudgeContext) -> Verdict:
    """HIL_GPS through AP_GPS_MAV (ArduPilot 4.5 and earlier; later releases dropped the handler — check yours).
    AP_GPS_MAV::handle_msg case HIL_GPS: ``hdop = MIN(eph, GPS_UNKNOWN_DOP)`` (eph read as DOP x 100), no horizontal
    accuracy (``have_horizontal_accuracy = false``), satellites only when < 255, no gps_id test."""
    kind, t = "HIL_GPS", message_time_usec(msg)
    early = _gps_driver_rules(kind, t, None, ctx)
    if early is not None:
        return early
    sats = int(msg.satellites_visible)
    sats = 0 if sats >= SATS_UNKNOWN else sats
    sample = GpsSample(kind, t, mav_instances(ctx)[0], int(msg.fix_type), None,
                       min(int(msg.eph), GPS_UNKNOWN_DOP) / 100.0, sats, True)
    return Ekf3GpsState.of(ctx).judge(sample, ctx)


def _extnav_rules(kind: str, t: int, ctx: JudgeContext, quality: int | None) -> Verdict:
    # libraries/AP_VisualOdom/AP_VisualOdom.cpp: no backend (and GCS_MAVLINK::handle_odometry /
    # handle_vision_position_estimate return) unless VISO_TYPE selects one (1 = MAVLink)
    if int(ctx.p("VISO_TYPE")) == 0:
        return Verdict.reject(kind, t, "viso_type", f"{kind} ignored: VISO_TYPE=0")
    # libraries/AP_VisualOdom (VISO_QUAL_MIN, _quality_min): samples of lower quality are not passed to the EKF
    if quality is not None and quality < int(ctx.p("VISO_QUAL_MIN")):
        return Verdict.reject(kind, t, "quality", f"quality {quality} < VISO_QUAL_MIN {int(ctx.p('VISO_QUAL_MIN'))}")
    # libraries/AP_NavEKF/AP_NavEKF_Source.h: EKF3 fuses external-nav position only with EK3_SRC1_POSXY = 6
    if int(ctx.p("EK3_SRC1_POSXY")) != SOURCE_XY_EXTNAV:
        return Verdict.reject(kind, t, "posxy_source", f"{kind} not used: EK3_SRC1_POSXY="
                              f"{int(ctx.p('EK3_SRC1_POSXY'))} (ExternalNav is {SOURCE_XY_EXTNAV})")
    # ArduPilot wiki, "Non-GPS Navigation" / ExternalNav: the position estimate must arrive at >= 4 Hz
    # (AP_VisualOdom_Backend::healthy also times out after 300 ms without an update)
    return check_rate(kind, t, ctx, float(ctx.p("EMU_EXTNAV_MIN_HZ")))


def judge_odometry(msg, ctx: JudgeContext) -> Verdict:
    kind, t = "ODOMETRY", message_time_usec(msg)
    # libraries/GCS_MAVLink/GCS_Common.cpp, GCS_MAVLINK::handle_odometry:
    # "if (m.frame_id != MAV_FRAME_LOCAL_FRD || m.child_frame_id != MAV_FRAME_BODY_FRD) return;"
    if int(msg.frame_id) != MAV_FRAME_LOCAL_FRD:
        return Verdict.reject(kind, t, "frame_id", f"odometry frame_id {int(msg.frame_id)} != {MAV_FRAME_LOCAL_FRD}")
    if int(msg.child_frame_id) != MAV_FRAME_BODY_FRD:
        return Verdict.reject(kind, t, "child_frame_id",
                              f"odometry child_frame_id {int(msg.child_frame_id)} != {MAV_FRAME_BODY_FRD}")
    if not finite(msg.x, msg.y, msg.z):
        return Verdict.reject(kind, t, "nonfinite", "odometry position not finite")
    verdict = _extnav_rules(kind, t, ctx, int(getattr(msg, "quality", 0)))
    # handle_odometry: "posErr = sqrtf(pose_covariance[0] + [6] + [11])" (skipped when [0] is NaN);
    # AP_NavEKF3_PosVelFusion.cpp @ 0005fc0a, FuseVelPosNED: R = sq(constrain(extNavDataDelayed.posErr, 0.01, 10))
    cov = list(getattr(msg, "pose_covariance", None) or [])
    if verdict.accepted and len(cov) >= 12 and finite(cov[0], cov[6], cov[11]) and cov[0] + cov[6] + cov[11] >= 0:
        pos_err = math.sqrt(cov[0] + cov[6] + cov[11])
        verdict = dataclasses.replace(verdict, noise_m=min(max(pos_err, 0.01), 10.0))
    return verdict


def judge_vision_position_estimate(msg, ctx: JudgeContext) -> Verdict:
    # libraries/GCS_MAVLink/GCS_Common.cpp, GCS_MAVLINK::handle_vision_position_estimate: no frame fields, no quality
    kind, t = "VISION_POSITION_ESTIMATE", message_time_usec(msg)
    if not finite(msg.x, msg.y, msg.z):
        return Verdict.reject(kind, t, "nonfinite", "vision position not finite")
    return _extnav_rules(kind, t, ctx, None)


JUDGES = {
    "GPS_INPUT": judge_gps_input,
    "HIL_GPS": judge_hil_gps,
    "ODOMETRY": judge_odometry,
    "VISION_POSITION_ESTIMATE": judge_vision_position_estimate,
}
