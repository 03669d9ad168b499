"""PX4's acceptance rules for GPS_INPUT, HIL_GPS, ODOMETRY and VISION_POSITION_ESTIMATE.

Each rule names the PX4-Autopilot source it comes from (paths under PX4/PX4-Autopilot, with the commit of the
stored version read). Checks run in the order the firmware runs them; the first failure is the verdict.

GNSS (HIL_GPS) state between samples, ``GnssChecks::run`` (src/modules/ekf2/EKF/aid_sources/gnss/gnss_checks.cpp @
0424edb0dac4607e82e3198038e22d1db0228dc1): until the *initial* checks have passed (fix >= 3, satellites >=
EKF2_REQ_NSATS, hAcc <= EKF2_REQ_EPH, vAcc <= EKF2_REQ_EPV, ... under their EKF2_GPS_CHECK bits, continuously for
EKF2_REQ_GPS_H = 10 s) no sample is used; once passed (latched while armed or in air; "Run strict checks while
disarmed on the ground" resets it) only the simplified checks remain — fix >= 3, hAcc <= 50 m, vAcc <= 50 m — and a
sample is used while no sample failed in the last EKF2_REQ_GPS_H. A failing sample is skipped
(gps_control.cpp @ 012e542220f2370e541231ed9ce840a5022cd2ad, ``Ekf::controlGpsFusion``: "Skip this sample"). A used
sample is fused (``Ekf::updateGnssPos``) with noise ``max(hacc, EKF2_GPS_P_NOISE)``, capped at EKF2_NOAID_NOISE when
GNSS is the only horizontal aiding, behind the gate EKF2_GPS_P_GATE (the closed loop applies it).
``EMU_EKF_ALIGNED = 1`` (default): the initial checks passed on the real receiver before denial;
``EMU_PREARM_GPS_CHECKS = 1``: the initial checks on every sample (disarmed on the ground; the old emulator rule).

External vision (``Ekf::controlEvPosFusion``, ev_pos_control.cpp @ 084f33e81d3671a8e486dba433fa1612c628bffe):
horizontal position needs EKF2_EV_CTRL bit 0 and finite x/y; noise per axis ``max(pose variance,
EKF2_EVP_NOISE^2, 0.01^2)`` (the message's covariance with EKF2_EV_NOISE_MD = 0), gate EKF2_EVP_GATE; a LOCAL_NED
pose needs the EKF's yaw aligned, a LOCAL_FRD one is rotated into the EKF frame.

Recommended (:data:`RECOMMENDED_PARAMS`, ``navsvc replay --autopilot px4`` default output ``odometry``): ODOMETRY as
external vision, EKF2_EV_CTRL = 1 (horizontal position; navsvc's velocity and yaw are not measurements),
EKF2_HGT_REF baro, EKF2_GPS_CTRL = 0 while denied. PX4 has no GPS_INPUT handler; HIL_GPS needs MAV_USEHILGPS = 1.
"""

from __future__ import annotations

import dataclasses
import logging
import math

from .acceptance import JudgeContext, Verdict, check_rate, finite, message_time_usec

log = logging.getLogger(__name__)

# -- parameters (names as in PX4; EMU_* are the emulator's own; MAV_SYS_ID defaults to the emulator's system id) ---
DEFAULT_PARAMS: dict[str, float] = {
    "MAV_USEHILGPS": 0,     # src/modules/mavlink/mavlink_params.c: default 0 (HIL_GPS ignored outside HIL mode)
    "EKF2_GPS_CTRL": 7,     # bit 0: fuse GNSS lon/lat (src/modules/ekf2/params/gnss.yaml)
    "EKF2_GPS_CHECK": 245,  # bit 0 min sats, bit 2 max horizontal error, ... (src/modules/ekf2/params: gnss checks)
    "EKF2_REQ_NSATS": 6,
    "EKF2_REQ_EPH": 3.0,    # m
    "EKF2_REQ_EPV": 5.0,    # m
    "EKF2_REQ_GPS_H": 10.0,  # s of passing checks (GnssChecks min_health_time_us)
    "EKF2_GPS_P_NOISE": 0.5,  # m (Ekf::updateGnssPos floor)
    "EKF2_GPS_P_GATE": 5.0,  # sigma (applied by sim.closed_loop)
    "EKF2_NOAID_NOISE": 10.0,  # m, cap on the GNSS noise while GNSS is the only horizontal aiding
    "EKF2_EVP_NOISE": 0.1,  # m, floor of the EV position noise
    "EKF2_EVP_GATE": 5.0,   # sigma (applied by sim.closed_loop)
    "EKF2_EV_NOISE_MD": 0,  # 0: EV noise from the message's covariance, 1: from EKF2_EVP_NOISE
    "EKF2_EV_CTRL": 15,     # bit 0 horizontal position, 1 vertical, 2 velocity, 3 yaw (params: external vision)
    "EKF2_EV_QMIN": 0,
    # src/modules/ekf2/EKF/common.h: EV_MAX_INTERVAL = 200 ms; ev_control.cpp starts EV fusion only while samples
    # are no further apart than that (not "intermittent") -> 5 Hz
    "EMU_EXTNAV_MIN_HZ": 5.0,
    "EMU_EKF_ALIGNED": 1,   # 1: GNSS initial checks passed on the real receiver before denial; 0: not yet
    "EMU_PREARM_GPS_CHECKS": 0,  # 1: the initial (pre-flight) checks on every sample
}

RECOMMENDED_OUTPUT = "odometry"
RECOMMENDED_PARAMS: dict[str, float] = {"EKF2_EV_CTRL": 1, "EKF2_GPS_CTRL": 0}
GNSS_INFLIGHT_MAX_ACC_M = 50.0  # GnssChecks::runSimplifiedChecks: "gnss.hacc > 50.f", "gnss.vacc > 50.f"

GPS_CHECK_NSATS = 1 << 0  # gnss_checks.hpp @ 0a0530d5febba94d34445bf25ec9fe6f8329e213, GnssChecksMask
GPS_CHECK_HACC = 1 << 2
GPS_CHECK_VACC = 1 << 3
GPS_CTRL_HPOS = 1 << 0
EV_CTRL_HPOS = 1 << 0
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_LOCAL_FRD = 20
MAV_ESTIMATOR_TYPE_UNKNOWN = 0
MAV_ESTIMATOR_TYPE_VISION = 2
MAV_ESTIMATOR_TYPE_VIO = 3
UINT16_UNKNOWN = 65535

_warned_gps_input = False


def judge_gps_input(msg, ctx: JudgeContext) -> Verdict:
    # src/modules/mavlink/mavlink_receiver.cpp, MavlinkReceiver::handle_message: there is no case for
    # MAVLINK_MSG_ID_GPS_INPUT, so PX4 drops it without a word (use HIL_GPS or ODOMETRY)
    global _warned_gps_input
    if not _warned_gps_input:
        _warned_gps_input = True
        log.warning("PX4 has no GPS_INPUT handler: GPS_INPUT is ignored (send HIL_GPS with MAV_USEHILGPS=1, or "
                    "ODOMETRY)")
    return Verdict.reject("GPS_INPUT", message_time_usec(msg), "no_handler", "GPS_INPUT ignored: PX4 has no handler")


def judge_hil_gps(msg, ctx: JudgeContext) -> Verdict:
    kind, t = "HIL_GPS", message_time_usec(msg)
    own_sysid = int(ctx.params.get("MAV_SYS_ID", ctx.system_id))
    # src/modules/mavlink/mavlink_receiver.cpp, MavlinkReceiver::handle_message (newer releases:
    # MavlinkSimulationManager): "if (get_hil_enabled() || (get_use_hil_gps() && msg->sysid == mavlink_system.sysid))"
    if int(ctx.p("MAV_USEHILGPS")) != 1:
        return Verdict.reject(kind, t, "hil_disabled", f"HIL_GPS ignored: MAV_USEHILGPS={int(ctx.p('MAV_USEHILGPS'))}")
    if msg.get_srcSystem() != own_sysid:
        return Verdict.reject(kind, t, "sysid", f"HIL_GPS ignored: sender system id {msg.get_srcSystem()} != "
                              f"MAV_SYS_ID {own_sysid}")
    # src/modules/ekf2/EKF/aid_sources/gnss/gps_control.cpp: horizontal position fused only with EKF2_GPS_CTRL bit 0
    if not int(ctx.p("EKF2_GPS_CTRL")) & GPS_CTRL_HPOS:
        return Verdict.reject(kind, t, "gps_ctrl", f"HIL_GPS not used: EKF2_GPS_CTRL={int(ctx.p('EKF2_GPS_CTRL'))} "
                              "(bit 0 clear)")
    eph = int(msg.eph)
    epv = int(msg.epv)
    hacc = math.inf if eph >= UINT16_UNKNOWN else eph * 1e-2  # "gps.eph = hil_gps.eph * 1e-2f; // cm -> m"
    vacc = math.inf if epv >= UINT16_UNKNOWN else epv * 1e-2
    return GnssChecksState.of(ctx).judge(kind, t, int(msg.fix_type), int(msg.satellites_visible), hacc, vacc, ctx)


class GnssChecksState:
    """EKF2's GnssChecks for one emulated autopilot (module docstring), times in the samples' own microseconds."""

    def __init__(self, ctx: JudgeContext):
        self.initial_passed = False
        self.last_fail_us: int | None = None
        self.fail_text = ""
        self._real_seen_us: int | None = None

    @classmethod
    def of(cls, ctx: JudgeContext) -> "GnssChecksState":
        state = ctx.state.get("ekf2_gnss")
        if not isinstance(state, cls):
            state = ctx.state["ekf2_gnss"] = cls(ctx)
        return state

    def _failure(self, fix: int, sats: int, hacc: float, vacc: float, ctx: JudgeContext, initial: bool) -> str:
        mask = int(ctx.p("EKF2_GPS_CHECK"))
        if fix < 3:
            return f"fix_type {fix} < 3"
        eph_max = float(ctx.p("EKF2_REQ_EPH")) if initial else GNSS_INFLIGHT_MAX_ACC_M
        epv_max = float(ctx.p("EKF2_REQ_EPV")) if initial else GNSS_INFLIGHT_MAX_ACC_M
        need = int(ctx.p("EKF2_REQ_NSATS"))
        if initial and mask & GPS_CHECK_NSATS and (sats == 255 or sats < need):
            return f"sats {sats} < {need}"
        if mask & GPS_CHECK_HACC and not hacc <= eph_max:
            return f"hacc {hacc:.1f} m > {eph_max:.1f} m"
        if mask & GPS_CHECK_VACC and not vacc <= epv_max:
            return f"vacc {vacc:.1f} m > {epv_max:.1f} m"
        return ""

    def judge(self, kind: str, t: int, fix: int, sats: int, hacc: float, vacc: float, ctx: JudgeContext) -> Verdict:
        real = ctx.real_gnss_t_us
        if int(ctx.p("EMU_EKF_ALIGNED")) == 1 and real is not None and real != self._real_seen_us:
            self._real_seen_us = real
            self.initial_passed, self.last_fail_us = True, None
        initial = not self.initial_passed or int(ctx.p("EMU_PREARM_GPS_CHECKS")) == 1
        hold_us = int(float(ctx.p("EKF2_REQ_GPS_H")) * 1e6)
        if initial and self.last_fail_us is None:  # "assume failed first time through"
            self.last_fail_us = t
        failed = self._failure(fix, sats, hacc, vacc, ctx, initial)
        if failed:
            self.last_fail_us, self.fail_text = t, failed
            return Verdict.reject(kind, t, failed.split()[0], failed)
        if self.last_fail_us is not None and t - self.last_fail_us <= hold_us:
            waited = (t - self.last_fail_us) / 1e6
            return Verdict.reject(kind, t, "gnss_checks", f"GNSS checks passing {waited:.1f} s < "
                                  f"EKF2_REQ_GPS_H {hold_us / 1e6:g} s (last: {self.fail_text or 'first sample'})")
        self.initial_passed = True
        # Ekf::updateGnssPos: "pos_noise = max(hacc, ekf2_gps_p_noise)", capped at ekf2_noaid_noise without other aiding
        noise = min(max(hacc, float(ctx.p("EKF2_GPS_P_NOISE"))), float(ctx.p("EKF2_NOAID_NOISE")))
        return Verdict.ok(kind, t, noise)


def _ev_rules(kind: str, t: int, ctx: JudgeContext, quality: int | None) -> Verdict:
    # src/modules/ekf2/EKF/aid_sources/external_vision/ev_pos_control.cpp: horizontal EV position needs
    # EKF2_EV_CTRL bit 0
    if not int(ctx.p("EKF2_EV_CTRL")) & EV_CTRL_HPOS:
        return Verdict.reject(kind, t, "ev_ctrl", f"{kind} not used: EKF2_EV_CTRL={int(ctx.p('EKF2_EV_CTRL'))} "
                              "(bit 0 clear)")
    # ev_control.cpp: "quality_sufficient = (ev_quality_minimum <= 0) || (quality >= ev_quality_minimum)"
    qmin = int(ctx.p("EKF2_EV_QMIN"))
    if quality is not None and qmin > 0 and quality < qmin:
        return Verdict.reject(kind, t, "quality", f"quality {quality} < EKF2_EV_QMIN {qmin}")
    # ev_control.cpp: "_ev_intermittent = !isNewestSampleRecent(..., EV_MAX_INTERVAL)" blocks the start of fusion
    return check_rate(kind, t, ctx, float(ctx.p("EMU_EXTNAV_MIN_HZ")))


def judge_odometry(msg, ctx: JudgeContext) -> Verdict:
    kind, t = "ODOMETRY", message_time_usec(msg)
    # src/modules/mavlink/mavlink_receiver.cpp, MavlinkReceiver::handle_message_odometry:
    # "if (odom.frame_id == MAV_FRAME_LOCAL_NED || odom.frame_id == MAV_FRAME_LOCAL_FRD)", else a warning, dropped
    if int(msg.frame_id) not in (MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_FRD):
        return Verdict.reject(kind, t, "frame_id", f"odometry frame_id {int(msg.frame_id)} not in "
                              f"({MAV_FRAME_LOCAL_NED}, {MAV_FRAME_LOCAL_FRD})")
    # same function: VISION / VIO / UNKNOWN -> vehicle_visual_odometry (what EKF2 fuses); MOCAP -> mocap odometry
    if int(msg.estimator_type) not in (MAV_ESTIMATOR_TYPE_UNKNOWN, MAV_ESTIMATOR_TYPE_VISION, MAV_ESTIMATOR_TYPE_VIO):
        return Verdict.reject(kind, t, "estimator_type", f"odometry estimator_type {int(msg.estimator_type)} not "
                              "vision/VIO: not published to vehicle_visual_odometry")
    if not finite(msg.x, msg.y, msg.z):
        return Verdict.reject(kind, t, "nonfinite", "odometry position not finite")
    verdict = _ev_rules(kind, t, ctx, int(getattr(msg, "quality", 0)))
    cov = list(getattr(msg, "pose_covariance", None) or [])
    var = max(cov[0], cov[6]) if len(cov) >= 7 and finite(cov[0], cov[6]) else 0.0
    return _with_ev_noise(verdict, var, ctx)


def _with_ev_noise(verdict: Verdict, pose_var_m2: float, ctx: JudgeContext) -> Verdict:
    """ev_pos_control.cpp: "max(pos_cov(i, i), sq(_params.ekf2_evp_noise), sq(0.01f))" (the covariance only with
    EKF2_EV_NOISE_MD = 0)."""
    if not verdict.accepted:
        return verdict
    floor = float(ctx.p("EKF2_EVP_NOISE"))
    var = pose_var_m2 if int(ctx.p("EKF2_EV_NOISE_MD")) == 0 else 0.0
    return dataclasses.replace(verdict, noise_m=math.sqrt(max(var, floor ** 2, 1e-4)))


def judge_vision_position_estimate(msg, ctx: JudgeContext) -> Verdict:
    # src/modules/mavlink/mavlink_receiver.cpp, handle_message_vision_position_estimate: LOCAL_NED pose ->
    # vehicle_visual_odometry
    kind, t = "VISION_POSITION_ESTIMATE", message_time_usec(msg)
    if not finite(msg.x, msg.y, msg.z):
        return Verdict.reject(kind, t, "nonfinite", "vision position not finite")
    cov = list(getattr(msg, "covariance", None) or [])
    var = max(cov[0], cov[6]) if len(cov) >= 7 and finite(cov[0], cov[6]) else 0.0
    return _with_ev_noise(_ev_rules(kind, t, ctx, None), var, ctx)


JUDGES = {
    "GPS_INPUT": judge_gps_input,
    "HIL_GPS": judge_hil_gps,
    "ODOMETRY": judge_odometry,
    "VISION_POSITION_ESTIMATE": judge_vision_position_estimate,
}
