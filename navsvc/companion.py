"""The daemon's face as a MAVLink component, beside its position outputs: what a ground station and MAVProxy expect
of a companion component.

- HEARTBEAT ``system_status`` follows the track (:func:`system_status`): ``MAV_STATE_STANDBY`` until the first
  vision fix (no position yet, or INIT), ``MAV_STATE_ACTIVE`` while TRACKING or DEGRADED, ``MAV_STATE_CRITICAL``
  when LOST (the daemon runs, its position does not hold);
- COMMAND_LONG / COMMAND_INT -> one COMMAND_ACK each, REQUEST_MESSAGE, PING (:mod:`navsvc.link.commands`);
- parameters (:data:`PARAM_DOCS`, :mod:`navsvc.link.params`): ``NAV_OUT_ENABLE`` switches the position outputs off
  (0) and on (1) in flight; the rest are read-only views of the running daemon;
- STATUSTEXT paced and deduplicated (:class:`navsvc.outputs.status_limit.StatusTextLimiter`): a flapping track
  sends at most one text per ``[link] statustext_interval_s`` and never the same one twice within
  ``statustext_repeat_s``; every text is still logged.
"""

from __future__ import annotations

import logging
import time
from importlib.metadata import PackageNotFoundError, version

from .link import mav
from .link.commands import CommandServer
from .link.params import Param, ParamServer
from .localizers import available_localizers
from .outputs.status_limit import StatusTextLimiter
from .tracking import TrackState

log = logging.getLogger(__name__)

#: NAV_STATE values
TRACK_STATE_CODES = {TrackState.INIT: 0, TrackState.TRACKING: 1, TrackState.DEGRADED: 2, TrackState.LOST: 3}
PARAM_DOCS = {
    "NAV_OUT_ENABLE": "1: send the position outputs (GPS_INPUT, ODOMETRY, ...); 0: withhold them (settable)",
    "NAV_STATE": "track state: 0 INIT, 1 TRACKING, 2 DEGRADED, 3 LOST (read-only)",
    "NAV_LOCALIZER": "index of the running localizer in the sorted list of registered ones (read-only)",
    "NAV_WIN_MIN_M": "effective smallest search window side, m (read-only)",
    "NAV_WIN_MAX_M": "effective largest search window side, m (read-only)",
    "NAV_STXT_MIN_S": "least time between two STATUSTEXT, s (settable, 0-60)",
}


def navsvc_version() -> str:
    try:
        return version("navsvc")
    except PackageNotFoundError:
        return "0.0.0"


def system_status(state: TrackState, initialised: bool) -> int:
    """HEARTBEAT.system_status (MAV_STATE) for the track state."""
    if not initialised or state is TrackState.INIT:
        return mav.MAV_STATE_STANDBY
    if state is TrackState.LOST:
        return mav.MAV_STATE_CRITICAL
    return mav.MAV_STATE_ACTIVE


class CompanionServices:
    """Commands, PING, PARAM, HEARTBEAT status and paced STATUSTEXT for ``daemon`` (a
    :class:`navsvc.daemon.NavDaemon`) on its connection. :attr:`outputs_enabled` is the ``NAV_OUT_ENABLE`` switch
    the daemon consults before publishing."""

    def __init__(self, daemon, statustext_interval_s: float = 1.0, statustext_repeat_s: float = 30.0):
        self.daemon = daemon
        conn = daemon.connection
        self.connection = conn
        self.outputs_enabled = True
        self.limiter = StatusTextLimiter(statustext_interval_s, statustext_repeat_s)
        self.commands = CommandServer(conn, version=navsvc_version())
        self.params = ParamServer(conn, self._params())
        conn.add_listener(self.commands.on_message)
        conn.add_listener(self.params.on_message)
        conn.add_periodic(self.tick)
        self.update_status()

    def _params(self) -> list[Param]:
        est = self.daemon.estimator
        names = sorted(available_localizers())
        loc = est.localizer.name if hasattr(est, "localizer") else ""
        loc_index = float(names.index(loc)) if loc in names else -1.0
        lim = self.limiter

        def set_interval(v: float) -> None:
            lim.min_interval_s = v

        def set_enable(v: float) -> None:
            self.outputs_enabled = v >= 0.5
            log.warning("position outputs %s by PARAM_SET NAV_OUT_ENABLE", "on" if self.outputs_enabled else "off")

        return [
            Param("NAV_OUT_ENABLE", lambda: 1.0 if self.outputs_enabled else 0.0, set_enable, 0, 1, integer=True,
                  doc=PARAM_DOCS["NAV_OUT_ENABLE"]),
            Param("NAV_STATE", lambda: float(TRACK_STATE_CODES[est.state]), doc=PARAM_DOCS["NAV_STATE"]),
            Param("NAV_LOCALIZER", lambda: loc_index, doc=PARAM_DOCS["NAV_LOCALIZER"]),
            Param("NAV_WIN_MIN_M", lambda: float(est.bounds.lo_m), doc=PARAM_DOCS["NAV_WIN_MIN_M"]),
            Param("NAV_WIN_MAX_M", lambda: float(est.bounds.hi_m), doc=PARAM_DOCS["NAV_WIN_MAX_M"]),
            Param("NAV_STXT_MIN_S", lambda: lim.min_interval_s, set_interval, 0, 60, doc=PARAM_DOCS["NAV_STXT_MIN_S"]),
        ]

    def update_status(self) -> None:
        est = self.daemon.estimator
        self.connection.system_status = system_status(est.state, est.initialised)

    def status(self, text: str, warning: bool = False) -> None:
        """A STATUSTEXT for the pilot, if the pacing lets it go now (held back or dropped otherwise; always logged)."""
        item = self.limiter.offer(text, time.monotonic(), warning)
        if item is not None:
            self.daemon.publisher.status(item.text, warning=item.warning)
        else:
            (log.warning if warning else log.info)("%s (STATUSTEXT held back: pacing)", text)

    def tick(self) -> None:
        """On the heartbeat thread: HEARTBEAT status, and a held-back STATUSTEXT whose time has come."""
        self.update_status()
        item = self.limiter.poll(time.monotonic())
        if item is not None:
            self.daemon.publisher.status(item.text, warning=item.warning)
