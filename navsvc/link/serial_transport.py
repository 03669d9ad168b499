"""A serial-port MAVLink transport (pyserial, an optional extra: ``pip install 'navsvc[serial]'``) that survives
the device going away: a USB adapter unplugged and plugged back in, reopened by path."""

from __future__ import annotations

import logging
import threading
import time

from ..errors import LinkError
from .transport import Transport

log = logging.getLogger(__name__)


class SerialTransport(Transport):
    """A serial port (pyserial). When the device goes away (a USB adapter unplugged: a read or write fails) the port
    is closed and reopened by path every ``reopen_s`` until it is back (a udev ``/dev/serial/by-id`` link keeps the
    path stable); ``drops`` counts the losses and ``reopens`` the successful reopens. A write that cannot complete
    within ``write_timeout_s`` (nobody reading, flow control stuck) is dropped and logged, it never blocks the
    daemon."""

    def __init__(self, address: str, path: str, baud: int, reopen_s: float = 0.5, write_timeout_s: float = 0.5):
        self.address = address
        try:
            import serial  # pyserial, optional
        except ModuleNotFoundError:
            raise LinkError(f"{address}: serial links need pyserial (pip install 'navsvc[serial]')") from None
        self._serial = serial
        self._path, self._baud = path, baud
        self._reopen_s, self._write_timeout_s = reopen_s, write_timeout_s
        self._lock = threading.Lock()
        self._next_attempt = 0.0
        self._closed = False
        self.drops = 0
        self.reopens = 0
        try:
            self._port = self._open()
        except (OSError, ValueError, serial.SerialException) as exc:
            raise LinkError(f"{address}: cannot open serial port: {exc}") from exc

    def _open(self):
        return self._serial.Serial(self._path, self._baud, timeout=0, write_timeout=self._write_timeout_s)

    @property
    def connected(self) -> bool:
        return self._port is not None

    def _lost(self, port, exc: Exception) -> None:
        """``port`` failed: close it and schedule a reopen (unless a newer port already replaced it)."""
        with self._lock:
            if self._port is not port or port is None:
                return
            self._port = None
            self.drops += 1
            self._next_attempt = time.monotonic() + self._reopen_s
        try:
            port.close()
        except (OSError, self._serial.SerialException):
            pass
        if not self._closed:
            log.warning("%s: serial port lost (%s); reopening every %.1f s", self.address, exc, self._reopen_s)

    def _ensure(self):
        with self._lock:
            if self._port is None and not self._closed and time.monotonic() >= self._next_attempt:
                try:
                    self._port = self._open()
                except (OSError, ValueError, self._serial.SerialException) as exc:
                    self._next_attempt = time.monotonic() + self._reopen_s
                    log.debug("%s: serial port not back yet: %s", self.address, exc)
                else:
                    self.reopens += 1
                    log.info("%s: serial port reopened", self.address)
            return self._port

    def send(self, data: bytes) -> None:
        port = self._ensure()
        if port is None:
            return
        try:
            port.write(data)
        except self._serial.SerialTimeoutException:
            log.warning("%s: write timed out after %.1f s, %d bytes dropped", self.address, self._write_timeout_s,
                        len(data))
        except (OSError, self._serial.SerialException) as exc:
            self._lost(port, exc)

    def recv(self, timeout_s: float) -> bytes:
        port = self._ensure()
        if port is None:  # unplugged: wait for the next reopen attempt, do not spin
            time.sleep(max(0.0, min(timeout_s, self._next_attempt - time.monotonic())))
            return b""
        try:
            port.timeout = timeout_s
            first = port.read(1)
            return first + port.read(port.in_waiting) if first else b""
        except (OSError, self._serial.SerialException) as exc:
            self._lost(port, exc)
            return b""

    def close(self) -> None:
        self._closed = True
        with self._lock:
            port, self._port = self._port, None
        if port is not None:
            port.close()
