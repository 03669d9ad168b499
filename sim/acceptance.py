"""What an autopilot does with a navigation message it receives: accept it, or drop it with a reason.

The rules live in two modules, one per flight stack, each written as data (default parameters, reason texts) plus
small predicates, with the autopilot source file and function named next to every rule:

- :mod:`sim.acceptance_ardupilot` — AP_GPS_MAV (GPS_INPUT, HIL_GPS), EKF3's GPS checks, GCS_Common's ODOMETRY /
  VISION_POSITION_ESTIMATE handlers and AP_VisualOdom, the ExternalNav rate.
- :mod:`sim.acceptance_px4` — no GPS_INPUT handler, HIL_GPS under MAV_USEHILGPS and a matching system id, EKF2's
  GNSS checks, mavlink_receiver's ODOMETRY / VISION_POSITION_ESTIMATE handling and EKF2's external-vision checks.

This module holds what both share: the :class:`Verdict`, the judging context and the external-nav rate estimate.

Two kinds of rule: stateless ones (a driver that is not configured, a frame id, a rate) and the GNSS state the
flight stack keeps between samples, in :mod:`sim.ekf3_gps` (ArduPilot: AP_GPS primary selection, EKF3's
``calcGpsGoodToAlign`` timers, aiding mode and position timeouts) and :mod:`sim.acceptance_px4` (EKF2's
``GnssChecks``). That state lives in :attr:`JudgeContext.state`, one object per emulator, fed with the message times
and with the real receiver's samples the emulator streams (:meth:`JudgeContext.note_real_gnss`). An accepted
position message is one the stack hands to its position fusion, with the observation noise it would use
(:attr:`Verdict.noise_m`); the innovation consistency gate needs the EKF's prediction and covariance and is applied
where those exist: the closed loop (:mod:`sim.closed_loop`, ``pos_gate_sigma`` = EK3_POS_I_GATE / 100 or
EKF2_GPS_P_GATE / EKF2_EVP_GATE).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Mapping

JUDGED_TYPES = ("GPS_INPUT", "HIL_GPS", "ODOMETRY", "VISION_POSITION_ESTIMATE")
POSITION_FIX_TYPES = ("GPS_INPUT", "HIL_GPS")  # carry lat/lon
LOCAL_POSITION_TYPES = ("ODOMETRY", "VISION_POSITION_ESTIMATE")  # carry NED metres from the EKF origin

RATE_WINDOW = 5  # samples used for the external-nav rate estimate


@dataclass(frozen=True)
class Verdict:
    """The emulated autopilot's decision on one received message. ``reason`` is a short code (``None`` when
    accepted), ``text`` the human-readable explanation, e.g. ``hacc 7.2 m > 5.0 m``."""

    msg_type: str
    time_usec: int
    accepted: bool
    reason: str | None = None
    text: str = ""
    noise_m: float | None = None  # per-axis 1-sigma the stack fuses an accepted sample with, when it says

    @classmethod
    def ok(cls, msg_type: str, time_usec: int, noise_m: float | None = None, text: str = "") -> "Verdict":
        return cls(msg_type, int(time_usec), True, None, text, noise_m)

    @classmethod
    def reject(cls, msg_type: str, time_usec: int, reason: str, text: str) -> "Verdict":
        return cls(msg_type, int(time_usec), False, reason, text)


class RateTracker:
    """Message rate from the messages' own timestamps (``time_usec``), over the last :data:`RATE_WINDOW` samples,
    so the estimate does not depend on how fast the replay runs. A timestamp that goes backwards restarts it."""

    def __init__(self, window: int = RATE_WINDOW):
        self._t: deque[int] = deque(maxlen=window)

    def add(self, time_usec: int) -> None:
        if self._t and time_usec <= self._t[-1]:
            self._t.clear()
        self._t.append(int(time_usec))

    def rate_hz(self) -> float | None:
        if len(self._t) < 2:
            return None
        span_s = (self._t[-1] - self._t[0]) * 1e-6
        return (len(self._t) - 1) / span_s if span_s > 0 else None


@dataclass
class JudgeContext:
    """What a judge may look at besides the message: the autopilot's parameters, its own system id and the rate
    trackers (one per stream name)."""

    params: Mapping[str, float]
    system_id: int
    rates: dict[str, RateTracker] = field(default_factory=dict)
    state: dict[str, object] = field(default_factory=dict)  # per-flavour GNSS state (sim.ekf3_gps, acceptance_px4)
    real_gnss_t_us: int | None = None  # autopilot time of the last real GNSS sample streamed (None: never)
    origin_known: bool = False  # the EKF has an origin (from the real GNSS or SET_GPS_GLOBAL_ORIGIN)

    def note_real_gnss(self, t_us: int) -> None:
        """The vehicle's own receiver had a 3D fix at ``t_us`` (the emulator streams it as GPS_RAW_INT)."""
        self.real_gnss_t_us = int(t_us)
        self.origin_known = True

    def p(self, name: str) -> float:
        return self.params[name]

    def rate(self, stream: str) -> RateTracker:
        return self.rates.setdefault(stream, RateTracker())


Judge = Callable[[object, JudgeContext], Verdict]


def message_time_usec(msg) -> int:
    """The message's own timestamp (VISION_POSITION_ESTIMATE calls it ``usec``)."""
    return int(getattr(msg, "time_usec", getattr(msg, "usec", 0)))


def check_rate(msg_type: str, t_us: int, ctx: JudgeContext, min_hz: float, stream: str = "extnav") -> Verdict:
    """Record one external-nav sample and accept it only while the stream runs at ``min_hz`` or faster."""
    tracker = ctx.rate(stream)
    tracker.add(t_us)
    hz = tracker.rate_hz()
    if hz is None:
        return Verdict.reject(msg_type, t_us, "rate", f"external nav rate unknown (first sample) < {min_hz:g} Hz")
    if hz < min_hz:
        return Verdict.reject(msg_type, t_us, "rate", f"external nav rate {hz:.1f} Hz < {min_hz:g} Hz")
    return Verdict.ok(msg_type, t_us)


def finite(*values: float) -> bool:
    return all(math.isfinite(float(v)) for v in values)


def judges_for(flavour: str) -> tuple[dict[str, float], dict[str, Judge]]:
    """Default parameters and the judge per message type for ``flavour`` ('ardupilot' or 'px4')."""
    if flavour == "ardupilot":
        from . import acceptance_ardupilot as m
    elif flavour == "px4":
        from . import acceptance_px4 as m
    else:
        raise ValueError(f"autopilot flavour must be 'ardupilot' or 'px4', got {flavour!r}")
    return dict(m.DEFAULT_PARAMS), dict(m.JUDGES)
