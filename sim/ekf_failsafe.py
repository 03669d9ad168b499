"""ArduCopter's EKF failsafe as the emulated vehicle evaluates it during a navsvc outage (issue 21, ArduPilot
issue #32895).

What the code does, as read (ArduPilot/ardupilot; commits are the stored versions read):

- ``Copter::ekf_check`` (ArduCopter/ekf_check.cpp @ dd0d1d6b3cf967cc58b68db3838a4c008b5a772f), called at 10 Hz:
  ``checks_passed = !ekf_over_threshold() && (ekf_has_relative_position() || ekf_has_absolute_position())``; nothing
  happens until the checks have passed once (``has_ever_passed``); each failing call increments ``fail_count`` and
  at ``EKF_CHECK_ITERATIONS_MAX`` = 10 (1 s) ``bad_variance`` is set and ``failsafe_ekf_event()`` runs ("EKF
  variance"; LAND or ALT_HOLD by ``FS_EKF_ACTION`` in a mode that needs a position); each passing call decrements
  it and the failsafe clears when it is back at 0.
- ``Copter::ekf_over_threshold`` (same file): with ``FS_EKF_THRESH`` (default 0.8) true when the position variance
  is over it *and* one of compass / velocity is, or when two of those are (velocity counting twice at 2 x the
  threshold without optical flow). With ExternalNav position only (no GPS velocity, compass healthy) the position
  term alone never makes it true: the failsafe comes from the position status.
- ``NavEKF3_core::getVariances`` (libraries/AP_NavEKF3/AP_NavEKF3_Outputs.cpp @
  971f76c0f1a141188e17b6eaedbbc2b7fa4481c6): the "variances" are ``sqrt`` of the innovation test ratios
  (``posVar = sqrtF(posTestRatio)``), which change only when a measurement is tested: with no measurement they keep
  their last value — the #32895 observation that ``pos_h_var`` did not grow.
- ``NavEKF3_core::updateFilterStatus`` (libraries/AP_NavEKF3/AP_NavEKF3_core.cpp; the stored copy read through the
  code index, commit not resolved there): ``doingNormalGpsNav = !posTimeout && PV_AidingMode == AID_ABSOLUTE``;
  on a copter without flow, airspeed or body-velocity aiding ``horiz_pos_rel`` and ``horiz_pos_abs`` both reduce to
  ``doingNormalGpsNav && filterHealthy`` (ExternalNav position fusion keeps ``AID_ABSOLUTE``). ``posTimeout`` is set
  7 s after the last fused position (``posRetryTimeNoVel_ms``) and ``AID_NONE`` follows at 15 s
  (``tiltDriftTimeMax_ms``; :mod:`sim.ekf3_gps` for the timings and their commits). ``Copter::ekf_has_*_position``
  (ArduCopter/system.cpp) read those flags once armed.

So the failsafe condition becomes true 7 s + 1 s after the last *fused* position. navsvc makes an outage visible by
what it stops sending: while DEGRADED or LOST its ODOMETRY carries ``quality = -1`` (dropped under
``VISO_QUAL_MIN = 0``) and GPS_INPUT ``fix_type = 1`` (dropped by ``readGpsData``), so nothing is fused and the
timers run. A companion that kept streaming a dead-reckoned pose with a good quality would keep the EKF "aided" —
its covariance reaches the EKF only as the observation noise, capped at 10 m (``FuseVelPosNED``) — and no failsafe
would come, as in #32895. The emulated EKF's reported accuracy is the closed loop's position sigma
(:mod:`sim.closed_loop`), which grows with the drift model while nothing is fused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EKF_CHECK_ITERATIONS_MAX = 10  # ekf_check.cpp: "1 second (ie. 10 iterations at 10hz) of bad variances"
EKF_CHECK_PERIOD_S = 0.1       # Copter::ekf_check "should be called at 10hz"
POS_TIMEOUT_S = 7.0            # posRetryTimeNoVel_ms (sim.ekf3_gps.POS_RETRY_NO_VEL_MS)
AID_NONE_AFTER_S = 15.0        # tiltDriftTimeMax_ms (sim.ekf3_gps.TILT_DRIFT_MAX_MS)
FS_EKF_THRESH_DEFAULT = 0.8


@dataclass(frozen=True)
class EkfFailsafeConfig:
    fs_ekf_thresh: float = FS_EKF_THRESH_DEFAULT


class CopterEkfFailsafe:
    """The EKF3 status flags and ArduCopter's ``ekf_check`` for one emulated vehicle. :meth:`fused` /
    :meth:`tested` with each position measurement, :meth:`advance` with the time (it runs ``ekf_check`` every 0.1 s);
    :attr:`failsafe` is ``failsafe.ekf``."""

    def __init__(self, t_s: float, config: EkfFailsafeConfig | None = None):
        self.config = config or EkfFailsafeConfig()
        self.last_fused_t_s = float(t_s)  # the real receiver's last fix (the replay's first frame)
        self.pos_test_ratio = 0.0
        self.fail_count = 0
        self.has_ever_passed = False
        self.failsafe = False
        self.first_failsafe_t_s: float | None = None
        self._next_check_t_s = float(t_s)
        self._t_s = float(t_s)

    def tested(self, ratio: float) -> None:
        """A position measurement went through the innovation test (``posTestRatio``), fused or not."""
        if math.isfinite(ratio):
            self.pos_test_ratio = float(ratio)

    def fused(self, t_s: float) -> None:
        self.last_fused_t_s = float(t_s)

    def has_position(self, t_s: float) -> bool:
        """``horiz_pos_abs || horiz_pos_rel``: AID_ABSOLUTE and no position timeout (module docstring)."""
        since = t_s - self.last_fused_t_s
        return since <= POS_TIMEOUT_S and since <= AID_NONE_AFTER_S

    def over_threshold(self) -> bool:
        """``ekf_over_threshold`` with the position test ratio only (compass and velocity ratios 0)."""
        thresh = self.config.fs_ekf_thresh
        if thresh <= 0:
            return False
        pos_var, over = math.sqrt(self.pos_test_ratio), 0  # mag / vel variances: 0, never over
        return (pos_var >= thresh and over >= 1) or over >= 2

    def _check(self, t_s: float) -> None:
        if self.config.fs_ekf_thresh <= 0:
            self.fail_count, self.failsafe = 0, False
            return
        passed = not self.over_threshold() and self.has_position(t_s)
        self.has_ever_passed |= passed
        if not self.has_ever_passed:
            return
        if not passed:
            if not self.failsafe:
                self.fail_count += 1
                if self.fail_count >= EKF_CHECK_ITERATIONS_MAX:
                    self.fail_count = EKF_CHECK_ITERATIONS_MAX
                    self.failsafe = True
                    if self.first_failsafe_t_s is None:
                        self.first_failsafe_t_s = t_s
        elif self.fail_count > 0:
            self.fail_count -= 1
            if self.failsafe and self.fail_count == 0:
                self.failsafe = False

    def advance(self, t_s: float) -> None:
        """Run ``ekf_check`` at each 0.1 s tick up to ``t_s``."""
        while self._next_check_t_s <= t_s + 1e-9:
            self._check(self._next_check_t_s)
            self._next_check_t_s += EKF_CHECK_PERIOD_S
        self._t_s = t_s
