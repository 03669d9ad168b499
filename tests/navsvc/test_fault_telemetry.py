"""Telemetry faults: yaw jumps and wrap-around, attitude beyond the nadir limit, height above ground missing,
stale, zero or negative, a non-finite attitude, packets out of order and the autopilot clock jumping backwards.
None of them stops the daemon or produces a fix it cannot stand behind."""

from __future__ import annotations

import math
import time

import pytest

from navsvc.link import wait_for
from navsvc import telemetry as telemetry_mod
from navsvc.telemetry import CLOCK_RESET_BACKSTEP_US, OFFSET_WINDOW_US, TelemetryBuffer

from .fault_rig import udp_rig  # noqa: F401  (fixture)


# -- the buffer on its own ----------------------------------------------------------------------------------------
def _sample(buf: TelemetryBuffer, t_us: int, yaw_deg: float = 10.0, agl_m: float = 50.0) -> None:
    buf.update_attitude(t_us, yaw_deg, 0.0, 0.0)
    buf.update_height(t_us, agl_m, 300.0)


def test_a_packet_out_of_order_is_ignored_and_the_history_kept():
    buf = TelemetryBuffer()
    for t in (1_000_000, 1_100_000, 1_200_000):
        _sample(buf, t)
    buf.update_attitude(1_150_000, 200.0, 0.0, 0.0)  # a late ATTITUDE, 50 ms behind the newest
    assert buf.out_of_order == 1 and buf.clock_resets == 0
    assert buf.latest().t_us == 1_200_000 and buf.latest().yaw_deg == 10.0
    assert buf.at(1_000_000).t_us == 1_000_000  # history intact
    buf.update_height(1_100_000, 60.0, 300.0)  # a late GLOBAL_POSITION_INT too
    assert buf.out_of_order == 2
    buf.update_attitude(1_300_000, 10.0, 0.0, 0.0)
    buf.update_height(1_250_000, 60.0, 300.0)  # older than the newest ATTITUDE but new in its own stream: used
    assert buf.out_of_order == 2 and buf.latest().t_us == 1_250_000 and buf.latest().alt_agl_m == 60.0


def test_the_clock_going_back_is_a_reboot_history_and_offset_start_again():
    buf = TelemetryBuffer()
    _sample(buf, 600_000_000)  # 10 min after boot
    assert abs(buf.local_to_autopilot_us(time.monotonic_ns() // 1000) - 600_000_000) < 100_000
    buf.update_attitude(400_000, 30.0, 0.0, 0.0)  # rebooted: 0.4 s after the new boot
    assert buf.clock_resets == 1
    assert buf.latest() is None  # no sample pairs the new attitude with the height from before the reboot
    assert abs(buf.clock_shift_us - (400_000 - 600_000_000)) < 100_000
    assert abs(buf.local_to_autopilot_us(time.monotonic_ns() // 1000) - 400_000) < 100_000
    buf.update_height(400_000, 20.0, 300.0)
    assert buf.latest().t_us == 400_000 and buf.latest().yaw_deg == 30.0 and buf.latest().alt_agl_m == 20.0
    assert buf.at(600_000_000) is None  # the old clock's samples are gone
    _sample(buf, 3_000_000)
    _sample(buf, 3_000_000 - CLOCK_RESET_BACKSTEP_US // 2)  # half the threshold back: out of order, not a reboot
    assert buf.clock_resets == 1 and buf.out_of_order == 2 and buf.latest().t_us == 3_000_000


def test_an_autopilot_clock_slower_than_ours_keeps_now_close(monkeypatch):
    """A SITL behind real time (or an accelerated replay stalling on slow frames): the autopilot clock advances
    0.5 s for every 1 s of ours. "Now" on the autopilot clock must follow its recent samples, not an offset from a
    minute ago (that one would put "now" 30 s ahead and make the local outputs extrapolate 30 s)."""
    local = {"us": 5_000_000}
    monkeypatch.setattr(telemetry_mod, "local_monotonic_us", lambda: local["us"])
    buf = TelemetryBuffer()
    for i in range(600):  # 60 s of ours at 10 Hz, 30 s of the autopilot's
        local["us"] = 5_000_000 + i * 100_000
        jitter_us = 20_000 if i % 3 else 0  # some packets delayed 20 ms: the minimum rejects them
        local["us"] += jitter_us
        _sample(buf, 1_000_000 + i * 50_000)
        local["us"] -= jitter_us
    newest_ap_us = 1_000_000 + 599 * 50_000
    now_ap_us = buf.local_to_autopilot_us(local["us"])
    assert newest_ap_us <= now_ap_us <= newest_ap_us + OFFSET_WINDOW_US // 2 + 1
    # at one rate the least delayed sample still sets the offset: delayed packets do not move "now"
    buf2 = TelemetryBuffer()
    for i in range(50):
        local["us"] = 5_000_000 + i * 100_000
        jitter_us = 30_000 if i % 2 else 0
        local["us"] += jitter_us
        _sample(buf2, 1_000_000 + i * 100_000)
        local["us"] -= jitter_us
    assert buf2.local_to_autopilot_us(local["us"]) == 1_000_000 + 49 * 100_000


# -- through the daemon ---------------------------------------------------------------------------------------------
@pytest.mark.timeout(60)
def test_yaw_jumps_give_no_wrong_fix_and_yaw_wraps_through_north(textured_map, udp_rig):
    rig = udp_rig(textured_map)
    heading_deg = 350.0
    image = rig.view(rotation_deg=heading_deg)  # the camera's top edge faces 350 deg
    rig.ap.heartbeat()
    # MAVLink ATTITUDE.yaw is in [-pi, pi]: 350 deg arrives as -10 deg
    rig.ap.state(1_000_000, yaw_deg=heading_deg - 360.0, gnss=(rig.lat, rig.lon))
    assert rig.wait_telemetry(1_000_000)
    rig.push(image, 1_000_000, name="heading-350")
    assert wait_for(lambda: len(rig.gps_inputs()) == 1, 3.0)
    assert rig.error_m(rig.gps_inputs()[0]) < 1.0
    for k, wrong_deg in enumerate((80.0, 170.0, 260.0)):  # a compass glitch: yaw jumps, the picture does not
        t = 2_000_000 + 1_000_000 * k
        rig.ap.state(t, yaw_deg=wrong_deg)
        assert rig.wait_telemetry(t)
        rig.push(image, t, name=f"yaw-{wrong_deg:.0f}")
    assert all(rig.error_m(m) < 3.0 for m in rig.gps_inputs() if m.fix_type >= 3)  # never a confident wrong fix
    assert len(rig.gps_inputs()) == 1 and rig.daemon.stats.no_fix == 3
    rig.ap.state(5_000_000, yaw_deg=heading_deg)  # the glitch is over
    assert rig.wait_telemetry(5_000_000)
    rig.push(image, 5_000_000, name="heading-350-again")
    assert wait_for(lambda: len(rig.gps_inputs()) == 2, 3.0)
    # tracking resumes at the right place; after three misses in a row the integrity monitor may hold the first
    # fixes back (fix_type 1) until tight-gate fixes have brought its risk down again (navsvc/integrity.py)
    assert rig.daemon.estimator.last_outcome == "accepted" and rig.error_m(rig.gps_inputs()[-1]) < 1.0
    for k in range(1, 6):
        if rig.gps_inputs()[-1].fix_type == 3:
            break
        t = 5_000_000 + 1_000_000 * k
        rig.ap.state(t, yaw_deg=heading_deg)
        assert rig.wait_telemetry(t)
        rig.push(image, t, name=f"heading-350-{k}")
        assert wait_for(lambda: len(rig.gps_inputs()) == 2 + k, 3.0)
    assert rig.gps_inputs()[-1].fix_type == 3 and rig.error_m(rig.gps_inputs()[-1]) < 1.0


@pytest.mark.timeout(60)
def test_attitude_beyond_the_nadir_limit_sends_nothing(textured_map, udp_rig):
    # the camera is mounted pitched 5 deg; the limit is 15 deg from nadir for vehicle + mount
    rig = udp_rig(textured_map, max_tilt_deg=15.0, camera={"mount_pitch_deg": 5.0})
    rig.start_tracking(1_000_000)
    # (vehicle roll, vehicle pitch, sent): the camera's pitch is the vehicle's + 5
    cases = [(0.0, 12.0, False), (-16.0, 0.0, False), (0.0, -21.0, False), (0.0, 11.0, False),
             (float("nan"), 0.0, False), (10.0, -19.0, True), (-14.0, 9.0, True)]
    sent = 1
    for k, (roll, pitch, ok) in enumerate(cases):
        t = 2_000_000 + 1_000_000 * k
        rig.ap.state(t, roll_deg=roll, pitch_deg=pitch)
        assert rig.wait_telemetry(t)
        rig.push(rig.view(), t, name=f"roll{roll}-pitch{pitch}")
        sent += ok
        assert wait_for(lambda: len(rig.gps_inputs()) == sent, 2.0)
    st = rig.daemon.stats
    assert st.tilted == 4 and st.bad_telemetry == 1 and st.errors == 0 and st.fixes_sent == 3
    assert len(rig.gps_inputs()) == 3


@pytest.mark.timeout(60)
def test_height_above_ground_missing_stale_zero_or_negative_skips_the_frame(textured_map, udp_rig):
    rig = udp_rig(textured_map)
    ap, st = rig.ap, rig.daemon.stats
    ap.heartbeat()
    ap.send(ap.codec.attitude_encode(1000, 0.0, 0.0, 0.0, 0, 0, 0))  # ATTITUDE but never GLOBAL_POSITION_INT
    rig.push(rig.view(), 1_000_000, name="no-height")
    assert st.no_telemetry == 1
    rig.start_tracking(2_000_000)
    for t, agl in ((3_000_000, 0.0), (4_000_000, -12.0)):
        ap.state(t, agl_m=agl)
        assert rig.wait_telemetry(t)
        rig.push(rig.view(), t, name=f"agl{agl}")
    assert st.bad_telemetry == 2
    for t_ms in range(4_500, 7_001, 500):  # GLOBAL_POSITION_INT stops, ATTITUDE goes on for 3 s
        ap.send(ap.codec.attitude_encode(t_ms, 0.0, 0.0, 0.0, 0, 0, 0))
    time.sleep(0.1)
    rig.push(rig.view(), 7_000_000, name="height-3-s-old")
    assert st.no_telemetry == 2
    assert len(rig.gps_inputs()) == 1 and st.errors == 0 and st.fixes_sent == 1 and rig.worker.is_alive()
    ap.state(7_500_000)
    assert rig.wait_telemetry(7_500_000)
    rig.push(rig.view(), 7_500_000, name="height-back")
    assert wait_for(lambda: len(rig.gps_inputs()) == 2, 3.0)


@pytest.mark.timeout(60)
def test_the_autopilot_clock_jumping_back_moves_the_track_onto_the_new_clock(textured_map, udp_rig):
    rig = udp_rig(textured_map)
    rig.start_tracking(30_000_000)
    rig.ap.state(31_000_000)
    assert rig.wait_telemetry(31_000_000)
    rig.push(rig.view(1.0), 31_000_000, name="before")
    assert wait_for(lambda: len(rig.gps_inputs()) == 2, 3.0)
    rig.ap.state(30_950_000, yaw_deg=90.0)  # one late packet (50 ms out of order): ignored
    time.sleep(0.1)
    assert rig.daemon.telemetry.out_of_order == 2 and rig.daemon.telemetry.latest().yaw_deg == 0.0
    rig.ap.state(2_000_000)  # the autopilot restarted (brown-out) and its boot clock reads 2 s
    assert wait_for(lambda: rig.daemon.telemetry.clock_resets == 1, 2.0)
    assert rig.wait_telemetry(2_000_000)
    rig.push(rig.view(2.0), 2_000_000, name="after")
    assert wait_for(lambda: len(rig.gps_inputs()) == 3, 3.0), rig.daemon.stats
    fix = rig.gps_inputs()[-1]
    assert fix.time_usec == 2_000_000 and fix.fix_type == 3 and rig.error_m(fix, de_m=2.0) < 1.0
    assert rig.daemon.stats.clock_resets == 1 and rig.daemon.stats.errors == 0
    assert rig.daemon.estimator.filter.state.t_us == 2_000_000
    assert math.isfinite(fix.vn) and math.isfinite(fix.ve)
