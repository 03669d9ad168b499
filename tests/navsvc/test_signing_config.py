"""``[link] signing_key_path`` / ``require_signing``: validated in the config, and a daemon started from a config
file with a key signs what it sends and, with ``require_signing``, ignores unsigned telemetry — over a real
loopback UDP socket against a pymavlink peer that verifies our signatures."""

from __future__ import annotations

import math
import os
import threading

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

import navsvc.service as service
from maps import Mosaic
from navsvc.camera import Frame, FrameFeed
from navsvc.config import config_from_dict, load_config
from navsvc.errors import ConfigError
from navsvc.link import wait_for

from .link_helpers import free_port, recv_type

KEY = bytes(range(101, 133))
AGL_M = 30.0  # a 90 deg HFOV camera 30 m up sees 60 m of the 200 m textured map


def _key_file(tmp_path, mode: int = 0o600):
    path = tmp_path / "mavlink.key"
    path.write_text(KEY.hex() + "\n")
    os.chmod(path, mode)
    return path


def test_require_signing_needs_a_key_and_types_are_checked():
    with pytest.raises(ConfigError, match=r"\[link\]: require_signing = true needs signing_key_path.*got ''"):
        config_from_dict({"link": {"require_signing": True}})
    with pytest.raises(ConfigError, match=r"require_signing must be bool, got 1"):
        config_from_dict({"link": {"require_signing": 1}})
    with pytest.raises(ConfigError, match=r"signing_key_path must be a file path .*got ' k.key'"):
        config_from_dict({"link": {"signing_key_path": " k.key"}})
    cfg = config_from_dict({"link": {"signing_key_path": "k.key", "require_signing": True}})
    assert cfg.link.signing_key_path == "k.key" and cfg.link.require_signing


def test_a_key_file_others_can_read_stops_the_start_naming_the_key(tmp_path):
    path = _key_file(tmp_path, 0o644)
    cfg = config_from_dict({"link": {"signing_key_path": str(path)}})
    with pytest.raises(ConfigError, match=r"\[link\] signing_key_path = .*permissions 0644 are too open.*chmod 600"):
        service.signing_key(cfg)
    missing = config_from_dict({"link": {"signing_key_path": str(tmp_path / "nope.key")}})
    with pytest.raises(ConfigError, match=r"\[link\] signing_key_path = .*nope.key.*cannot read"):
        service.signing_key(missing)
    assert service.signing_key(config_from_dict({})) is None


@pytest.mark.timeout(60)
def test_daemon_from_a_config_signs_and_ignores_unsigned_telemetry(textured_map, tmp_path, monkeypatch):
    port = free_port()
    key_path = _key_file(tmp_path)
    toml = tmp_path / "navsvc.toml"
    toml.write_text(f"""
[map]
path = "{textured_map}"
[camera]
source = "folder:{tmp_path}"
hfov_deg = 90.0
[link]
address = "udpout:127.0.0.1:{port}"
heartbeat_hz = 5.0
signing_key_path = "{key_path}"
require_signing = true
[localizer.options]
window_m_per_px = 0.5
[estimator]
telemetry_wait_s = 0.2
init_fixes = 1
[outputs]
enabled = ["gps_input"]
""")
    cfg = load_config(toml)
    feed = FrameFeed()
    daemons: list = []

    class Recorded(service.NavDaemon):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            daemons.append(self)

    monkeypatch.setattr(service, "open_frame_source", lambda spec, timestamps="read": feed)
    monkeypatch.setattr(service, "NavDaemon", Recorded)
    peer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
    unsigned = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    stats: list = []
    worker = threading.Thread(target=lambda: stats.append(service.run_service(cfg)), daemon=True)
    worker.start()
    with Mosaic(textured_map) as mosaic:
        lat, lon = (float(v) for v in mosaic.center_latlon_deg)
        view = mosaic.crop(lat, lon, 2 * AGL_M, 240).image
    try:
        recv_type(peer, "HEARTBEAT", 5.0)  # mavutil switches to MAVLink 2 on the first packet (a new codec) ...
        # ... then the autopilot verifies signatures and refuses anything unsigned (no allow_unsigned_callback)
        peer.setup_signing(KEY, sign_outgoing=False, allow_unsigned_callback=None, link_id=0)
        hb = recv_type(peer, "HEARTBEAT", 5.0)
        assert hb.get_srcComponent() == 191 and hb.get_signed()
        assert peer.mav.signing.goodsig_count >= 1 and peer.mav.signing.badsig_count == 0
        assert wait_for(lambda: bool(daemons), 5.0)
        daemon = daemons[0]
        link = daemon.connection
        assert link.signing and link.require_signing

        def state(codec, t_us: int) -> list[bytes]:
            return [codec.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                                           mavlink2.MAV_STATE_ACTIVE).pack(codec),
                    codec.attitude_encode(t_us // 1000, 0.0, 0.0, 0.0, 0, 0, 0).pack(codec),
                    codec.gps_raw_int_encode(t_us, 3, int(lat * 1e7), int(lon * 1e7), 0, 100, 100, 0, 0, 10)
                    .pack(codec),
                    codec.global_position_int_encode(t_us // 1000, 0, 0, 250_000, int(AGL_M * 1000), 0, 0, 0, 0)
                    .pack(codec)]

        # unsigned telemetry: dropped and counted, never heard; the frame finds no telemetry and gives no fix
        for data in state(unsigned, 1_000_000):
            peer.write(data)
        assert wait_for(lambda: link.signature_rejects >= 4, 3.0), link.counters()
        assert link.received == 0 and link.autopilot_sysid is None and daemon.telemetry.latest() is None
        assert feed.push(Frame(view, 1_000_000, clock="autopilot", name="unsigned"), wait=True, timeout_s=10)
        assert daemon.stats.no_telemetry == 1 and daemon.stats.fixes_sent == 0
        # the same telemetry signed with the key: used, and the fix reaches the autopilot (signed)
        peer.mav.signing.sign_outgoing = True
        for data in state(peer.mav, 2_000_000):
            peer.write(data)
        assert wait_for(lambda: daemon.telemetry.latest() is not None and link.autopilot_sysid == 1, 3.0)
        assert feed.push(Frame(view, 2_000_000, clock="autopilot", name="signed"), wait=True, timeout_s=10)
        gps = recv_type(peer, "GPS_INPUT", 5.0)
        assert gps.get_signed() and gps.time_usec == 2_000_000 and gps.fix_type == 3
        assert math.hypot(gps.lat / 1e7 - lat, gps.lon / 1e7 - lon) < 1e-5
        assert link.signature_rejects == 4 and peer.mav.signing.badsig_count == 0
    finally:
        feed.close()
        worker.join(15)
        peer.close()
    assert not worker.is_alive() and stats and stats[0].fixes_sent == 1
