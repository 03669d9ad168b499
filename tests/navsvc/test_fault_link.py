"""Link faults: the autopilot disappears and comes back (with and without a reboot that restarts its boot clock) on
UDP, and a serial device is unplugged and plugged back in (a pty pair; needs the optional pyserial).

The outage is ``NAVSVC_TEST_OUTAGE_S`` seconds (default 3, short enough for CI; set it to e.g. 60 for a soak)."""

from __future__ import annotations

import os
import select
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from navsvc.link import MavlinkConnection, wait_for

from .fault_rig import UdpAutopilot, udp_rig  # noqa: F401  (fixture)

OUTAGE_S = float(os.environ.get("NAVSVC_TEST_OUTAGE_S", "3.0"))
LINK_TIMEOUT_S = 1.0


def _outage_and_return(rig, outage_s: float, reboot: bool) -> None:
    """Track on local-clock frames, lose the autopilot for ``outage_s``, bring it back (rebooted or not) on the same
    port, and check that HEARTBEAT, telemetry and GPS_INPUT resume; a frame during the outage sends nothing."""
    port, daemon, link = rig.ap.port, rig.daemon, rig.link
    boot_s = time.monotonic() - 20.0  # the autopilot has been up for 20 s
    rig.ap.start_stream(boot_s, gnss=(rig.lat, rig.lon))
    assert wait_for(lambda: link.autopilot_sysid == 1 and link.link_alive, 3.0)
    assert wait_for(lambda: daemon.telemetry.latest() is not None, 3.0)
    rig.push(rig.view(), time.monotonic_ns() // 1000, clock="local", name="before")
    assert wait_for(lambda: len(rig.gps_inputs()) == 1, 3.0)
    first = rig.gps_inputs()[0]
    assert first.fix_type == 3 and first.time_usec > 19_000_000

    rig.ap.close()  # the autopilot goes away (its socket too: our datagrams go nowhere)
    t_gone = time.monotonic()
    assert wait_for(lambda: not link.link_alive, LINK_TIMEOUT_S + 1.5)
    if outage_s >= 2.5:  # the newest telemetry is now more than 2 s older than a new frame: nothing is sent
        time.sleep(max(0.0, t_gone + 2.5 - time.monotonic()))
        rig.push(rig.view(), time.monotonic_ns() // 1000, clock="local", name="during")
        assert daemon.stats.no_telemetry == 1 and daemon.stats.fixes_sent == 1
    time.sleep(max(0.0, t_gone + outage_s - time.monotonic()))

    rig.ap = UdpAutopilot(port=port)  # it comes back on the same port
    assert rig.ap.wait_peer(3.0), "our HEARTBEAT did not resume"
    new_boot_s = time.monotonic() - 0.5 if reboot else boot_s  # a reboot restarts the boot clock
    rig.ap.start_stream(new_boot_s)
    assert wait_for(lambda: link.link_alive, 3.0)
    assert link.link_losses == 1 and rig.worker.is_alive()
    assert wait_for(lambda: daemon.telemetry.latest() is not None, 3.0)
    t_frame = time.monotonic_ns() // 1000
    rig.push(rig.view(1.0), t_frame, clock="local", name="after")
    assert wait_for(lambda: len(rig.gps_inputs()) == 1, 3.0), daemon.stats
    fix = rig.gps_inputs()[0]
    assert fix.fix_type == 3 and rig.error_m(fix, de_m=1.0) < 1.0
    expected_us = (t_frame / 1e6 - new_boot_s) * 1e6
    assert abs(fix.time_usec - expected_us) < 0.3e6  # stamped on the autopilot's (new) clock
    assert daemon.stats.clock_resets == (1 if reboot else 0) and daemon.stats.errors == 0


@pytest.mark.timeout(60)
@pytest.mark.parametrize("reboot", [False, True], ids=["same-boot", "rebooted"])
def test_autopilot_disappears_and_returns(textured_map, udp_rig, reboot):
    rig = udp_rig(textured_map, heartbeat_hz=5.0, link_timeout_s=LINK_TIMEOUT_S)
    _outage_and_return(rig, OUTAGE_S, reboot)


# -- serial -------------------------------------------------------------------------------------------------------
def _plug(link_path) -> int:
    """A new pty pair standing in for a USB serial adapter; ``link_path`` (a by-id style symlink) points at it.
    Returns the master fd: the autopilot's end."""
    master, slave = os.openpty()
    tmp = f"{link_path}.new"
    os.symlink(os.ttyname(slave), tmp)
    os.replace(tmp, link_path)
    os.close(slave)  # the device node lives while the master is open
    return master


def _read_types(master: int, codec, timeout_s: float = 2.0) -> set[str]:
    seen, deadline = set(), time.monotonic() + timeout_s
    while time.monotonic() < deadline and "HEARTBEAT" not in seen:
        ready, _, _ = select.select([master], [], [], 0.1)
        if ready:
            seen |= {m.get_type() for m in codec.parse_buffer(os.read(master, 4096)) or []}
    return seen


@pytest.mark.timeout(30)
def test_serial_device_unplugged_and_plugged_back(tmp_path):
    pytest.importorskip("serial", reason="serial links need the optional pyserial (pip install 'navsvc[serial]')")
    link_path = tmp_path / "ttyAutopilot"
    master = _plug(link_path)
    ap = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = mavlink2.MAVLink(None, srcSystem=250, srcComponent=1)
    rx.robust_parsing = True
    link = MavlinkConnection.open(f"serial:{link_path},57600", heartbeat_hz=10.0, timesync_hz=0,
                                  link_timeout_s=0.5)
    got: list = []
    link.add_listener(lambda m: got.append(m.time_boot_ms) if m.get_type() == "ATTITUDE" else None)
    transport = link.transport
    with link:
        assert "HEARTBEAT" in _read_types(master, rx)
        os.write(master, ap.attitude_encode(1000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1).pack(ap))
        assert wait_for(lambda: got == [1000], 2.0)

        os.close(master)  # unplugged
        assert wait_for(lambda: not transport.connected, 2.0)
        assert wait_for(lambda: not link.link_alive, 2.0)
        time.sleep(1.0)  # reopen attempts fail while it is away; they must not spin or pile up
        assert transport.drops == 1 and transport.reopens == 0

        master = _plug(link_path)  # plugged back in (a new device node behind the same path)
        try:
            assert wait_for(lambda: transport.connected, 3.0)
            assert "HEARTBEAT" in _read_types(master, rx)
            os.write(master, ap.attitude_encode(2000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1).pack(ap))
            assert wait_for(lambda: got == [1000, 2000], 2.0)
            assert link.link_alive and transport.reopens == 1 and link.rx_errors == 0
            # nobody reads the autopilot end any more: a write that cannot finish gives up, it never blocks
            t0 = time.monotonic()
            for _ in range(3):
                transport.send(bytes(256 * 1024))
            assert time.monotonic() - t0 < 3 * (transport._write_timeout_s + 0.5) and transport.connected
        finally:
            os.close(master)
