"""Link features over real loopback sockets against a pymavlink peer: heartbeat, autopilot detection, TIMESYNC,
MAVLink 2 signing, link liveness and TCP reconnection."""

from __future__ import annotations

import base64
import hashlib
import socket
import time

import pytest
from pymavlink import mavutil

from navsvc.errors import LinkError
from navsvc.link import MavlinkConnection, open_transport, parse_signing_key, passphrase_to_key, wait_for
from navsvc.link.timesync import ClockSync

from .link_helpers import free_port, recv_type

KEY = bytes(range(1, 33))
mavlink = mavutil.mavlink


@pytest.fixture
def peer():
    port = free_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
    yield port, conn
    conn.close()


def test_heartbeat_rate_and_fields(peer):
    port, conn = peer
    with MavlinkConnection.open(f"udpout:127.0.0.1:{port}", system_id=9, heartbeat_hz=5.0, timesync_hz=0):
        recv_type(conn, "HEARTBEAT")
        t0, n, last = time.monotonic(), 0, None
        while time.monotonic() - t0 < 2.0:
            m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
            if m is not None:
                n, last = n + 1, m
    assert 8 <= n <= 12, f"{n} heartbeats in 2 s at 5 Hz"
    assert last.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER and last.autopilot == mavlink.MAV_AUTOPILOT_INVALID
    assert last.system_status == mavlink.MAV_STATE_ACTIVE and last.mavlink_version == 3
    assert last.get_srcSystem() == 9 and last.get_srcComponent() == 191


@pytest.mark.parametrize("autopilot, flavour", [(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, "ardupilot"),
                                                (mavlink.MAV_AUTOPILOT_PX4, "px4")])
def test_autopilot_flavour_from_heartbeat(peer, autopilot, flavour):
    port, conn = peer
    with MavlinkConnection.open(f"udpout:127.0.0.1:{port}", system_id=0, heartbeat_hz=5.0) as link:
        recv_type(conn, "HEARTBEAT")
        assert link.autopilot_flavour is None and not link.link_alive
        conn.mav.srcSystem = 1
        conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # a GCS: ignored
        for _ in range(40):
            conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, autopilot, 0, 0, mavlink.MAV_STATE_STANDBY)
            if wait_for(lambda: link.autopilot_flavour is not None, 0.05):
                break
        assert link.autopilot_flavour == flavour
        assert link.autopilot_sysid == 1 and link.system_id == 1 and link.link_alive


def test_timesync_request_is_answered(peer):
    port, conn = peer
    with MavlinkConnection.open(f"udpout:127.0.0.1:{port}", heartbeat_hz=5.0, timesync_hz=0) as link:
        recv_type(conn, "HEARTBEAT")  # the peer now knows our address
        before = time.monotonic_ns()
        conn.mav.timesync_send(0, 123_456_789)
        ans = recv_type(conn, "TIMESYNC", predicate=lambda m: m.ts1 == 123_456_789)
    assert ans.tc1 >= before and ans.tc1 <= time.monotonic_ns()  # our monotonic time in ns
    assert link.timesync_answered == 1


def test_timesync_answers_give_the_autopilot_offset(peer):
    port, conn = peer
    ap_minus_local_ns = -7_000_000_000  # the "autopilot" clock runs 7 s behind ours
    with MavlinkConnection.open(f"udpout:127.0.0.1:{port}", heartbeat_hz=10.0, timesync_hz=10.0) as link:
        deadline = time.monotonic() + 4.0
        while time.monotonic() < deadline and link.clock.timesync_answers < 3:
            m = conn.recv_match(type="TIMESYNC", blocking=True, timeout=0.2)
            if m is not None and m.tc1 == 0:
                conn.mav.timesync_send(time.monotonic_ns() + ap_minus_local_ns, m.ts1)
        assert link.clock.synced and link.clock.timesync_answers >= 3
        off = link.clock.offset_us  # local - autopilot
        assert off == pytest.approx(7_000_000, abs=20_000)
        t_ap = 1_000_000
        assert link.clock.local_to_autopilot_us(link.clock.autopilot_to_local_us(t_ap)) == t_ap


def test_clock_sync_passive_offset_and_system_time():
    clock = ClockSync()
    assert clock.offset_us is None and clock.autopilot_to_local_us(0) is None
    codec = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    for delay, t_ms in ((3000, 1000), (500, 1100), (1200, 1200)):  # receipt delays in us
        msg = codec.attitude_encode(t_ms, 0, 0, 0, 0, 0, 0)
        clock.on_message(msg, local_us=50_000_000 + t_ms * 1000 + delay)
    assert clock.offset_us == 50_000_500  # the least-delayed message bounds it best
    st = codec.system_time_encode(1_700_000_000_000_000, 2000)
    clock.on_message(st, local_us=60_000_000)
    assert clock.has_system_time and clock.unix_time_us(local_us=61_000_000) == 1_700_000_001_000_000


def test_signing_key_file_formats(tmp_path):
    assert parse_signing_key(KEY) == KEY
    assert parse_signing_key(KEY.hex().encode() + b"\n") == KEY
    assert parse_signing_key(base64.b64encode(KEY)) == KEY
    assert parse_signing_key(b"hex:" + KEY.hex().encode()) == KEY
    phrase = b"correct horse battery staple"
    assert parse_signing_key(phrase + b"\n") == hashlib.sha256(phrase).digest()
    assert passphrase_to_key("abc") == hashlib.sha256(b"abc").digest()
    with pytest.raises(LinkError, match="32 bytes"):
        parse_signing_key(b"\x00\xff" * 5)
    with pytest.raises(LinkError, match="hex"):
        parse_signing_key(b"hex:abcd")
    from navsvc.link import load_signing_key

    (tmp_path / "k").write_bytes(KEY)
    (tmp_path / "k").chmod(0o600)  # a key file others can read is refused (tests/navsvc/test_security.py)
    assert load_signing_key(tmp_path / "k") == KEY
    with pytest.raises(LinkError, match="cannot read"):
        load_signing_key(tmp_path / "missing")


def test_our_signed_messages_verify_at_a_signing_peer(peer):
    port, conn = peer
    conn.setup_signing(KEY, sign_outgoing=False, allow_unsigned_callback=None)  # unsigned would be refused
    with MavlinkConnection.open(f"udpout:127.0.0.1:{port}", system_id=5, heartbeat_hz=0,
                                signing_key=KEY, signing_link_id=3) as link:
        link.send(link.codec.named_value_float_encode(1, b"probe", 1.0))
        m = recv_type(conn, "NAMED_VALUE_FLOAT")
    assert m.get_signed() and m.get_srcSystem() == 5
    assert conn.mav.signing.goodsig_count >= 1 and conn.mav.signing.badsig_count == 0


def test_a_peer_with_another_key_refuses_our_messages(peer):
    port, conn = peer
    conn.setup_signing(bytes(32), sign_outgoing=False)
    with MavlinkConnection.open(f"udpout:127.0.0.1:{port}", heartbeat_hz=0, signing_key=KEY) as link:
        for _ in range(3):
            link.send(link.codec.named_value_float_encode(1, b"probe", 1.0))
        assert conn.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=0.5) is None
    assert conn.mav.signing.badsig_count >= 1


def test_require_signing_refuses_unsigned_and_accepts_signed():
    link = MavlinkConnection.open("udpin:127.0.0.1:0", heartbeat_hz=0, signing_key=KEY, require_signing=True)
    got = []
    link.add_listener(got.append)
    port = link.transport.local_port
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    try:
        with link:
            for _ in range(3):
                gcs.mav.named_value_float_send(1, b"unsigned", 1.0)
            assert wait_for(lambda: link.signature_rejects >= 3, 2.0)
            assert not any(m.get_type() == "NAMED_VALUE_FLOAT" for m in got)
            assert link.bad_packets == 0 and not link.link_alive  # a refused message is not "heard"
            gcs.setup_signing(KEY, sign_outgoing=True)
            gcs.mav.named_value_float_send(2, b"signed", 2.0)
            assert wait_for(lambda: any(m.get_type() == "NAMED_VALUE_FLOAT" for m in got), 2.0)
    finally:
        gcs.close()
    accepted = [m for m in got if m.get_type() == "NAMED_VALUE_FLOAT"]
    assert len(accepted) == 1 and accepted[0].name == "signed" and accepted[0].get_signed()
    assert link.signature_rejects == 3


def test_require_signing_needs_a_key():
    with pytest.raises(LinkError, match="key"):
        MavlinkConnection.open("udpin:127.0.0.1:0", require_signing=True)


def _serve(port: int) -> socket.socket:
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", port))
    srv.listen(1)
    srv.settimeout(3.0)
    return srv


def _heartbeats_from(sock: socket.socket, codec, timeout_s: float = 2.0) -> int:
    sock.settimeout(0.1)
    n, deadline = 0, time.monotonic() + timeout_s
    while time.monotonic() < deadline and n == 0:
        try:
            data = sock.recv(4096)
        except socket.timeout:
            continue
        n += sum(1 for m in codec.parse_buffer(data) or [] if m.get_type() == "HEARTBEAT")
    return n


def test_tcp_link_reconnects_after_the_server_goes_away():
    port = free_port(socket.SOCK_STREAM)
    ap = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = mavlink.MAVLink(None, srcSystem=250, srcComponent=1)
    srv = _serve(port)
    transport = open_transport(f"tcp:127.0.0.1:{port}")
    transport._backoff_max_s = 0.3  # type: ignore[attr-defined]  # keep the test short
    link = MavlinkConnection(transport, heartbeat_hz=10.0, timesync_hz=0, link_timeout_s=0.5)
    got = []
    link.add_listener(got.append)
    with link:
        conn, _ = srv.accept()
        conn.sendall(ap.heartbeat_encode(2, 3, 0, 0, 4).pack(ap))
        assert wait_for(lambda: len(got) == 1, 2.0) and link.link_alive
        assert _heartbeats_from(conn, rx) > 0
        conn.close()
        srv.close()  # the autopilot end goes away
        assert wait_for(lambda: not transport.connected, 2.0)
        assert wait_for(lambda: not link.link_alive, 2.0)
        time.sleep(0.5)  # a few refused reconnects with backoff
        srv = _serve(port)  # it comes back on the same port
        try:
            conn, _ = srv.accept()
            conn.sendall(ap.heartbeat_encode(2, 3, 0, 0, 4).pack(ap))
            assert wait_for(lambda: len(got) == 2, 2.0) and link.link_alive
            assert _heartbeats_from(conn, rx) > 0  # our output resumed
            conn.close()
        finally:
            srv.close()
    assert transport.connects == 2 and transport.drops >= 1 and link.link_losses >= 1


def test_udp_link_keeps_going_when_the_peer_is_absent():
    port = free_port()
    with MavlinkConnection.open(f"udpout:127.0.0.1:{port}", heartbeat_hz=20.0) as link:
        time.sleep(0.3)  # heartbeats into nothing (ICMP port unreachable) must not break the link
        peer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
        try:
            hb = recv_type(peer, "HEARTBEAT")
        finally:
            peer.close()
    assert hb.get_srcComponent() == 191 and link.bad_packets == 0
