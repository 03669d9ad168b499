"""ArduPilot's GNSS state between samples: which GPS instance EKF3 reads, whether it is aligned, what it fuses.

What the code does, as read (ArduPilot/ardupilot; commits are the stored versions read for this module):

- ``AP_GPS::update_primary`` (libraries/AP_GPS/AP_GPS.cpp @ 000169449d4d3b9d778d274d88802a2004c2a70e): EKF3 reads
  the *primary* instance. ``GPS_AUTO_SWITCH`` 0 = NONE keeps ``GPS_PRIMARY``; 1 = UseBest (default) switches to an
  instance with a higher fix status (or, at equal status, 1 more satellite for 20 s / 2 more for 5 s); 2 = Blend
  only blends instances that both have a 3D fix (``AP_GPS_Blended::calc_weights``), otherwise it falls back to the
  best status; 3 = UseBest unless the primary has a 3D fix. A jammed receiver reports no fix, so the MAV instance
  (3D) becomes primary under 1, 2 and 3, never under 0 with ``GPS_PRIMARY`` on the real receiver.
- ``NavEKF3_core::readGpsData`` (libraries/AP_NavEKF3/AP_NavEKF3_Measurements.cpp @
  013b39d2a6b5dd8707938f7d975ddbcb1b68074c): a sample below a 3D fix is dropped before anything else; otherwise
  ``gpsPosAccuracy`` is a peak-hold of the reported hAcc decaying with a 5 s time constant
  (``alpha = 0.0002 * dt_ms``), clipped to [EK3_POSNE_M_NSE, 100], and ``calcGpsGoodToAlign`` runs on *every* sample.
- ``NavEKF3_core::calcGpsGoodToAlign`` (AP_NavEKF3_VehicleStatus.cpp @ 07022388605abf6d6344587874ab9450fb413cee):
  hAcc > 5 m x EK3_CHECK_SCALE/100 (x 1.3 once passed), HDOP > 2.5, satellites < 6 fail (each under its
  EK3_GPS_CHECK bit; the drift/speed checks run on the ground only); ``gpsGoodToAlign`` turns true after 10 s
  without a failure (the first call counts as one) and false after 5 s without a pass.
- ``NavEKF3_core::setAidingMode`` / ``readyToUseGPS`` (AP_NavEKF3_Control.cpp @
  003a5c9c65d036ac54f93f1fbdf3ccab312a4707): GPS use *starts* (AID_NONE/AID_RELATIVE -> AID_ABSOLUTE, position reset
  to the sample) only with ``validOrigin && gpsGoodToAlign``; in AID_ABSOLUTE no position/velocity fused for
  ``tiltDriftTimeMax_ms`` = 15 s drops to AID_NONE; 7 s (``posRetryTimeNoVel_ms``; 10 s with velocity aiding) sets
  ``posTimeout`` (timings: AP_NavEKF3.cpp constructor).
- ``NavEKF3_core::SelectVelPosFusion`` / ``FuseVelPosNED`` (AP_NavEKF3_PosVelFusion.cpp @
  0005fc0ab46e24a20225d9bba91f3c7a97dd06d2): in AID_ABSOLUTE with EK3_SRC1_POSXY = GPS every sample is fused with
  ``R = sq(constrain(gpsPosAccuracy, EK3_POSNE_M_NSE, 100))`` (``sq(constrain(EK3_POSNE_M_NSE, 0.1, 10))`` without
  hAcc) times ``sq(gpsNoiseScaler)`` (1 with >= 6 satellites, 1.4 with 5, 2 below), behind the innovation test
  ``(innN^2 + innE^2) / (max(EK3_POS_I_GATE/100, 1)^2 (varN + varE)) < 1``; a change of GPS instance, or
  ``posTimeout`` (without velocity aiding, or with ``gpsGoodToAlign``), resets the position to the sample instead.

The emulator cannot run the innovation test (it has no inertial prediction): an accepted sample is one that reaches
``FuseVelPosNED`` and counts as a position pass for the timeouts; the closed loop (:mod:`sim.closed_loop`) applies the
test with the reported noise. ``EMU_PREARM_GPS_CHECKS = 1`` keeps the previous, stricter rule: every sample must pass
``calcGpsGoodToAlign``'s thresholds (no hysteresis), which is what the pre-arm check (``gpsGoodToAlign`` held for
arming, "GPS horiz error") demands while disarmed. ``EMU_EKF_ALIGNED = 1`` (default) starts the EKF navigating on
the real receiver until it is denied (the replay streams its fix for the first frame); 0 starts it unaligned, so
navsvc's samples must align it (10 s of passing checks).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .acceptance import JudgeContext, Verdict

GOOD_TO_ALIGN_PASS_MS = 10_000  # calcGpsGoodToAlign: "continuous period of 10s without fail required to set healthy"
GOOD_TO_ALIGN_FAIL_MS = 5_000   # "continuous period of 5s without pass required to set unhealthy"
ALIGN_HYSTERESIS = 1.3          # "checkScaler *= 1.3f" once gpsGoodToAlign
TILT_DRIFT_MAX_MS = 15_000      # AP_NavEKF3.cpp: tiltDriftTimeMax_ms(15000) -> attAidLossCritical -> AID_NONE
POS_RETRY_NO_VEL_MS = 7_000     # posRetryTimeNoVel_ms(7000) -> posTimeout
ACC_DECAY_PER_MS = 0.0002       # readGpsData: "alpha = constrain_float(0.0002f * (dt_ms), 0.0f, 1.0f)"
GPS_TYPE_NONE = 0
GPS_TYPE_MAV = 14
MASK_GPS_NSATS = 1 << 0
MASK_GPS_HDOP = 1 << 1
MASK_GPS_POS_ERR = 1 << 3


@dataclass(frozen=True)
class GpsSample:
    """One GPS_INPUT / HIL_GPS as AP_GPS_MAV stores it: instance, fix, hAcc (None when not reported), HDOP,
    satellites, and whether it carries a horizontal velocity."""

    kind: str
    t_us: int
    instance: int
    fix_type: int
    hacc_m: float | None
    hdop: float
    sats: int
    has_velocity: bool


def primary_instance(ctx: JudgeContext, t_us: int, mav_instance: int) -> int | None:
    """The instance AP_GPS::update_primary selects at ``t_us`` (None: none has a fix). The real receiver (a
    GPSn_TYPE other than 0 and 14) has a 3D fix while the emulator streams it, none once denied."""
    types = [int(ctx.params.get("GPS1_TYPE", 0)), int(ctx.params.get("GPS2_TYPE", 0))]
    real = [i for i, t in enumerate(types) if t not in (GPS_TYPE_NONE, GPS_TYPE_MAV)]
    real_has_fix = ctx.real_gnss_t_us is not None and t_us <= ctx.real_gnss_t_us
    status = {i: (3 if (i == mav_instance or (i in real and real_has_fix)) else 1) for i in range(2)
              if types[i] != GPS_TYPE_NONE}
    primary = int(ctx.params.get("GPS_PRIMARY", 0))
    if primary not in status:  # "if primary is not enabled try first instance"
        primary = 0
    mode = int(ctx.params.get("GPS_AUTO_SWITCH", 1))
    if mode == 0:  # GPSAutoSwitch::NONE: "always use the primary instance"
        return primary
    if mode == 3 and status.get(primary, 0) >= 3:  # USE_PRIMARY_IF_3D_FIX
        return primary
    # UseBest, and Blend when fewer than two instances have a 3D fix: the highest status; at equal status the
    # instance already in use keeps it (the MAV instance reports fewer satellites than a healthy receiver)
    best = max(status.values())
    candidates = [i for i, s in status.items() if s == best]
    return primary if primary in candidates else candidates[0]


class Ekf3GpsState:
    """EKF3's GNSS bookkeeping for one emulated autopilot, advanced by each GPS sample (times in ms, the samples'
    own clock)."""

    def __init__(self, ctx: JudgeContext):
        self.aligned_start = int(ctx.params.get("EMU_EKF_ALIGNED", 1)) == 1
        self.aid_absolute = False
        self.good_to_align = False
        self.last_fail_ms: float | None = None
        self.last_pass_ms: float | None = None
        self.last_pos_pass_ms: float | None = None
        self.last_sample_ms: float | None = None
        self.last_gps_idx: int | None = None
        self.pos_accuracy_m = 0.0
        self.fail_text = ""
        self._real_seen_us: int | None = None

    @classmethod
    def of(cls, ctx: JudgeContext) -> "Ekf3GpsState":
        state = ctx.state.get("ekf3_gps")
        if not isinstance(state, cls):
            state = ctx.state["ekf3_gps"] = cls(ctx)
        return state

    def _sync_real_gnss(self, ctx: JudgeContext) -> None:
        """The real receiver's fixes before denial: EKF3 was navigating on them (``EMU_EKF_ALIGNED = 1``)."""
        t = ctx.real_gnss_t_us
        if t is None or t == self._real_seen_us or not self.aligned_start:
            return
        self._real_seen_us = t
        t_ms = t / 1000.0
        self.aid_absolute, self.good_to_align = True, True
        self.last_pass_ms = self.last_pos_pass_ms = t_ms
        self.last_fail_ms = t_ms - 2 * GOOD_TO_ALIGN_PASS_MS
        types = [int(ctx.params.get("GPS1_TYPE", 0)), int(ctx.params.get("GPS2_TYPE", 0))]
        real = [i for i, ty in enumerate(types) if ty not in (GPS_TYPE_NONE, GPS_TYPE_MAV)]
        mav = [i for i, ty in enumerate(types) if ty == GPS_TYPE_MAV]
        self.last_gps_idx = real[0] if real else (mav[0] if mav else None)  # one instance: navsvc takes its place

    def _align_checks(self, s: GpsSample, ctx: JudgeContext, hysteresis: bool) -> str:
        """calcGpsGoodToAlign's per-sample checks: '' when they pass, else the failure text."""
        scale = 0.01 * float(ctx.p("EK3_CHECK_SCALE")) * (ALIGN_HYSTERESIS if hysteresis else 1.0)
        mask = int(ctx.p("EK3_GPS_CHECK"))
        if s.hacc_m is not None and mask & MASK_GPS_POS_ERR and not s.hacc_m <= 5.0 * scale:
            return f"hacc {s.hacc_m:.1f} m > {5.0 * scale:.1f} m"
        if mask & MASK_GPS_HDOP and s.hdop > 2.5:
            return f"hdop {s.hdop:.1f} > 2.5"
        if mask & MASK_GPS_NSATS and s.sats < 6:
            return f"sats {s.sats} < 6"
        return ""

    def judge(self, s: GpsSample, ctx: JudgeContext) -> Verdict:
        self._sync_real_gnss(ctx)
        k, t = s.kind, s.t_us
        now = t / 1000.0
        primary = primary_instance(ctx, t, s.instance)
        if primary != s.instance:  # EKF3 reads gps.location(selected_gps) of the primary instance only
            return Verdict.reject(k, t, "not_primary", f"GPS{s.instance + 1} not primary (GPS{(primary or 0) + 1} "
                                  f"selected, GPS_AUTO_SWITCH={int(ctx.params.get('GPS_AUTO_SWITCH', 1))})")
        if s.fix_type < 3:  # readGpsData: "if (gps.status(selected_gps) < GPS_OK_FIX_3D) ... return;"
            return Verdict.reject(k, t, "fix_type", f"fix_type {s.fix_type} < 3")
        dt_ms = now - self.last_sample_ms if self.last_sample_ms is not None else math.inf
        self.last_sample_ms = now
        self.pos_accuracy_m *= 1.0 - min(max(ACC_DECAY_PER_MS * dt_ms, 0.0), 1.0)
        nse = float(ctx.p("EK3_POSNE_M_NSE"))
        if s.hacc_m is None:
            self.pos_accuracy_m = 0.0
        else:
            self.pos_accuracy_m = max(min(max(self.pos_accuracy_m, s.hacc_m), 100.0), nse)
        if int(ctx.p("EMU_PREARM_GPS_CHECKS")) == 1:
            strict = self._align_checks(s, ctx, hysteresis=False)
            if strict:
                return Verdict.reject(k, t, strict.split()[0], strict)
        failed = self._align_checks(s, ctx, hysteresis=self.good_to_align)
        if self.last_fail_ms is None:  # "assume failed first time through"
            self.last_fail_ms = now
        if failed:
            self.last_fail_ms, self.fail_text = now, failed
        else:
            self.last_pass_ms = now
        if not self.good_to_align and now - self.last_fail_ms > GOOD_TO_ALIGN_PASS_MS:
            self.good_to_align = True
        elif self.good_to_align and (self.last_pass_ms is None or now - self.last_pass_ms > GOOD_TO_ALIGN_FAIL_MS):
            self.good_to_align = False
        since_pos = now - self.last_pos_pass_ms if self.last_pos_pass_ms is not None else math.inf
        if self.aid_absolute and since_pos > TILT_DRIFT_MAX_MS:  # attAidLossCritical
            self.aid_absolute = False
        if not self.aid_absolute:
            if not self.good_to_align:  # readyToUseGPS: validOrigin && ... && gpsGoodToAlign
                waited = (now - self.last_fail_ms) / 1000.0
                return Verdict.reject(k, t, "not_aligned", f"EKF3 not using GPS (AID_NONE): gpsGoodToAlign needs "
                                      f"10 s without a failed check ({waited:.1f} s; last: {self.fail_text or '-'})")
            ctx.origin_known = True  # readGpsData: setOrigin when gpsGoodToAlign && !validOrigin
            return self._fused(s, ctx, now, "EKF3 started using GPS: position reset to the sample")
        # posAidLossCritical: maxLossTime is posRetryTimeUseVel_ms only while velocity is being fused; with this GPS
        # the only aiding, nothing was fused for as long, so velAiding is false and the 7 s retry time applies
        retry = POS_RETRY_NO_VEL_MS
        if self.last_gps_idx != s.instance:
            return self._fused(s, ctx, now, f"GPS{s.instance + 1} now in use: position reset to the sample")
        if since_pos > retry:
            return self._fused(s, ctx, now, f"position timeout ({since_pos / 1000:.1f} s): reset to the sample")
        return self._fused(s, ctx, now, "")

    def _fused(self, s: GpsSample, ctx: JudgeContext, now: float, text: str) -> Verdict:
        self.aid_absolute = True
        self.last_pos_pass_ms = now
        self.last_gps_idx = s.instance
        nse = float(ctx.p("EK3_POSNE_M_NSE"))
        noise = min(max(self.pos_accuracy_m, nse), 100.0) if self.pos_accuracy_m > 0 else min(max(nse, 0.1), 10.0)
        scaler = 1.0 if s.sats >= 6 else (1.4 if s.sats == 5 else 2.0)  # gpsNoiseScaler
        return Verdict.ok(s.kind, s.t_us, noise * scaler, text)
