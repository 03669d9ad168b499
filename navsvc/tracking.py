"""The track's health: states INIT -> TRACKING -> DEGRADED -> LOST, and where to search in each.

- ``INIT``: initialised (last GNSS fix or a configured lat/lon) and fewer than ``init_fixes`` vision fixes accepted
  since; fixes must pass the gate of the initial position's prior (a fix far from a known position contradicts it,
  no jump), and ``degrade_after`` misses make it DEGRADED. The track becomes TRACKING (and sends) once
  ``init_fixes`` consecutive fixes were accepted (a miss starts the count again; a DEGRADED track not yet confirmed
  stays DEGRADED on a fix) or on a jump: with 2, a false match that lands inside the initial position's prior by
  chance (a wrong map) must be seconded by the next frame, not by a fix through the wide gate after misses.
- ``TRACKING``: the last fix was accepted; fixes must pass the filter's innovation gate (no jumps allowed).
- ``DEGRADED``: ``degrade_after`` consecutive frames without an accepted fix; the filter's prior covariance keeps
  growing, so the search window widens; a clearly unique fix (``reacquire_confidence``) outside the gate may move
  the track (a jump: ``reset_counter`` += 1).
- ``LOST``: ``lost_after`` consecutive misses, or the prior's 1-sigma beyond ``lost_sigma_m``: a coarse search over
  several windows tiling a disc around the prior; the most confident fix above ``reacquire_confidence`` restarts the
  track there (a jump).

Search geometry is in metres in the map's local ENU frame; window sides are ground metres.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass


class TrackState(str, enum.Enum):
    INIT = "INIT"
    TRACKING = "TRACKING"
    DEGRADED = "DEGRADED"
    LOST = "LOST"

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class SearchWindow:
    """One map window to search: centre (east_m, north_m) in local ENU and ground side in metres."""

    east_m: float
    north_m: float
    side_m: float


class TrackMonitor:
    """Counts consecutive misses and jumps, and says the state. Not thread-safe (the estimator's frame loop)."""

    def __init__(self, degrade_after: int = 2, lost_after: int = 5, lost_sigma_m: float = 150.0,
                 init_fixes: int = 1):
        self.init_fixes = max(1, int(init_fixes))
        self.degrade_after = int(degrade_after)
        self.lost_after = int(lost_after)
        self.lost_sigma_m = float(lost_sigma_m)
        self.state = TrackState.INIT
        self.misses = 0
        self.reset_counter = 0
        self.fixes_since_reset = 0
        #: a new track is confirmed by ``init_fixes`` consecutive fixes (a miss in between starts the count again),
        #: or by a jump (which the integrity monitor prices)
        self.confirmed = self.init_fixes <= 1
        self._run = 0

    def restart(self) -> None:
        """A new initial position (GNSS or configured): back to INIT, unconfirmed; counts as a reset."""
        self.state = TrackState.INIT
        self.misses = 0
        self.fixes_since_reset = 0
        self.reset_counter += 1
        self.confirmed = self.init_fixes <= 1
        self._run = 0

    def on_prior(self, prior_sigma_m: float) -> TrackState:
        """Before searching a frame: a prior this uncertain means the track is lost."""
        if self.state is not TrackState.LOST and prior_sigma_m > self.lost_sigma_m:
            self.state = TrackState.LOST
        return self.state

    def on_fix(self, jump: bool) -> TrackState:
        """A fix was accepted (``jump``: the filter was restarted at it rather than updated)."""
        self.misses = 0
        if jump:
            self.reset_counter += 1
            self.fixes_since_reset = 1
        else:
            self.fixes_since_reset += 1
        self._run += 1
        if jump or self._run >= self.init_fixes:
            self.confirmed = True
        if self.confirmed:
            self.state = TrackState.TRACKING
        return self.state

    def on_miss(self) -> TrackState:
        """A frame was searched without an accepted fix."""
        self.misses += 1
        self._run = 0
        if self.misses >= self.lost_after:
            self.state = TrackState.LOST
        elif self.misses >= self.degrade_after and self.state in (TrackState.TRACKING, TrackState.INIT):
            self.state = TrackState.DEGRADED
        return self.state

    @property
    def jumps_allowed(self) -> bool:
        """Whether a confident fix outside the innovation gate may restart the track (DEGRADED or LOST)."""
        return self.state in (TrackState.DEGRADED, TrackState.LOST)


def clamp_side(side_m: float, lo_m: float, hi_m: float) -> float:
    return float(min(hi_m, max(lo_m, side_m)))


def single_window(east_m: float, north_m: float, sigma_max_m: float, n_sigma: float, footprint_m: float,
                  lo_m: float, hi_m: float) -> SearchWindow:
    """The window around the prior: wide enough for ``n_sigma`` worst-axis sigmas each side plus the footprint,
    clamped to [lo_m, hi_m]."""
    return SearchWindow(east_m, north_m, clamp_side(2.0 * n_sigma * sigma_max_m + footprint_m, lo_m, hi_m))


def coarse_grid(east_m: float, north_m: float, radius_m: float, side_m: float, footprint_m: float,
                max_windows: int) -> list[SearchWindow]:
    """Windows of ``side_m`` whose placements of a ``footprint_m`` view tile the square of half-side ``radius_m``
    around the prior, nearest first; at most ``max_windows`` (a square grid of odd size, so the prior's window is
    always in it)."""
    reach = max(1.0, side_m - footprint_m)  # the span of view centres one window can place
    n = max(1, math.ceil(2.0 * radius_m / reach))
    if n % 2 == 0:
        n += 1
    while n > 1 and n * n > max_windows:
        n -= 2
    half = n // 2
    cells = [(i, j) for i in range(-half, half + 1) for j in range(-half, half + 1)]
    cells.sort(key=lambda ij: (ij[0] ** 2 + ij[1] ** 2, ij))
    return [SearchWindow(east_m + i * reach, north_m + j * reach, side_m) for i, j in cells]
