"""Connection strings: navsvc's own and the mavutil / MAVProxy spellings, with safe defaults for listening."""

from __future__ import annotations

import socket

import pytest

from navsvc.errors import LinkError
from navsvc.link import open_transport
from navsvc.link.address import parse_address


@pytest.mark.parametrize("text, canonical", [
    ("udpin:127.0.0.1:14550", "udpin:127.0.0.1:14550"),
    ("udp:127.0.0.1:14550", "udpin:127.0.0.1:14550"),  # mavutil: udp is udpin
    ("127.0.0.1:14550", "udpin:127.0.0.1:14550"),  # mavutil: a bare HOST:PORT listens
    ("localhost:14550", "udpin:localhost:14550"),
    (":14550", "udpin:127.0.0.1:14550"),  # no host: loopback only, never all interfaces
    ("udpin::14550", "udpin:127.0.0.1:14550"),
    ("udpin:14550", "udpin:127.0.0.1:14550"),
    ("udpin:0.0.0.0:14550", "udpin:0.0.0.0:14550"),  # all interfaces only when asked for
    ("udpout:192.168.1.10:14550", "udpout:192.168.1.10:14550"),
    ("tcp:127.0.0.1:5760", "tcp:127.0.0.1:5760"),
    ("tcpin::5760", "tcpin:127.0.0.1:5760"),
    ("/dev/ttyACM0:57600", "serial:/dev/ttyACM0,57600"),  # the spelling the issue found refused
    ("/dev/ttyACM0,57600", "serial:/dev/ttyACM0,57600"),
    ("/dev/ttyACM0", "serial:/dev/ttyACM0,115200"),
    ("serial:/dev/ttyUSB0:921600", "serial:/dev/ttyUSB0,921600"),
    ("serial:/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0,57600",
     "serial:/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0,57600"),
    ("COM3,57600", "serial:COM3,57600"),
    ("pty0,57600", "serial:pty0,57600"),
    ("loop:x", "loop:x"),
])
def test_spellings(text, canonical):
    a = parse_address(text)
    assert a.canonical == canonical and a.text == text
    assert a.listening == (a.kind in ("udpin", "tcpin"))


@pytest.mark.parametrize("text", ["udpout:14550", "tcp::5760", "udpin:127.0.0.1:99999", "carrier-pigeon",
                                  " udpin:127.0.0.1:1", "", "udpin:1.2.3.4:x", "serial:/dev/ttyS0,fast"])
def test_malformed_strings_are_named(text):
    with pytest.raises(LinkError, match="bad connection string"):
        parse_address(text)


def test_a_bare_host_port_opens_a_listening_udp_socket_on_loopback():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t = open_transport(f":{port}")
    try:
        assert t.listening and t.local_port == port and t._sock.getsockname()[0] == "127.0.0.1"
    finally:
        t.close()
