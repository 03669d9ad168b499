"""The peer policy over real loopback sockets: the daemon locks onto its autopilot, a stranger (junk, or valid
MAVLink from another address or system id) gets nothing back and changes nothing, and a junk flood from a stranger
does not slow the positions the autopilot gets."""

from __future__ import annotations

import math
import random
import subprocess
import sys
import time

import pytest

from navsvc.link import MavlinkConnection, mav, wait_for
from navsvc.link.peers import PeerPolicy

from .peer_rig import Stranger, autopilot_clock, peer_rig  # noqa: F401  (fixture)

QUAD, ARDUPILOT = mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA


def _junk(rng: random.Random, n: int) -> list[bytes]:
    out = []
    for _ in range(n):
        data = bytearray(rng.randbytes(rng.randint(1, 280)))
        if rng.random() < 0.5:
            data[0] = 0xFD
        out.append(bytes(data))
    return out


def _hostile(s: Stranger, sysid_msgs_codec=None) -> list:
    """Valid MAVLink a stranger might send: an autopilot HEARTBEAT, telemetry that would turn the vehicle, requests."""
    c = sysid_msgs_codec or s.codec
    return [c.heartbeat_encode(QUAD, ARDUPILOT, 0, 0, mav.MAV_STATE_ACTIVE),
            c.attitude_encode(5_000, 0.0, 0.0, math.radians(90.0), 0, 0, 0),
            c.global_position_int_encode(5_000, 0, 0, 250_000, 90_000, 0, 0, 0, 0),
            c.command_long_encode(1, 191, mav.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0),
            c.ping_encode(123, 7, 0, 0), c.param_request_list_encode(1, 191),
            c.timesync_encode(0, 42)]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("mode", ["udpin", "udpout"])
def test_a_stranger_gets_nothing_back_and_changes_nothing(textured_map, peer_rig, mode):
    rig = peer_rig(textured_map, mode=mode)
    spoofer, other = Stranger(system_id=1), Stranger(system_id=66)  # the autopilot's own id, and another one
    rng = random.Random(17)
    if mode == "udpin":  # before the autopilot: junk and HEARTBEATs that are no autopilot's lock nothing
        other.send(rig.daemon_addr, *_junk(rng, 50),
                   other.codec.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        assert wait_for(lambda: rig.link.transport.datagrams >= 51, 3.0)
        assert not rig.link.gate.locked and rig.link.autopilot_sysid is None
    first = rig.start_tracking(1_000_000)
    assert first.fix_type == 3 and rig.link.autopilot_sysid == 1
    before = rig.link.counters()
    for s in (spoofer, other):
        s.send(rig.daemon_addr, *_junk(rng, 200), *_hostile(s))
    rig.ap.state(2_000_000)  # the autopilot's own telemetry goes on
    assert rig.wait_telemetry(2_000_000)
    rig.push(rig.view(2.0), 2_000_000, name="after-strangers")
    assert wait_for(lambda: len(rig.gps_inputs()) == 2, 3.0)
    fix = rig.gps_inputs()[-1]
    assert fix.fix_type == 3 and rig.error_m(fix, de_m=2.0) < 1.0  # the stranger's yaw / height were never used
    tel = rig.daemon.telemetry.latest()
    assert abs(tel.yaw_deg) < 1e-6 and tel.alt_agl_m == pytest.approx(30.0)
    time.sleep(0.3)  # two HEARTBEAT periods: anything we would send them has gone by now
    assert spoofer.replies() == [] and other.replies() == []
    after = rig.link.counters()
    # the kernel dropped their datagrams (the socket is connected to the autopilot): none reached the parser
    assert after["received"] - before["received"] <= 3  # the autopilot's own ATTITUDE + GLOBAL_POSITION_INT
    assert rig.link.transport.peer == ("127.0.0.1", rig.ap.port)
    assert rig.daemon.stats.foreign_telemetry == 0 and rig.daemon.stats.errors == 0
    assert rig.ap.of("HEARTBEAT") and rig.daemon.companion.commands.commands == {}
    for s in (spoofer, other):
        s.close()


@pytest.mark.timeout(30)
def test_a_configured_autopilot_id_is_the_only_one_that_locks(textured_map, peer_rig):
    rig = peer_rig(textured_map, mode="udpin", link={"autopilot_system_id": 1})
    other = Stranger(system_id=66)
    other.send(rig.daemon_addr, other.codec.heartbeat_encode(QUAD, ARDUPILOT, 0, 0, mav.MAV_STATE_ACTIVE))
    assert wait_for(lambda: rig.link.counters()["unlocked_drops"] >= 1, 3.0)
    assert not rig.link.gate.locked and other.replies() == []
    rig.lock()
    assert rig.link.autopilot_sysid == 1 and rig.link.transport.peer == ("127.0.0.1", rig.ap.port)
    assert wait_for(lambda: len(rig.ap.of("HEARTBEAT")) >= 1, 2.0)
    other.close()


@pytest.mark.timeout(30)
def test_gcs_requests_through_the_autopilot_are_answered_and_their_telemetry_is_not_used(textured_map, peer_rig):
    rig = peer_rig(textured_map, mode="udpin")
    rig.lock()
    from pymavlink.dialects.v20 import common as mavlink2

    gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)  # forwarded by the autopilot: same address
    rig.ap.send(gcs.ping_encode(99, 3, 0, 0), gcs)
    rig.ap.send(gcs.attitude_encode(9_000, 0, 0, 1.0, 0, 0, 0), gcs)  # a GCS sends no telemetry: dropped
    assert wait_for(lambda: any(m.get_type() == "PING" and m.target_system == 255 for m in rig.ap.of("PING")), 3.0)
    assert wait_for(lambda: rig.link.counters()["foreign_messages"] == 1, 3.0)
    assert rig.daemon.telemetry.latest() is None


@pytest.mark.timeout(30)
def test_a_silent_autopilot_is_unlocked_and_relocks_from_a_new_port(textured_map, peer_rig):
    rig = peer_rig(textured_map, mode="udpin", link={"relock_after_s": 0.5})
    rig.lock()
    old_port = rig.ap.port
    rig.ap.close()  # the autopilot (or MAVProxy) restarts on another port
    assert wait_for(lambda: not rig.link.gate.locked, 5.0)
    from .fault_rig import UdpAutopilot

    rig.ap = UdpAutopilot()
    rig.ap.peer = rig.daemon_addr
    rig.lock()
    assert rig.ap.port != old_port and rig.link.transport.peer == ("127.0.0.1", rig.ap.port)
    assert wait_for(lambda: len(rig.ap.of("HEARTBEAT")) >= 1, 2.0)


_FLOOD = """
import os, socket, sys, time
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
target = ("127.0.0.1", int(sys.argv[1]))
junk = [os.urandom(n) for n in (17, 64, 128, 280)] + [b"\\xfd" + os.urandom(40)]
sent, t0 = 0, time.monotonic()
while sent < int(sys.argv[2]):
    for _ in range(500):
        try:
            sock.sendto(junk[sent % len(junk)], target)
        except OSError:
            pass
        sent += 1
    time.sleep(0.002)
print(sent, time.monotonic() - t0)
"""


def _paced_rate(rig, now_us, frames: int, period_s: float, start_index: int) -> float:
    """Push ``frames`` frames ``period_s`` apart; the GPS_INPUT rate (per second) the autopilot saw for them."""
    n0 = len(rig.gps_inputs())
    nxt = time.monotonic()
    for k in range(frames):
        t = now_us()
        rig.ap.state(t)
        assert rig.wait_telemetry(t)
        rig.push(rig.view(0.3 * ((start_index + k) % 20)), t, name=f"f{start_index + k}")
        nxt += period_s
        time.sleep(max(0.0, nxt - time.monotonic()))
    assert wait_for(lambda: len(rig.gps_inputs()) >= n0 + frames, 5.0), (len(rig.gps_inputs()) - n0, frames)
    times = [t for t, m in list(rig.ap.received) if m.get_type() == "GPS_INPUT"][n0:n0 + frames]
    assert all(m.fix_type == 3 for m in rig.gps_inputs()[n0:n0 + frames])
    return (frames - 1) / (times[-1] - times[0])


@pytest.mark.timeout(60)
@pytest.mark.parametrize("mode", ["udpin", "udpout"])
def test_a_junk_flood_from_a_stranger_keeps_the_position_rate(textured_map, peer_rig, mode):
    """20 frames at 5 Hz clean, then 20 during a flood of up to 200,000 junk datagrams from another process."""
    rig = peer_rig(textured_map, mode=mode)
    now_us = autopilot_clock()
    rig.start_tracking(now_us())
    clean = _paced_rate(rig, now_us, 20, 0.2, 0)
    datagrams0 = rig.link.transport.datagrams
    flood = subprocess.Popen([sys.executable, "-c", _FLOOD, str(rig.daemon_addr[1]), "200000"],
                             stdout=subprocess.PIPE, text=True)
    try:
        time.sleep(0.2)
        flooded = _paced_rate(rig, now_us, 20, 0.2, 20)
        still_flooding = flood.poll() is None
    finally:
        flood.kill()
        out, _ = flood.communicate(timeout=10)
    print(f"position rate {clean:.2f}/s clean, {flooded:.2f}/s under the flood ({out.strip()})")
    assert flooded >= 0.9 * clean, f"{flooded:.2f}/s under the flood against {clean:.2f}/s clean"
    assert still_flooding or int(out.split()[0]) == 200_000
    # the flood cost the daemon nothing: the kernel dropped it, our socket read only the autopilot's datagrams
    assert rig.link.transport.datagrams - datagrams0 <= 3 * 20 + 10
    assert rig.daemon.stats.errors == 0


@pytest.mark.timeout(30)
def test_under_signing_a_stranger_without_the_key_cannot_lock_the_daemon():
    key = bytes(range(32))
    from pymavlink.dialects.v20 import common as mavlink2

    link = MavlinkConnection.open("udpin:127.0.0.1:0", heartbeat_hz=5.0, timesync_hz=0, signing_key=key,
                                  require_signing=True, peer_policy=PeerPolicy())
    port = link.transport.local_port
    stranger = Stranger(system_id=1)
    ap = Stranger(system_id=1)
    signed = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    signed.signing.secret_key, signed.signing.sign_outgoing, signed.signing.link_id = key, True, 1
    signed.signing.timestamp = int(time.time() - 1_420_070_400) * 100_000
    with link:
        stranger.send(("127.0.0.1", port), stranger.codec.heartbeat_encode(QUAD, ARDUPILOT, 0, 0, 4))
        assert wait_for(lambda: link.signature_rejects >= 1, 3.0)
        assert not link.gate.locked and stranger.replies() == []
        ap.send(("127.0.0.1", port), signed.heartbeat_encode(QUAD, ARDUPILOT, 0, 0, 4).pack(signed))
        assert wait_for(lambda: link.gate.locked, 3.0)
        assert wait_for(lambda: len(ap.replies()) >= 1, 2.0)
        assert link.transport.peer == ap.sock.getsockname()
        time.sleep(0.3)
        assert stranger.replies() == []
    stranger.close()
    ap.close()
