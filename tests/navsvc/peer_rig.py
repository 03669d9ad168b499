"""A rig for the peer-policy and MAVLink-service tests: the real daemon under ``[link]``'s peer policy on a real
loopback UDP socket (``udpin``: the autopilot speaks first, as a flight controller or MAVProxy sending to the
companion's port; ``udpout``: the daemon speaks first, as the replay runs it), a pymavlink autopilot
(:class:`tests.navsvc.fault_rig.UdpAutopilot`) and any number of strangers: other UDP sockets on 127.0.0.1 that send
what they like and record what they get back."""

from __future__ import annotations

import dataclasses
import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from navsvc.config import NavConfig
from navsvc.link import wait_for
from navsvc.link.peers import PeerPolicy

from .fault_rig import UdpDaemonRig


class Stranger:
    """A UDP socket on 127.0.0.1 speaking as ``system_id``; :meth:`replies` drains what came back to it."""

    def __init__(self, system_id: int = 66, component_id: int = 1):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.codec = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)

    def send(self, target: tuple[str, int], *messages) -> None:
        for m in messages:
            self.sock.sendto(m if isinstance(m, (bytes, bytearray)) else m.pack(self.codec), target)

    def replies(self) -> list[bytes]:
        out = []
        while True:
            try:
                out.append(self.sock.recv(65535))
            except (BlockingIOError, ConnectionRefusedError):
                return out

    def close(self) -> None:
        self.sock.close()


class PeerRig(UdpDaemonRig):
    """:class:`UdpDaemonRig` with the daemon's link under the peer policy of its ``[link]`` section (``link``
    updates it), ``mode`` ``udpin`` (default) or ``udpout``."""

    def __init__(self, map_path, mode: str = "udpin", link: dict | None = None, **options):
        c = dataclasses.replace(NavConfig().link, **(link or {}))
        policy = PeerPolicy(c.autopilot_system_id, c.autopilot_component_id, tuple(c.gcs_system_ids),
                            c.relock_after_s)
        super().__init__(map_path, mode=mode, peer_policy=policy, link=link, **options)

    def lock(self) -> None:
        """The autopilot's HEARTBEAT, and wait until the daemon is locked onto it."""
        self.ap.heartbeat()
        assert wait_for(lambda: self.link.gate.locked, 3.0), self.link.counters()


@pytest.fixture
def peer_rig():
    """A factory of :class:`PeerRig` (``peer_rig(map_path, mode=..., **options)``), all closed at teardown."""
    rigs: list[PeerRig] = []
    yield lambda map_path, **options: rigs.append(PeerRig(map_path, **options)) or rigs[-1]
    for rig in rigs:
        rig.close()


def autopilot_clock(offset_s: float = 1.0):
    """A boot clock that reads ``offset_s`` now: a function returning its time in microseconds."""
    boot_s = time.monotonic() - offset_s

    def now_us() -> int:
        return int((time.monotonic() - boot_s) * 1e6) // 1000 * 1000

    return now_us
