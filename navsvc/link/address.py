"""Connection strings: ours and the mavutil / MAVProxy spellings, parsed into one :class:`LinkAddress`.

Accepted (``HOST`` an IPv4 address or a name, ``PORT`` 0..65535, ``BAUD`` a positive integer):

======================================  =========================================================================
``udpin:HOST:PORT`` / ``udp:HOST:PORT``  listen for datagrams on HOST:PORT (mavutil's ``udp:`` is ``udpin:``)
``HOST:PORT``                            the same (mavutil: a bare ``127.0.0.1:14550`` listens)
``udpout:HOST:PORT``                     send datagrams to HOST:PORT, hear the replies on an ephemeral port
``tcp:HOST:PORT``                        connect to a TCP server (reconnecting)
``tcpin:HOST:PORT``                      accept one TCP client at a time
``PATH,BAUD`` / ``PATH:BAUD``            a serial port (``/dev/ttyACM0:57600``, ``/dev/ttyUSB0,921600``, ``COM3,57600``)
``serial:PATH,BAUD`` / ``serial:PATH``   the same; a path alone opens at :data:`DEFAULT_BAUD` (mavutil's default)
``loop:NAME``                            an in-process loopback pair (tests)
======================================  =========================================================================

A listening address with no host (``udpin::14550``, ``:14550``, ``udpin:14550``) listens on 127.0.0.1 only:
nothing off this computer reaches the daemon unless an address like ``0.0.0.0`` is configured on purpose.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from ..errors import LinkError

DEFAULT_BAUD = 115200
#: where a listening address without a host listens
DEFAULT_LISTEN_HOST = "127.0.0.1"
KINDS = ("udpin", "udpout", "tcp", "tcpin", "serial", "loop")
_SCHEMES = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcp": "tcp", "tcpin": "tcpin"}
_SERIAL_PATH = re.compile(r"^(/dev/|/tmp/|COM\d+$|\\\\\.\\)", re.IGNORECASE)


@dataclass(frozen=True)
class LinkAddress:
    """One parsed connection string: ``kind`` (one of :data:`KINDS`), ``host``/``port`` for the network kinds,
    ``path``/``baud`` for serial, ``path`` (the pair's name) for ``loop``; ``text`` is what was configured."""

    kind: str
    text: str
    host: str = ""
    port: int = 0
    path: str = ""
    baud: int = 0

    @property
    def listening(self) -> bool:
        """Whether the daemon waits to be reached (udpin, tcpin) rather than reaching a configured peer."""
        return self.kind in ("udpin", "tcpin")

    @property
    def canonical(self) -> str:
        """The address in navsvc's own spelling (``udpin:127.0.0.1:14550``, ``serial:/dev/ttyACM0,57600``)."""
        if self.kind == "serial":
            return f"serial:{self.path},{self.baud}"
        if self.kind == "loop":
            return f"loop:{self.path}"
        return f"{self.kind}:{self.host}:{self.port}"

    def __str__(self) -> str:
        return self.canonical


def _bad(text: str, why: str) -> LinkError:
    return LinkError(f"bad connection string {text!r}: {why}; use udpin:/udpout:/tcp:/tcpin:HOST:PORT, HOST:PORT "
                     "(udpin), PATH,BAUD or PATH:BAUD (serial) or loop:NAME")


def _port(text: str, value: str) -> int:
    if not value.isdigit() or not 0 <= int(value) <= 65535:
        raise _bad(text, f"port must be 0..65535, got {value!r}")
    return int(value)


def _network(kind: str, rest: str, text: str) -> LinkAddress:
    host, sep, port = rest.rpartition(":")
    if not sep:  # "udpin:14550": a port alone
        host, port = "", rest
    if not host and kind in ("udpout", "tcp"):
        raise _bad(text, f"{kind} needs the peer's HOST:PORT")
    if ":" in host or any(c.isspace() for c in host):
        raise _bad(text, f"bad host {host!r}")
    return LinkAddress(kind, text, host or DEFAULT_LISTEN_HOST, _port(text, port))


def _serial(spec: str, text: str) -> LinkAddress:
    path, sep, baud = spec.rpartition(",")
    if not sep:
        path, sep, baud = spec.rpartition(":")
    if not sep or (sep == ":" and not baud.isdigit()):
        path, baud = spec, str(DEFAULT_BAUD)
    if not path or not baud.isdigit() or int(baud) <= 0:
        raise _bad(text, f"serial needs PATH,BAUD with a positive baud rate, got {spec!r}")
    return LinkAddress("serial", text, path=path, baud=int(baud))


def parse_address(text: str) -> LinkAddress:
    """The :class:`LinkAddress` a connection string names; :class:`LinkError` naming it when it is malformed."""
    if not isinstance(text, str) or not text.strip() or text != text.strip():
        raise _bad(str(text), "empty or surrounded by spaces")
    scheme, sep, rest = text.partition(":")
    if sep and scheme in _SCHEMES:
        return _network(_SCHEMES[scheme], rest, text)
    if sep and scheme == "loop":
        if not rest:
            raise _bad(text, "loop needs a name")
        return LinkAddress("loop", text, path=rest)
    if sep and scheme == "serial":
        return _serial(rest, text)
    if _SERIAL_PATH.match(text):
        return _serial(text, text)
    host, sep, port = text.rpartition(":")
    if sep and port.isdigit():  # mavutil: a bare HOST:PORT listens
        return _network("udpin", text, text)
    path, comma, baud = text.partition(",")
    if comma and path and baud.isdigit():  # a serial device outside /dev (a pty, a symlink)
        return _serial(text, text)
    raise _bad(text, "unknown scheme")
