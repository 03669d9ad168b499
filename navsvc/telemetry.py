"""Vehicle telemetry as the daemon sees it, and a time-indexed buffer of it.

Times: ``t_us`` is the autopilot's clock (MAVLink ``time_boot_ms`` x 1000). Angles in degrees; yaw clockwise from
true north in [0, 360). Heights in metres.
"""

from __future__ import annotations

import bisect
import collections
import logging
import threading
import time
from dataclasses import dataclass

log = logging.getLogger(__name__)

#: a stamp this far behind the newest one of its stream means the autopilot's boot clock started again (a reboot);
#: a smaller step back is a packet that arrived out of order, and is ignored
CLOCK_RESET_BACKSTEP_US = 1_000_000
#: the clock offset is the smallest ``local receipt - autopilot time`` of the samples received in this much local
#: time: long enough to keep a fresh sample when telemetry comes sparse and late, short enough to follow a clock rate
OFFSET_WINDOW_US = 5_000_000


@dataclass(frozen=True)
class Telemetry:
    """One attitude + height sample. ``alt_agl_m`` is height above ground; ``alt_msl_m`` is altitude above mean
    sea level (for GPS_INPUT's ``alt``), ``None`` when the autopilot has not reported it."""

    t_us: int
    yaw_deg: float
    roll_deg: float
    pitch_deg: float
    alt_agl_m: float
    alt_msl_m: float | None = None


@dataclass(frozen=True)
class GnssFix:
    """The autopilot's own GNSS position (GPS_RAW_INT): used once, to initialise before denial. WGS84 degrees."""

    t_us: int
    lat_deg: float
    lon_deg: float
    fix_type: int


def local_monotonic_us() -> int:
    return time.monotonic_ns() // 1000


class TelemetryBuffer:
    """Thread-safe store of recent telemetry, looked up by time.

    The link's receive thread merges ATTITUDE and GLOBAL_POSITION_INT into samples with :meth:`update_attitude` and
    :meth:`update_height`. It also learns the offset between the autopilot clock and this computer's monotonic clock
    (the smallest ``local receipt - autopilot time`` over the last :data:`OFFSET_WINDOW_US` of local time: the least
    delayed recent sample), so frames stamped with the local clock can be matched and local outputs stamped "now".
    The window matters when the two clocks do not run at one rate — a SITL at a speed-up or in lockstep with a
    lagging simulator, an accelerated replay: a minimum over all history would then hold an offset from the distant
    past, and "now" on the autopilot clock would run seconds ahead (or behind) of the autopilot; the window bounds
    that error to about ``OFFSET_WINDOW_US x |rate - 1|`` while still rejecting a delayed packet's jitter.

    Clock faults: a stamp older than the newest of its own stream by less than :data:`CLOCK_RESET_BACKSTEP_US` is
    out of order and ignored (``out_of_order``); a larger step back is an autopilot reboot: the history, the
    half-samples and the clock offset are forgotten and learned again on the new clock (``clock_resets``), and
    ``clock_shift_us`` adds up how far the autopilot clock moved (new minus old autopilot time at the same local
    instant), so a consumer holding autopilot times can move them onto the new clock.
    """

    def __init__(self, capacity: int = 512):
        self._capacity = capacity
        self._times: list[int] = []
        self._samples: list[Telemetry] = []
        self._cond = threading.Condition()
        self._att: tuple[int, float, float, float] | None = None
        self._height: tuple[int, float, float | None] | None = None
        self._range: tuple[int, float] | None = None  # downward rangefinder (t_us, distance_m)
        self.rangefinder_max_age_us = 1_000_000
        self._offset_us: int | None = None
        #: (local receipt us, offset us) of the window's samples, offsets increasing (a monotonic queue for the min)
        self._offsets: collections.deque[tuple[int, int]] = collections.deque()
        self._newest_us: dict[str, int] = {}  # per stream (attitude / height / range): the newest stamp
        self.gnss: GnssFix | None = None
        self.out_of_order = 0
        self.clock_resets = 0
        self.clock_shift_us = 0

    def _note_clock(self, t_us: int) -> None:
        now = local_monotonic_us()
        offset = now - t_us
        q = self._offsets
        while q and q[-1][1] >= offset:
            q.pop()
        q.append((now, offset))
        while q[0][0] < now - OFFSET_WINDOW_US:
            q.popleft()
        self._offset_us = q[0][1]

    def _in_order(self, stream: str, t_us: int) -> bool:
        """Check a stamp against its stream (caller holds the lock): False for an out-of-order one (ignore it);
        on a reboot start the clock again. Then note the clock."""
        newest = self._newest_us.get(stream)
        if newest is not None and t_us < newest:
            if newest - t_us < CLOCK_RESET_BACKSTEP_US:
                self.out_of_order += 1
                return False
            self._restart_clock(stream, newest, t_us)
        self._newest_us[stream] = t_us
        self._note_clock(t_us)
        return True

    def _restart_clock(self, stream: str, newest_us: int, t_us: int) -> None:
        old_offset = self._offset_us
        self._offset_us = None
        self._offsets.clear()
        self._newest_us.clear()
        self._times.clear()
        self._samples.clear()
        self._att = self._height = self._range = None
        self.clock_resets += 1
        if old_offset is not None:  # new autopilot time - old autopilot time, at the same local instant
            self.clock_shift_us += old_offset - (local_monotonic_us() - t_us)
        log.warning("autopilot clock went back from %.3f s to %.3f s (%s): reboot assumed, telemetry history and "
                    "clock offset restarted", newest_us / 1e6, t_us / 1e6, stream)

    def update_attitude(self, t_us: int, yaw_deg: float, roll_deg: float, pitch_deg: float) -> None:
        with self._cond:
            if not self._in_order("attitude", t_us):
                return
            self._att = (t_us, yaw_deg % 360.0, roll_deg, pitch_deg)
            self._emit()

    def update_height(self, t_us: int, alt_agl_m: float, alt_msl_m: float | None) -> None:
        with self._cond:
            if not self._in_order("height", t_us):
                return
            self._height = (t_us, alt_agl_m, alt_msl_m)
            self._emit()

    def update_gnss(self, fix: GnssFix) -> None:
        with self._cond:
            self.gnss = fix
            self._cond.notify_all()

    def update_rangefinder(self, t_us: int, distance_m: float) -> None:
        """A downward rangefinder reading (DISTANCE_SENSOR, orientation PITCH_270): while fresh it replaces the
        home-relative altitude as height above ground (better over sloping ground)."""
        with self._cond:
            if self._in_order("range", t_us):
                self._range = (t_us, distance_m)

    def _emit(self) -> None:
        if self._att is None or self._height is None:
            return
        t_att, yaw, roll, pitch = self._att
        t_height, agl, msl = self._height
        if self._range is not None and abs(self._range[0] - t_height) <= self.rangefinder_max_age_us:
            agl = self._range[1]
        # a sample is only as new as its older half, so a lookup never pairs a new yaw with an old height
        t_us = min(t_att, t_height)
        sample = Telemetry(t_us, yaw, roll, pitch, agl, msl)
        if self._times and t_us < self._times[-1]:  # a half older than the last sample's: nothing new to add
            return
        if self._times and t_us == self._times[-1]:
            self._samples[-1] = sample
        else:
            self._times.append(t_us)
            self._samples.append(sample)
            if len(self._times) > self._capacity:
                del self._times[0], self._samples[0]
        self._cond.notify_all()

    def local_to_autopilot_us(self, t_local_us: int) -> int | None:
        """Map a local monotonic time to the autopilot clock, or ``None`` before any telemetry."""
        with self._cond:
            return None if self._offset_us is None else t_local_us - self._offset_us

    def latest(self) -> Telemetry | None:
        with self._cond:
            return self._samples[-1] if self._samples else None

    def at(self, t_us: int, wait_s: float = 0.0, max_age_s: float = 2.0) -> Telemetry | None:
        """The sample nearest to autopilot time ``t_us``.

        Waits up to ``wait_s`` for a sample at or after ``t_us`` to arrive (telemetry usually lags a frame);
        returns ``None`` when the nearest sample is further than ``max_age_s`` from ``t_us``.
        """
        deadline = time.monotonic() + wait_s
        with self._cond:
            while not self._times or self._times[-1] < t_us:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(left)
            if not self._times:
                return None
            i = bisect.bisect_left(self._times, t_us)
            best = min((j for j in (i - 1, i) if 0 <= j < len(self._times)),
                       key=lambda j: abs(self._times[j] - t_us))
            if abs(self._times[best] - t_us) > max_age_s * 1e6:
                return None
            return self._samples[best]

    def wait_gnss(self, timeout_s: float) -> GnssFix | None:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self.gnss is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            return self.gnss

