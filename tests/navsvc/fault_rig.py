"""The fault tests' rig: the real daemon on a real loopback UDP socket (``udpout``, as the replay runs it) and an
autopilot that is a bare UDP socket with pymavlink's codec, so it can send well-formed telemetry, junk, floods, or
nothing at all, and record everything the daemon sends with its arrival time.

Telemetry convention (as in the other daemon tests): the camera is a 90 deg HFOV nadir camera 30 m above ground, so
a frame covers exactly 60 m of the 200 m textured map; ``view()`` cuts such a frame out of the map.
"""

from __future__ import annotations

import dataclasses
import math
import select
import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from maps import Mosaic
from navsvc.camera import Frame, FrameFeed
from navsvc.config import NavConfig
from navsvc.daemon import NavDaemon
from navsvc.link import MavlinkConnection, wait_for
from navsvc.localizers import create_localizer

AGL_M = 30.0
VIEW_SIDE_M = 60.0
VIEW_PX = 240


class UdpAutopilot:
    """A UDP socket on 127.0.0.1 speaking MAVLink 2 as ``system_id``/component 1; ``received`` holds
    ``(time.monotonic(), message)`` for every message the daemon sent. It learns the daemon's address from the
    daemon's first datagram (its HEARTBEAT), like an autopilot's ``udpin`` port."""

    def __init__(self, system_id: int = 1, port: int = 0):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", port))
        self.port = self.sock.getsockname()[1]
        self.codec = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self._rx = mavlink2.MAVLink(None, srcSystem=250, srcComponent=1)
        self._rx.robust_parsing = True
        self.received: list[tuple[float, object]] = []
        self.peer: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._stream: threading.Thread | None = None
        self._stream_stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="test-autopilot", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self.sock], [], [], 0.05)
                if not ready:
                    continue
                data, self.peer = self.sock.recvfrom(65535)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            for m in self._rx.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA":
                    self.received.append((now, m))

    # -- sending ------------------------------------------------------------------------------------------------
    def wait_peer(self, timeout_s: float = 5.0) -> bool:
        return wait_for(lambda: self.peer is not None, timeout_s)

    def send_raw(self, data: bytes) -> None:
        if self.peer is not None:
            self.sock.sendto(data, self.peer)

    def send(self, msg, codec=None) -> None:
        self.send_raw(msg.pack(codec or self.codec))

    def heartbeat(self, codec=None) -> None:
        c = codec or self.codec
        self.send(c.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                                     mavlink2.MAV_STATE_ACTIVE), c)

    def state(self, t_us: int, yaw_deg: float = 0.0, roll_deg: float = 0.0, pitch_deg: float = 0.0,
              agl_m: float = AGL_M, gnss: tuple[float, float] | None = None, codec=None) -> None:
        """ATTITUDE (+ GPS_RAW_INT with a 3D fix at ``gnss``) + GLOBAL_POSITION_INT stamped ``t_us``."""
        c = codec or self.codec
        self.send(c.attitude_encode(t_us // 1000, math.radians(roll_deg), math.radians(pitch_deg),
                                    math.radians(yaw_deg), 0, 0, 0), c)
        if gnss is not None:
            self.send(c.gps_raw_int_encode(t_us, 3, int(gnss[0] * 1e7), int(gnss[1] * 1e7), 0, 100, 100, 0, 0, 10),
                      c)
        self.send(c.global_position_int_encode(t_us // 1000, 0, 0, 250_000, int(agl_m * 1000), 0, 0, 0, 0), c)

    def start_stream(self, boot_local_s: float, rate_hz: float = 10.0, gnss: tuple[float, float] | None = None):
        """Send HEARTBEAT (every 5th sample) and :meth:`state` at ``rate_hz`` on a boot clock that started at
        ``time.monotonic() == boot_local_s`` (GNSS in the first sample only) until :meth:`stop_stream`."""
        self._stream_stop.clear()

        def run() -> None:
            k = 0
            while not self._stream_stop.is_set():
                t_us = int((time.monotonic() - boot_local_s) * 1e6)
                if k % 5 == 0:
                    self.heartbeat()
                self.state(t_us, gnss=gnss if k == 0 else None)
                k += 1
                self._stream_stop.wait(1.0 / rate_hz)

        self._stream = threading.Thread(target=run, name="test-autopilot-stream", daemon=True)
        self._stream.start()

    def stop_stream(self) -> None:
        self._stream_stop.set()
        if self._stream is not None:
            self._stream.join(2.0)

    # -- what the daemon sent ---------------------------------------------------------------------------------------
    def of(self, kind: str, since_s: float = 0.0) -> list:
        return [m for t, m in list(self.received) if m.get_type() == kind and t >= since_s]

    def times_of(self, kind: str, since_s: float = 0.0) -> list[float]:
        return [t for t, m in list(self.received) if m.get_type() == kind and t >= since_s]

    def close(self) -> None:
        self.stop_stream()
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


class UdpDaemonRig:
    """The daemon (ncc at 0.5 m/px, FrameFeed camera) linked by ``udpout`` to a :class:`UdpAutopilot`, or by
    ``mode="udpin"`` listening on a free loopback port the autopilot sends to (:attr:`daemon_addr`); ``peer_policy``
    (a :class:`navsvc.link.peers.PeerPolicy`) opens the link under it, ``link`` updates ``[link]``."""

    def __init__(self, map_path, outputs=("gps_input",), propagate_hz: float = 0.0, heartbeat_hz: float = 5.0,
                 link_timeout_s: float = 1.0, gps_input: dict | None = None, camera: dict | None = None,
                 mode: str = "udpout", peer_policy=None, link: dict | None = None, **estimator):
        self.ap = UdpAutopilot()
        self.mosaic = Mosaic(map_path)
        base = NavConfig()
        # init_fixes 1: one frame over the rig's own map makes a good fix (the confirmation of a new track is
        # tested in test_tracking.py and test_integrity_cases.py)
        est = dict(hfov_deg=90.0, telemetry_wait_s=0.2, init_fixes=1)
        est.update(estimator)
        self.config = dataclasses.replace(
            base, estimator=dataclasses.replace(base.estimator, **est),
            outputs=dataclasses.replace(base.outputs, enabled=list(outputs), propagate_hz=propagate_hz),
            gps_input=dataclasses.replace(base.gps_input, **(gps_input or {})),
            camera=dataclasses.replace(base.camera, **(camera or {})),
            link=dataclasses.replace(base.link, **(link or {})))
        address = "udpin:127.0.0.1:0" if mode == "udpin" else f"udpout:127.0.0.1:{self.ap.port}"
        self.link = MavlinkConnection.open(address, heartbeat_hz=heartbeat_hz, timesync_hz=0,
                                           link_timeout_s=link_timeout_s, peer_policy=peer_policy)
        self.daemon_addr = ("127.0.0.1", self.link.transport.local_port)
        self.feed = FrameFeed()
        self.daemon = NavDaemon(self.config, self.mosaic, create_localizer("ncc", window_m_per_px=0.5), self.link,
                                self.feed)
        self.link.start()
        self.worker = threading.Thread(target=self.daemon.run, name="test-daemon", daemon=True)
        self.worker.start()
        self.lat, self.lon = self.mosaic.center_latlon_deg
        self._closed = False
        if mode == "udpin":
            self.ap.peer = self.daemon_addr  # the autopilot sends to the companion's port
        else:
            assert self.ap.wait_peer(5.0), "no HEARTBEAT from the daemon"

    def latlon(self, de_m: float = 0.0, dn_m: float = 0.0) -> tuple[float, float]:
        lat, lon = self.mosaic.frame.to_latlon(de_m, dn_m)
        return float(lat), float(lon)

    def view(self, de_m: float = 0.0, dn_m: float = 0.0, rotation_deg: float = 0.0, px: int = VIEW_PX):
        """The camera image over ENU (de_m, dn_m) from the map centre, its top edge facing ``rotation_deg``."""
        return self.mosaic.crop(*self.latlon(de_m, dn_m), VIEW_SIDE_M, px, rotation_deg=rotation_deg).image

    def wait_telemetry(self, t_us: int, timeout_s: float = 3.0) -> bool:
        tel = self.daemon.telemetry
        return wait_for(lambda: tel.latest() is not None and tel.latest().t_us >= t_us, timeout_s)

    def push(self, image, t_us: int, clock: str = "autopilot", name: str = "frame") -> None:
        assert self.feed.push(Frame(image, t_us, clock=clock, name=name), wait=True, timeout_s=15)

    def gps_inputs(self, since_s: float = 0.0) -> list:
        return self.ap.of("GPS_INPUT", since_s)

    def start_tracking(self, t_us: int = 1_000_000, **state) -> object:
        """Autopilot HEARTBEAT + telemetry with a GNSS fix at the map centre, one frame there: the GPS_INPUT."""
        t_us = t_us // 1000 * 1000  # MAVLink's time_boot_ms resolution
        n = len(self.gps_inputs())
        self.ap.heartbeat()
        assert wait_for(lambda: self.link.autopilot_sysid is not None, 3.0)
        self.ap.state(t_us, gnss=(self.lat, self.lon), **state)
        assert self.wait_telemetry(t_us)
        self.push(self.view(), t_us, name="first")
        assert wait_for(lambda: len(self.gps_inputs()) == n + 1, 3.0), "no GPS_INPUT for the first frame"
        return self.gps_inputs()[-1]

    def error_m(self, msg, de_m: float = 0.0, dn_m: float = 0.0) -> float:
        """Horizontal distance (m) of a GPS_INPUT's position from ENU (de_m, dn_m)."""
        e, n = self.mosaic.frame.to_enu(msg.lat / 1e7, msg.lon / 1e7)
        return math.hypot(float(e) - de_m, float(n) - dn_m)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.feed.close()
        self.worker.join(15)
        self.link.close()
        self.ap.close()
        self.mosaic.close()


@pytest.fixture
def udp_rig():
    """A factory of :class:`UdpDaemonRig` (``udp_rig(map_path, **options)``), all closed at teardown."""
    rigs: list[UdpDaemonRig] = []

    def make(map_path, **options) -> UdpDaemonRig:
        rig = UdpDaemonRig(map_path, **options)
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.close()
