"""Byte transports for MAVLink, chosen by a pymavlink-style connection string.

Connection strings are parsed by :mod:`navsvc.link.address` (mavutil spellings too). ``udpin:HOST:PORT`` (also
``udp:``) listens and answers the last peer heard, or under the peer policy only the autopilot it locked onto; ``udpout:HOST:PORT`` sends to a peer
and hears its replies (UDP has no connection to lose: both keep going through an outage). A udpout link always
sends to the configured peer (a datagram from anybody else is read but never redirects it) and, for a loopback
peer, binds its reply port to 127.0.0.1 only, so nothing off this machine can reach it;
``tcp:HOST:PORT`` connects and reconnects with exponential backoff after a refusal or a drop;
``tcpin:HOST:PORT`` accepts one peer at a time and accepts the next one after a drop;
``PATH,BAUD`` (or ``serial:PATH,BAUD``) is a serial port (needs pyserial: ``pip install navsvc[serial]``); when the
device goes away (USB unplugged) it is reopened by path until it is back;
``loop:NAME`` is an in-process loopback pair (the first opener and the second are connected), so production code
runs unchanged in tests, like pymodbus's NullModem.
"""

from __future__ import annotations

import abc
import logging
import queue
import select
import socket
import threading
import time

from ..errors import LinkError
from .address import parse_address

log = logging.getLogger(__name__)


class Transport(abc.ABC):
    """Datagram-or-stream bytes in and out. ``recv`` returns ``b""`` on timeout; neither method raises on a
    transient failure (they log it), only :meth:`open_transport` raises for a bad address. ``datagram``: each
    ``recv`` returns whole datagrams, so a MAVLink packet never continues into the next one (UDP)."""

    address: str = ""
    datagram: bool = False
    #: the daemon waits to be reached (udpin, tcpin) instead of reaching a configured peer
    listening: bool = False
    #: the sender of the last datagram received (UDP only)
    last_source: tuple[str, int] | None = None

    @abc.abstractmethod
    def send(self, data: bytes) -> None: ...

    def restrict(self) -> None:
        """Turn the peer policy on (:mod:`navsvc.link.peers`); nothing to do for a single-peer transport."""

    def lock_peer(self, source: tuple[str, int] | None) -> None:
        """The autopilot was heard from ``source`` (:attr:`last_source`): talk to it only."""

    def unlock_peer(self) -> None:
        """The locked autopilot went silent: be ready for it at a new address (or, listening, a new client)."""

    @abc.abstractmethod
    def recv(self, timeout_s: float) -> bytes: ...

    @abc.abstractmethod
    def close(self) -> None: ...

    def __enter__(self) -> "Transport":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


class TcpTransport(Transport):
    """TCP client (reconnecting with exponential backoff) or single-peer server (``listen``).

    Client: a refused or dropped connection is retried from :meth:`recv`/:meth:`send`, first after
    ``backoff_min_s`` and then doubling up to ``backoff_max_s``; a successful connect resets the backoff.
    Server: when the peer disconnects the next :meth:`recv` accepts a new one. ``connects`` counts successful
    connections (or accepts), ``drops`` the connections lost.
    """

    def __init__(self, address: str, host: str, port: int, listen: bool, backoff_min_s: float = 0.1,
                 backoff_max_s: float = 2.0, connect_timeout_s: float = 2.0):
        self.address = address
        self._host, self._port, self._listen = host, port, listen
        self.listening = listen
        self._server: socket.socket | None = None
        self._sock: socket.socket | None = None
        self._lock = threading.RLock()
        self._backoff_min_s, self._backoff_max_s = backoff_min_s, backoff_max_s
        self._backoff_s = backoff_min_s
        self._next_attempt = 0.0
        self._connect_timeout_s = connect_timeout_s
        self._closed = False
        self.connects = 0
        self.drops = 0
        if listen:
            self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                self._server.bind((host, port))
                self._server.listen(1)
            except OSError as exc:
                self._server.close()
                raise LinkError(f"{address}: cannot listen: {exc}") from exc
        else:
            self._connect()

    @property
    def connected(self) -> bool:
        return self._sock is not None

    @property
    def local_port(self) -> int:
        sock = self._server if self._server is not None else self._sock
        return int(sock.getsockname()[1]) if sock is not None else 0

    def _connect(self) -> None:
        """One client connection attempt (caller holds the lock or is the constructor)."""
        now = time.monotonic()
        try:
            sock = socket.create_connection((self._host, self._port), timeout=self._connect_timeout_s)
        except OSError as exc:
            self._sock = None
            self._next_attempt = now + self._backoff_s
            log.warning("%s: not connected (%s); retrying in %.1f s", self.address, exc, self._backoff_s)
            self._backoff_s = min(self._backoff_max_s, self._backoff_s * 2)
            return
        sock.settimeout(None)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock
        self._backoff_s = self._backoff_min_s
        self.connects += 1
        if self.connects > 1:
            log.info("%s: reconnected", self.address)

    def _ensure(self, timeout_s: float) -> socket.socket | None:
        if self._sock is not None or self._closed:
            return self._sock
        if self._listen and self._server is not None:
            try:
                ready, _, _ = select.select([self._server], [], [], timeout_s)
                if ready:
                    sock, peer = self._server.accept()
                    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    with self._lock:
                        self._sock = sock
                        self.connects += 1
                    log.info("%s: peer connected from %s", self.address, peer)
            except (OSError, ValueError) as exc:  # server socket closed under us
                log.debug("%s: accept failed: %s", self.address, exc)
            return self._sock
        with self._lock:
            if self._sock is None and time.monotonic() >= self._next_attempt:
                self._connect()
        return self._sock

    def _drop(self) -> None:
        with self._lock:
            if self._sock is not None:
                try:
                    self._sock.close()
                except OSError:
                    pass
                if not self._closed:
                    self.drops += 1
                self._next_attempt = time.monotonic() + self._backoff_s
            self._sock = None

    def unlock_peer(self) -> None:
        """tcpin: drop a client that is silent or not the autopilot, so that the next one can connect."""
        if self._listen and self._sock is not None:
            log.warning("%s: dropping a client that sent no autopilot traffic", self.address)
            self._drop()

    def send(self, data: bytes) -> None:
        with self._lock:
            sock = self._sock if self._listen else self._ensure(0)
            if sock is None:
                return
            try:
                sock.sendall(data)
            except OSError as exc:
                log.warning("%s: send failed, reconnecting: %s", self.address, exc)
                self._drop()

    def recv(self, timeout_s: float) -> bytes:
        sock = self._ensure(timeout_s)
        if sock is None:
            if not self._listen:  # waiting out the backoff: do not spin
                time.sleep(max(0.0, min(timeout_s, self._next_attempt - time.monotonic())))
            return b""
        try:
            ready, _, _ = select.select([sock], [], [], timeout_s)
            if not ready:
                return b""
            data = sock.recv(65535)
        except (OSError, ValueError):
            data = b""
        if not data:
            if not self._closed:
                log.warning("%s: connection closed by peer", self.address)
            self._drop()
        return data

    def close(self) -> None:
        self._closed = True
        self._drop()
        if self._server is not None:
            self._server.close()


class LoopbackTransport(Transport):
    """One end of an in-process pipe pair (see :func:`open_transport` with ``loop:NAME``)."""

    def __init__(self, address: str, inbox: "queue.Queue[bytes]", outbox: "queue.Queue[bytes]"):
        self.address = address
        self._inbox, self._outbox = inbox, outbox
        self._closed = False

    def send(self, data: bytes) -> None:
        if not self._closed:
            self._outbox.put(bytes(data))

    def recv(self, timeout_s: float) -> bytes:
        try:
            return self._inbox.get(timeout=timeout_s)
        except queue.Empty:
            return b""

    def close(self) -> None:
        self._closed = True


_loops: dict[str, tuple["queue.Queue[bytes]", "queue.Queue[bytes]", int]] = {}
_loops_lock = threading.Lock()


def _open_loop(address: str, name: str) -> LoopbackTransport:
    with _loops_lock:
        a_to_b, b_to_a, opened = _loops.get(name, (queue.Queue(), queue.Queue(), 0))
        if opened >= 2:
            raise LinkError(f"{address}: loopback {name!r} already has two ends")
        _loops[name] = (a_to_b, b_to_a, opened + 1)
        if opened == 1:
            del _loops[name]  # both ends exist; the name can be reused by a new pair
            return LoopbackTransport(address, inbox=a_to_b, outbox=b_to_a)
        return LoopbackTransport(address, inbox=b_to_a, outbox=a_to_b)


def open_transport(address: str) -> Transport:
    """Open the transport a connection string names (any spelling :func:`navsvc.link.address.parse_address`
    accepts); :class:`LinkError` for a malformed or unopenable one."""
    a = parse_address(address)
    if a.kind in ("udpin", "udpout"):
        from .udp_transport import UdpTransport  # here: it imports this module's Transport

        return UdpTransport(address, a.host, a.port, listen=a.kind == "udpin")
    if a.kind in ("tcp", "tcpin"):
        return TcpTransport(address, a.host, a.port, listen=a.kind == "tcpin")
    if a.kind == "loop":
        return _open_loop(address, a.path)
    from .serial_transport import SerialTransport  # here: it imports this module's Transport

    return SerialTransport(address, a.path, a.baud)
