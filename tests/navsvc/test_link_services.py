"""The MAVLink services of the daemon over a real loopback socket with a pymavlink autopilot: one COMMAND_ACK per
command addressed to it, REQUEST_MESSAGE, PING, the PARAM protocol (NAV_OUT_ENABLE switches the outputs), HEARTBEAT
system_status following the track; and the STATUSTEXT pacing policy."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from navsvc.companion import PARAM_DOCS
from navsvc.link import mav, wait_for
from navsvc.link.commands import sw_version
from navsvc.outputs.status_limit import StatusTextLimiter

from .peer_rig import peer_rig  # noqa: F401  (fixture)

ACCEPTED, DENIED, UNSUPPORTED = mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_DENIED, mav.MAV_RESULT_UNSUPPORTED


def _long(codec, command: int, param1: float = 0.0, target=(1, 191)):
    return codec.command_long_encode(target[0], target[1], command, 0, param1, 0, 0, 0, 0, 0, 0)


def _acks(rig) -> list:
    return rig.ap.of("COMMAND_ACK")


@pytest.mark.timeout(60)
def test_every_command_addressed_to_navsvc_gets_exactly_one_ack(textured_map, peer_rig):
    rig = peer_rig(textured_map, mode="udpin")
    rig.lock()
    ap, gcs = rig.ap.codec, mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    cases = [  # (codec, message, command, expected result, message expected after the ACK)
        (ap, _long(ap, 512, 0), 512, ACCEPTED, "HEARTBEAT"),
        (ap, _long(ap, 512, 148), 512, ACCEPTED, "AUTOPILOT_VERSION"),
        (ap, _long(ap, 512, 232), 512, DENIED, None),  # GPS_INPUT: a stream, never replayed on request
        (ap, _long(ap, 512, 0.5), 512, DENIED, None),
        (gcs, _long(gcs, 520, 1), 520, ACCEPTED, "AUTOPILOT_VERSION"),
        (gcs, _long(gcs, 246, 1), 246, UNSUPPORTED, None),  # reboot: never from MAVLink
        (ap, _long(ap, 511, 33), 511, UNSUPPORTED, None),
        (ap, _long(ap, 400, 1), 400, UNSUPPORTED, None),
        (gcs, gcs.command_int_encode(1, 191, 0, 512, 0, 0, 148, 0, 0, 0, 0, 0, 0), 512, ACCEPTED,
         "AUTOPILOT_VERSION"),
        (gcs, gcs.command_int_encode(1, 191, 0, 31000, 0, 0, 0, 0, 0, 0, 0, 0, 0), 31000, UNSUPPORTED, None),
        (gcs, _long(gcs, 520, 1, target=(0, 0)), 520, ACCEPTED, "AUTOPILOT_VERSION"),  # broadcast, supported
    ]
    for k, (codec, msg, command, result, follow) in enumerate(cases):
        n_follow = len(rig.ap.of(follow)) if follow else 0
        rig.ap.send(msg, codec)
        assert wait_for(lambda: len(_acks(rig)) == k + 1, 3.0), f"case {k}: no COMMAND_ACK"
        ack = _acks(rig)[-1]
        assert (ack.command, ack.result) == (command, result), f"case {k}"
        assert (ack.target_system, ack.target_component) == (codec.srcSystem, codec.srcComponent)
        if follow:
            assert wait_for(lambda: len(rig.ap.of(follow)) > n_follow, 2.0), f"case {k}: no {follow}"
    version = rig.ap.of("AUTOPILOT_VERSION")[-1]
    assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert version.flight_sw_version == sw_version(rig.daemon.companion.commands.version)
    # not for us: another component, another system, an unsupported broadcast -> no ACK at all
    for msg in (_long(ap, 512, 0, target=(1, 1)), _long(ap, 512, 0, target=(7, 191)), _long(ap, 246, 1, (1, 0))):
        rig.ap.send(msg)
    rig.ap.send(ap.ping_encode(1, 1, 0, 0))  # a marker: once its answer is here, the three above were handled
    assert wait_for(lambda: len(rig.ap.of("PING")) == 1, 3.0)
    assert len(_acks(rig)) == len(cases)


def test_software_version_bytes():
    assert sw_version("0.1.0") == (0 << 24) | (1 << 16) | (0 << 8) | 255
    assert sw_version("1.2.3+cu126") == 0x010203FF and sw_version("x") == 0xFF


@pytest.mark.timeout(30)
def test_ping_round_trip(textured_map, peer_rig):
    rig = peer_rig(textured_map, mode="udpout")
    rig.lock()
    gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    rig.ap.send(gcs.ping_encode(1_234_567, 42, 0, 0), gcs)
    assert wait_for(lambda: len(rig.ap.of("PING")) == 1, 3.0)
    p = rig.ap.of("PING")[0]
    assert (p.time_usec, p.seq, p.target_system, p.target_component) == (1_234_567, 42, 255, 190)
    assert (p.get_srcSystem(), p.get_srcComponent()) == (1, 191)
    rig.ap.send(gcs.ping_encode(1, 43, 1, 191), gcs)  # an answer to a ping of ours: not answered again
    rig.ap.send(gcs.ping_encode(2, 44, 0, 0), gcs)
    assert wait_for(lambda: len(rig.ap.of("PING")) == 2, 3.0)
    assert rig.ap.of("PING")[1].seq == 44


def _param_values(rig, name: str | None = None) -> list:
    vals = rig.ap.of("PARAM_VALUE")
    return [v for v in vals if name is None or v.param_id == name]


@pytest.mark.timeout(60)
def test_param_list_read_set_and_the_output_switch(textured_map, peer_rig):
    rig = peer_rig(textured_map, mode="udpin")
    rig.start_tracking(1_000_000)
    c = rig.ap.codec
    rig.ap.send(c.param_request_list_encode(1, 191))
    assert wait_for(lambda: len(_param_values(rig)) == len(PARAM_DOCS), 3.0)
    listed = _param_values(rig)
    assert [v.param_index for v in listed] == list(range(len(PARAM_DOCS)))
    assert {v.param_id for v in listed} == set(PARAM_DOCS) and {v.param_count for v in listed} == {len(PARAM_DOCS)}
    assert all(v.param_type == mav.MAV_PARAM_TYPE_REAL32 for v in listed)
    by_name = {v.param_id: v.param_value for v in listed}
    assert by_name["NAV_OUT_ENABLE"] == 1.0 and by_name["NAV_STATE"] == 1.0  # TRACKING
    assert by_name["NAV_WIN_MAX_M"] == pytest.approx(rig.daemon.estimator.bounds.hi_m)

    def ask(msg, name: str, count: int) -> float:
        rig.ap.send(msg)
        assert wait_for(lambda: len(_param_values(rig, name)) == count, 3.0), name
        return _param_values(rig, name)[-1].param_value

    assert ask(c.param_request_read_encode(1, 191, b"NAV_WIN_MIN_M", -1), "NAV_WIN_MIN_M", 2) == \
        pytest.approx(rig.daemon.estimator.bounds.lo_m)
    assert ask(c.param_request_read_encode(1, 191, b"", 0), "NAV_OUT_ENABLE", 2) == 1.0  # by index
    # read-only and out of range: refused, the answer carries the unchanged value
    assert ask(c.param_set_encode(1, 191, b"NAV_WIN_MIN_M", 5.0, mav.MAV_PARAM_TYPE_REAL32), "NAV_WIN_MIN_M", 3) \
        == pytest.approx(rig.daemon.estimator.bounds.lo_m)
    assert ask(c.param_set_encode(1, 191, b"NAV_OUT_ENABLE", 5.0, mav.MAV_PARAM_TYPE_REAL32), "NAV_OUT_ENABLE", 3) \
        == 1.0
    assert rig.daemon.companion.params.param_refused == 2
    # switched off: the next frame is localized but nothing is published
    assert ask(c.param_set_encode(1, 191, b"NAV_OUT_ENABLE", 0.0, mav.MAV_PARAM_TYPE_REAL32), "NAV_OUT_ENABLE", 4) \
        == 0.0
    rig.ap.state(2_000_000)
    assert rig.wait_telemetry(2_000_000)
    rig.push(rig.view(1.0), 2_000_000, name="off")
    assert rig.daemon.stats.switched_off == 1 and len(rig.gps_inputs()) == 1
    assert ask(c.param_set_encode(1, 191, b"NAV_OUT_ENABLE", 1.0, mav.MAV_PARAM_TYPE_REAL32), "NAV_OUT_ENABLE", 5) \
        == 1.0
    rig.ap.state(3_000_000)
    assert rig.wait_telemetry(3_000_000)
    rig.push(rig.view(2.0), 3_000_000, name="on")
    assert wait_for(lambda: len(rig.gps_inputs()) == 2, 3.0)
    # unknown names are not answered, a settable float takes its value
    assert ask(c.param_set_encode(1, 191, b"NAV_STXT_MIN_S", 2.5, mav.MAV_PARAM_TYPE_REAL32), "NAV_STXT_MIN_S", 2) \
        == 2.5
    rig.ap.send(c.param_request_read_encode(1, 191, b"NO_SUCH_PARAM", -1))
    rig.ap.send(c.param_request_read_encode(1, 191, b"NAV_STATE", -1))
    assert wait_for(lambda: len(_param_values(rig, "NAV_STATE")) == 2, 3.0)
    assert not _param_values(rig, "NO_SUCH_PARAM") and rig.daemon.companion.limiter.min_interval_s == 2.5


@pytest.mark.timeout(60)
def test_heartbeat_status_follows_the_track(textured_map, peer_rig):
    rig = peer_rig(textured_map, mode="udpin", heartbeat_hz=10.0, degrade_after=1, lost_after=2)
    rig.lock()

    def status_now() -> int:
        n = len(rig.ap.of("HEARTBEAT"))
        assert wait_for(lambda: len(rig.ap.of("HEARTBEAT")) >= n + 2, 2.0)
        return rig.ap.of("HEARTBEAT")[-1].system_status

    assert status_now() == mav.MAV_STATE_STANDBY  # no position yet
    rig.start_tracking(1_000_000)
    assert status_now() == mav.MAV_STATE_ACTIVE
    flat = np.full((240, 240, 3), 128, np.uint8)  # nothing to match: no fix
    for k in range(3):
        t = 2_000_000 + 1_000_000 * k
        rig.ap.state(t)
        assert rig.wait_telemetry(t)
        rig.push(flat, t, name=f"flat{k}")
    assert str(rig.daemon.estimator.state) == "LOST"
    assert status_now() == mav.MAV_STATE_CRITICAL


# -- STATUSTEXT pacing ---------------------------------------------------------------------------------------------
def test_statustext_pacing_interval_duplicates_and_the_pending_text():
    lim = StatusTextLimiter(min_interval_s=1.0, repeat_s=30.0)
    assert lim.offer("acquired", 0.0).text == "acquired"
    assert lim.offer("degraded", 0.2, warning=True) is None  # inside the interval: pending
    assert lim.poll(0.5) is None
    item = lim.poll(1.0)
    assert item is not None and item.text == "degraded" and item.warning
    assert lim.offer("acquired", 1.1) is None  # a repeat within 30 s
    assert lim.offer("lost", 1.5) is None  # pending
    assert lim.offer("lost", 1.7) is None  # the same again: still the one pending
    assert lim.poll(2.1).text == "lost"
    assert lim.offer("lost", 2.2) is None and lim.offer("degraded", 3.5, warning=True) is None  # repeats
    assert lim.offer("acquired", 40.0).text == "acquired"  # 30 s later a repeat goes out again
    assert (lim.sent, lim.poll(100.0)) == (4, None)


def test_a_flapping_track_sends_a_handful_not_one_per_flap():
    lim = StatusTextLimiter(min_interval_s=1.0, repeat_s=30.0)
    sent = []
    for k in range(220):  # 22 s of a track flapping at 10 Hz, as in the issue (26 STATUSTEXT in 22 s)
        t = 0.1 * k
        for item in (lim.offer("acquired" if k % 2 else "degraded", t), lim.poll(t)):
            if item is not None:
                sent.append(item.text)
    assert sent == ["degraded", "acquired"]


def test_the_flip_back_to_the_last_text_cancels_the_pending_one():
    lim = StatusTextLimiter(min_interval_s=1.0, repeat_s=30.0)
    lim.offer("acquired", 0.0)
    assert lim.offer("degraded", 0.1) is None and lim.offer("acquired", 0.2) is None
    assert lim.poll(5.0) is None  # the track is back where the pilot last saw it
