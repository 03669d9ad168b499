"""systemd readiness and watchdog (``Type=notify``, ``WatchdogSec=``) without a dependency: sd_notify is one
datagram to the ``AF_UNIX`` socket named by ``$NOTIFY_SOCKET`` (a path, or ``@name`` for the abstract namespace);
see sd_notify(3).

:class:`Notifier` sends ``READY=1`` once the daemon runs (link open, map and localizer loaded), ``STATUS=...``
lines, ``STOPPING=1``. :class:`Watchdog` pings ``WATCHDOG=1`` every half of ``$WATCHDOG_USEC`` while its
``healthy()`` says the main loop is well (:func:`daemon_healthy`: waiting for a frame, or on one for less than the
watchdog period, and the link's receive thread alive), so systemd restarts a daemon whose loop hangs. Without
``$NOTIFY_SOCKET`` (not under systemd) everything here does nothing.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from typing import Callable, Mapping

log = logging.getLogger(__name__)


class Notifier:
    """sd_notify to ``socket_path`` (``None``: disabled)."""

    def __init__(self, socket_path: str | None):
        self.socket_path = socket_path or None
        self.sent: list[str] = []

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> "Notifier":
        env = os.environ if env is None else env
        return cls(env.get("NOTIFY_SOCKET"))

    @property
    def enabled(self) -> bool:
        return self.socket_path is not None

    def notify(self, *assignments: str) -> bool:
        """Send ``KEY=VALUE`` lines in one datagram; False (logged) when disabled or the send fails."""
        if self.socket_path is None:
            return False
        path = self.socket_path
        address = "\0" + path[1:] if path.startswith("@") else path
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
                sock.sendto("\n".join(assignments).encode("utf-8", "replace"), address)
        except OSError as exc:
            log.warning("sd_notify to %s failed: %s", path, exc)
            return False
        self.sent.extend(assignments)
        return True


def watchdog_period_s(env: Mapping[str, str] | None = None) -> float | None:
    """The watchdog period systemd asks for (``$WATCHDOG_USEC``, for this process when ``$WATCHDOG_PID`` is set),
    or ``None``."""
    env = os.environ if env is None else env
    usec, pid = env.get("WATCHDOG_USEC", ""), env.get("WATCHDOG_PID", "")
    if not usec.isdigit() or int(usec) <= 0 or (pid.isdigit() and int(pid) != os.getpid()):
        return None
    return int(usec) / 1e6


def daemon_healthy(daemon, stall_s: float) -> bool:
    """The daemon's main loop is well: waiting for a frame, or on one for under ``stall_s``; and its link's
    receive thread alive (a :class:`navsvc.daemon.NavDaemon`)."""
    busy = daemon.busy_since_s
    if busy is not None and time.monotonic() - busy > stall_s:
        return False
    threads = getattr(daemon.connection, "_threads", [])
    return all(t.is_alive() for t in threads)


class Watchdog:
    """Pings ``WATCHDOG=1`` (and ``STATUS=`` from ``status()``) every ``period_s / 2`` while ``healthy()``."""

    def __init__(self, notifier: Notifier, period_s: float, healthy: Callable[[], bool],
                 status: Callable[[], str] | None = None):
        self.notifier = notifier
        self.period_s = float(period_s)
        self.healthy = healthy
        self.status = status
        self.pings = 0
        self.missed = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="sd-watchdog", daemon=True)

    def start(self) -> "Watchdog":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _loop(self) -> None:
        while not self._stop.wait(self.period_s / 2):
            try:
                ok = bool(self.healthy())
            except Exception:  # noqa: BLE001 - a failing check is an unhealthy daemon
                log.exception("watchdog health check failed")
                ok = False
            if not ok:
                self.missed += 1
                log.error("main loop unhealthy: WATCHDOG=1 withheld (systemd restarts after WatchdogSec)")
                continue
            lines = ["WATCHDOG=1"] + ([f"STATUS={self.status()}"] if self.status is not None else [])
            if self.notifier.notify(*lines):
                self.pings += 1
