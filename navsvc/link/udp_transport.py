"""The UDP MAVLink transport (``udpin`` / ``udpout``), with the kernel doing the peer policy's address filter."""

from __future__ import annotations

import ipaddress
import logging
import select
import socket

from ..errors import LinkError
from .transport import Transport

log = logging.getLogger(__name__)


def _resolve(host: str) -> str:
    """The IPv4 address of ``host`` (unchanged when it does not resolve now; sending will log the failure)."""
    try:
        return socket.gethostbyname(host)
    except OSError:
        return host


def _reply_bind_host(peer_host: str) -> str:
    """Where a udpout link binds its (ephemeral) reply port: 127.0.0.1 for a loopback peer, so that nothing off
    this machine can reach it; all interfaces otherwise (the route to a remote peer may change address)."""
    try:
        loopback = ipaddress.ip_address(_resolve(peer_host)).is_loopback
    except ValueError:
        loopback = False
    return "127.0.0.1" if loopback else "0.0.0.0"


class UdpTransport(Transport):
    """``listen``: bound to HOST:PORT, answering the last peer heard (udpin). Otherwise a fixed peer HOST:PORT
    (udpout): datagrams from other senders are read (counted in ``foreign_datagrams``) but never change where we
    send. ``datagrams`` counts the datagrams received; :attr:`last_source` is the sender of the last one.

    Peer policy (:meth:`restrict`, :mod:`navsvc.link.peers`): a udpout socket is connected to its peer, so the
    kernel drops every datagram from anybody else before we read it; a udpin socket sends nothing and follows no
    sender until :meth:`lock_peer` names the autopilot's address, and is then connected to it the same way;
    :meth:`unlock_peer` (the autopilot silent) listens for any sender again."""

    datagram = True

    def __init__(self, address: str, host: str, port: int, listen: bool):
        self.address = address
        self.listening = self._listen = listen
        self._peer: tuple[str, int] | None = None
        self._strict = False
        self.locked = False
        self.last_source: tuple[str, int] | None = None
        self.datagrams = 0
        self.foreign_datagrams = 0
        if not listen:
            self._peer = (host, port)
            self._peer_resolved = (_resolve(host), port)
        self._sock = self._open((host, port) if listen else (_reply_bind_host(host), 0))
        self._bound = self._sock.getsockname()

    def _open(self, bind: tuple[str, int]) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(bind)
        except OSError as exc:
            sock.close()
            raise LinkError(f"{self.address}: cannot open UDP socket: {exc}") from exc
        return sock

    @property
    def local_port(self) -> int:
        return int(self._bound[1])

    @property
    def peer(self) -> tuple[str, int] | None:
        """Where we send: the configured peer (udpout), the locked or last sender (udpin), or ``None``."""
        return self._peer

    def restrict(self) -> None:
        """Turn the peer policy on (see the class docstring)."""
        self._strict = True
        if not self._listen:
            self.locked = self._connect(self._peer_resolved)
        else:
            self._peer = None

    def _connect(self, peer: tuple[str, int]) -> bool:
        try:
            self._sock.connect(peer)
        except OSError as exc:  # e.g. a name that does not resolve yet: filtered by address below instead
            log.warning("%s: cannot bind the socket to peer %s (%s); filtering senders by address instead",
                        self.address, peer, exc)
            return False
        return True

    def lock_peer(self, source: tuple[str, int]) -> None:
        """udpin under the peer policy: from now on send to ``source`` only and hear nobody else."""
        if not (self._listen and self._strict) or self.locked:
            return
        self._peer = source
        self.locked = True
        self._connect(source)
        log.info("%s: locked onto %s:%d", self.address, *source)

    def unlock_peer(self) -> None:
        """udpin under the peer policy: listen for any sender again (the socket is reopened on the same port)."""
        if not (self._listen and self._strict and self.locked):
            return
        old, self._peer, self.locked = self._sock, None, False
        self._sock = self._open(self._bound)
        old.close()
        log.warning("%s: autopilot silent, unlocked from its address; waiting for its HEARTBEAT", self.address)

    def send(self, data: bytes) -> None:
        if self._peer is None:
            return  # udpin: nobody heard yet (or, under the peer policy, no autopilot locked)
        try:
            if self._strict and self.locked:
                self._sock.send(data)
            else:
                self._sock.sendto(data, self._peer)
        except ConnectionRefusedError as exc:  # a connected peer not listening (yet): ICMP port unreachable
            log.debug("%s: send refused: %s", self.address, exc)
        except OSError as exc:
            log.warning("%s: send failed: %s", self.address, exc)

    def recv(self, timeout_s: float) -> bytes:
        sock = self._sock
        try:
            ready, _, _ = select.select([sock], [], [], timeout_s)
            if not ready:
                return b""
            data, source = sock.recvfrom(65535)
        except (OSError, ValueError) as exc:
            log.debug("%s: recv failed: %s", self.address, exc)
            return b""
        self.datagrams += 1
        self.last_source = source
        if self._listen:
            if not self._strict:
                self._peer = source  # udpin: answer whoever spoke last
            elif self.locked and source != self._peer:
                self.foreign_datagrams += 1
                return b""
        elif source != self._peer_resolved:
            self.foreign_datagrams += 1
            if self._strict:
                return b""
        return data

    def close(self) -> None:
        self._sock.close()
