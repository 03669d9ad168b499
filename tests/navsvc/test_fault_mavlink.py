"""Hostile MAVLink into the running daemon over a real loopback UDP socket: random bytes, truncated packets, bad
CRCs, unknown message ids, telemetry from other system ids and a flood. The daemon keeps running, keeps its
HEARTBEAT and output cadence, and counts what it dropped."""

from __future__ import annotations

import random
import struct
import threading
import time

import pytest

from navsvc.link import wait_for

from .fault_rig import udp_rig  # noqa: F401  (fixture)

HEARTBEAT_HZ = 5.0
RANDOM_DATAGRAMS = 10_000
#: a generous "normal" telemetry rate (messages/s); the flood sends ten times it
NORMAL_RATE_HZ = 50.0
FLOOD_FACTOR = 10
FLOOD_S = 2.0


def _dropped(link) -> int:
    c = link.counters()
    return c["bad_packets"] + c["unknown_messages"] + c["truncated_packets"]


def _max_gap_s(times: list[float], start_s: float, end_s: float) -> float:
    """The longest interval without a message between start_s and end_s."""
    marks = [start_s] + [t for t in times if start_s <= t <= end_s] + [end_s]
    return max(b - a for a, b in zip(marks, marks[1:]))


@pytest.mark.timeout(60)
def test_10000_random_datagrams_are_dropped_and_counted_while_heartbeat_and_fixes_go_on(textured_map, udp_rig):
    rig = udp_rig(textured_map, heartbeat_hz=HEARTBEAT_HZ)
    rig.start_tracking(1_000_000)
    link, rng = rig.link, random.Random(20240609)
    datagrams0, received0, dropped0 = link.transport.datagrams, link.received, _dropped(link)
    t0 = time.monotonic()
    for batch in range(RANDOM_DATAGRAMS // 100):
        for _ in range(100):
            data = bytearray(rng.randbytes(rng.randint(1, 280)))
            if rng.random() < 0.5:  # half of them start like a MAVLink 2 (or 1) packet, so the parser bites
                data[0] = 0xFD if rng.random() < 0.8 else 0xFE
            rig.ap.send_raw(bytes(data))
        # paced so that the kernel's receive buffer never overflows: every datagram reaches the daemon
        assert wait_for(lambda: link.transport.datagrams >= datagrams0 + 100 * (batch + 1), 10.0)
    t1 = time.monotonic()
    # every one of this (seeded) junk's datagrams ends up in at least one drop counter
    assert wait_for(lambda: _dropped(link) - dropped0 >= RANDOM_DATAGRAMS, 5.0), link.counters()
    # nothing of the junk was taken for a message (a random 16-bit CRC match is possible, not expected)
    assert link.received - received0 <= 2, link.counters()
    assert link.rx_errors == 0 and rig.worker.is_alive()
    hb = rig.ap.times_of("HEARTBEAT", t0)
    assert _max_gap_s(hb, t0, t1) < 5.0 / HEARTBEAT_HZ, f"HEARTBEAT gap during {t1 - t0:.1f} s of junk"
    assert len([t for t in hb if t <= t1]) >= 0.5 * HEARTBEAT_HZ * (t1 - t0) - 1
    # and the next frame is localized as before
    rig.ap.state(2_000_000)
    assert rig.wait_telemetry(2_000_000)
    rig.push(rig.view(2.0), 2_000_000, name="after-junk")
    assert wait_for(lambda: len(rig.gps_inputs()) == 2, 3.0)
    fix = rig.gps_inputs()[-1]
    assert fix.fix_type == 3 and fix.time_usec == 2_000_000 and rig.error_m(fix, de_m=2.0) < 1.0
    assert rig.daemon.stats.errors == 0


@pytest.mark.timeout(30)
def test_truncated_bad_crc_and_unknown_id_packets_are_counted_and_never_swallow_the_next(textured_map, udp_rig):
    """... while a packet split across two datagrams (a transparent serial-to-UDP bridge) still arrives."""
    rig = udp_rig(textured_map, heartbeat_hz=HEARTBEAT_HZ)
    rig.start_tracking(1_000_000)
    link, ap = rig.link, rig.ap
    got: list = []
    link.add_listener(lambda m: got.append(m.time_boot_ms) if m.get_type() == "ATTITUDE" else None)

    def attitude(t_ms: int) -> bytes:
        return ap.codec.attitude_encode(t_ms, 0.0, 0.0, 0.0, 0.01, 0.02, 0.03).pack(ap.codec)  # 40 bytes

    def then_good(bad: bytes, t_ms: int) -> None:
        ap.send_raw(bad)
        ap.send_raw(attitude(t_ms))
        assert wait_for(lambda: t_ms in got, 2.0), f"the packet after {bad[:12].hex()} was lost"

    before = link.counters()
    then_good(attitude(1100)[:25], 1200)  # truncated: the datagram ends inside the packet
    bad_crc = bytearray(attitude(1300))
    bad_crc[-1] ^= 0xFF
    then_good(bytes(bad_crc), 1400)
    unknown = bytearray(attitude(1500))
    unknown[7:10] = struct.pack("<I", 0xABCDE)[:3]  # message id 703710: not in the dialect
    then_good(bytes(unknown), 1600)
    then_good(b"\x00not mavlink at all\xff", 1700)
    split = attitude(1800)
    ap.send_raw(split[:17])
    ap.send_raw(split[17:])
    assert wait_for(lambda: 1800 in got, 2.0), "a packet split across datagrams was lost"
    after = link.counters()
    assert after["truncated_packets"] - before["truncated_packets"] == 1
    assert after["unknown_messages"] - before["unknown_messages"] == 1
    assert after["bad_packets"] - before["bad_packets"] == 2  # the bad CRC and the bad prefix
    assert got == [1200, 1400, 1600, 1700, 1800]  # the broken ones were never delivered
    assert rig.worker.is_alive() and link.rx_errors == 0


@pytest.mark.timeout(30)
def test_telemetry_from_other_system_ids_is_ignored_once_the_autopilot_is_known(textured_map, udp_rig):
    from pymavlink.dialects.v20 import common as mavlink2

    rig = udp_rig(textured_map, heartbeat_hz=HEARTBEAT_HZ)
    rig.start_tracking(1_000_000)  # the autopilot (system 1) sent a HEARTBEAT
    assert rig.link.autopilot_sysid == 1
    other = mavlink2.MAVLink(None, srcSystem=42, srcComponent=1)
    rig.ap.heartbeat(codec=other)  # another vehicle on the same network
    far = rig.latlon(80.0, 80.0)
    rig.ap.state(1_500_000, yaw_deg=90.0, roll_deg=40.0, agl_m=5.0, gnss=far, codec=other)  # ATT, GPS, GPI
    rig.ap.send(other.gps_global_origin_encode(int(far[0] * 1e7), int(far[1] * 1e7), 0, 0), other)
    rig.ap.send(other.system_time_encode(1_000_000_000_000_000, 1_500), other)
    assert wait_for(lambda: rig.daemon.stats.foreign_telemetry == 5, 2.0), rig.daemon.stats
    tel = rig.daemon.telemetry.latest()
    assert tel.t_us == 1_000_000 and tel.yaw_deg == 0.0 and tel.roll_deg == 0.0 and tel.alt_agl_m == 30.0
    assert rig.link.autopilot_sysid == 1 and rig.daemon._unix_offset_us is None
    rig.ap.state(2_000_000)
    assert rig.wait_telemetry(2_000_000)
    rig.push(rig.view(1.0), 2_000_000)
    assert wait_for(lambda: len(rig.gps_inputs()) == 2, 3.0)
    assert rig.error_m(rig.gps_inputs()[-1], de_m=1.0) < 1.0


@pytest.mark.timeout(40)
def test_a_telemetry_flood_at_10x_the_normal_rate_keeps_heartbeat_and_output_cadence(textured_map, udp_rig):
    propagate_hz = 10.0
    rig = udp_rig(textured_map, heartbeat_hz=HEARTBEAT_HZ, outputs=("gps_input", "odometry"),
                  propagate_hz=propagate_hz)
    boot_s = time.monotonic() - 1.0  # the autopilot clock reads 1 s now

    def ap_us() -> int:
        return int((time.monotonic() - boot_s) * 1e6)

    rig.start_tracking(ap_us())
    stop, sent = threading.Event(), [0]

    def flood() -> None:  # ATTITUDE + GLOBAL_POSITION_INT pairs at FLOOD_FACTOR x NORMAL_RATE_HZ messages/s
        period = 2.0 / (FLOOD_FACTOR * NORMAL_RATE_HZ)
        nxt = time.monotonic()
        while not stop.is_set():
            rig.ap.state(ap_us())
            sent[0] += 2
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))

    received0 = rig.link.received
    t0 = time.monotonic()
    th = threading.Thread(target=flood, daemon=True)
    th.start()
    frames = 0
    try:
        while time.monotonic() - t0 < FLOOD_S:
            rig.push(rig.view(0.5 * frames), ap_us(), name=f"flood{frames}")
            frames += 1
            time.sleep(0.2)
    finally:
        stop.set()
        th.join(2.0)
    t1 = time.monotonic()
    rate = sent[0] / (t1 - t0)
    assert rate >= 0.8 * FLOOD_FACTOR * NORMAL_RATE_HZ, f"the test only flooded {rate:.0f} messages/s"
    assert wait_for(lambda: rig.link.received - received0 >= sent[0], 3.0)  # all read, none lost
    assert wait_for(lambda: len(rig.gps_inputs()) == frames + 1, 3.0)  # a GPS_INPUT for every frame
    assert all(m.fix_type == 3 for m in rig.gps_inputs())
    hb = rig.ap.times_of("HEARTBEAT", t0)
    assert _max_gap_s(hb, t0, t1) < 3.0 / HEARTBEAT_HZ
    odo = rig.ap.times_of("ODOMETRY", t0)
    assert len([t for t in odo if t <= t1]) >= 0.6 * propagate_hz * (t1 - t0)
    assert _max_gap_s(odo, t0, t1) < 5.0 / propagate_hz
    assert rig.daemon.stats.errors == 0 and rig.daemon.stats.stale == 0
