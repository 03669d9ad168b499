"""The autopilot emulator's acceptance rules, one hand-built message at a time over a real loopback UDP socket
(navsvc's MavlinkConnection as the sender), for both flavours."""

from __future__ import annotations

import math
from contextlib import contextmanager

import pytest

from navsvc.link import MavlinkConnection, mav
from sim.acceptance import RateTracker, Verdict
from sim.autopilot import AutopilotEmulator, ned_to_latlon
from sim.errors import EmulatorError

LAT, LON = 42.8, -76.9
NAN21 = [0.0] * 21
PREARM = {"EMU_PREARM_GPS_CHECKS": 1}


def real_gnss(emu, t_us=1_000_000):
    """The vehicle's own receiver has a fix at ``t_us`` (then it is denied): GPS_RAW_INT streamed by the emulator."""
    emu.send_state(t_us, 0.0, 50.0, 200.0, (LAT, LON))


@contextmanager
def emulator_and_sender(flavour="ardupilot", params=None, sender_sysid=1, emu_sysid=1):
    with AutopilotEmulator("udpin:127.0.0.1:0", system_id=emu_sysid, flavour=flavour, params=params) as emu:
        link = MavlinkConnection.open(f"udpout:127.0.0.1:{emu.port}", system_id=sender_sysid, component_id=191,
                                      heartbeat_hz=0)
        with link:
            yield emu, link


def send_and_judge(emu, link, msgs):
    start = len(emu.verdicts)
    for m in msgs:
        link.send(m)
    assert emu.wait_for_verdicts(start + len(msgs), timeout_s=3.0)
    return emu.verdicts[start:]


def gps_input(link, t_us=1_000_000, gps_id=0, fix_type=3, hacc=2.0, hdop=0.8, sats=10, ignore_flags=0,
              lat=LAT, lon=LON):
    return link.codec.gps_input_encode(t_us, gps_id, ignore_flags, 0, 0, fix_type, int(lat * 1e7), int(lon * 1e7),
                                       0.0, hdop, 0.0, 0.0, 0.0, 0.0, 0.0, hacc, 0.0, sats)


def hil_gps(link, t_us=1_000_000, fix_type=3, eph_cm=150, sats=10, lat=LAT, lon=LON):
    return link.codec.hil_gps_encode(t_us, fix_type, int(lat * 1e7), int(lon * 1e7), 0, eph_cm, 65535, 65535,
                                     0, 0, 0, 65535, sats)


def odometry(link, t_us, x=10.0, y=0.0, frame_id=20, child_frame_id=12, estimator_type=2, quality=80):
    return link.codec.odometry_encode(t_us, frame_id, child_frame_id, x, y, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0,
                                      0.0, 0.0, 0.0, 0.0, NAN21, NAN21, 0, estimator_type, quality)


def vpe(link, t_us, x=10.0, y=0.0):
    return link.codec.vision_position_estimate_encode(t_us, x, y, 0.0, 0.0, 0.0, 0.0, NAN21, 0)


def only(verdicts) -> Verdict:
    assert len(verdicts) == 1
    return verdicts[0]


# -- ArduPilot: GPS_INPUT -------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, params, reason, text", [
    (dict(gps_id=1), None, "gps_id", "gps_id 1 != instance 0"),
    (dict(fix_type=2), None, "fix_type", "fix_type 2 < 3"),
    (dict(fix_type=1), None, "fix_type", "fix_type 1 < 3"),
    # EMU_PREARM_GPS_CHECKS = 1: calcGpsGoodToAlign's thresholds on every sample (pre-arm; the former rule)
    (dict(hacc=20.0), PREARM, "hacc", "hacc 20.0 m > 5.0 m"),
    (dict(hacc=7.2), PREARM, "hacc", "hacc 7.2 m > 5.0 m"),
    (dict(hdop=3.1), PREARM, "hdop", "hdop 3.1 > 2.5"),
    (dict(sats=4), PREARM, "sats", "sats 4 < 6"),
    (dict(hacc=12.0), {**PREARM, "EK3_CHECK_SCALE": 200}, "hacc", "hacc 12.0 m > 10.0 m"),
    (dict(ignore_flags=2), PREARM, "hdop", "hdop 655.4 > 2.5"),  # HDOP ignored -> stays unknown (UINT16_MAX/100)
    # without the real receiver's fix before, EKF3 is not aligned: the first sample counts as a failed check
    (dict(), None, "not_aligned", "EKF3 not using GPS (AID_NONE): gpsGoodToAlign needs 10 s without a failed check "
                                  "(0.0 s; last: -)"),
    (dict(), {"GPS1_TYPE": 1}, "gps_type", "GPS_INPUT ignored: no GPSn_TYPE = 14 (GPS1_TYPE=1)"),
    (dict(), {"EK3_SRC1_POSXY": 6}, "posxy_source", "GPS_INPUT not used: EK3_SRC1_POSXY=6 (GPS is 3)"),
])
def test_ardupilot_rejects_gps_input_with_the_right_reason(kwargs, params, reason, text):
    with emulator_and_sender("ardupilot", params) as (emu, link):
        v = only(send_and_judge(emu, link, [gps_input(link, **kwargs)]))
        assert (v.msg_type, v.accepted, v.reason, v.text) == ("GPS_INPUT", False, reason, text)
        assert v.time_usec == 1_000_000
        assert len(emu.gps_inputs) == 1  # still recorded
        assert emu.ekf_latlon is None  # a refused fix never moves the EKF


@pytest.mark.parametrize("kwargs, params", [
    (dict(), None),
    (dict(hacc=9.0), {"EK3_CHECK_SCALE": 200}),
    (dict(hacc=50.0, ignore_flags=64), None),  # horizontal accuracy ignored -> no hAcc check (have_ha false)
    (dict(sats=3), {"EK3_GPS_CHECK": 0}),
    (dict(gps_id=1), {"GPS2_TYPE": 14}),
    (dict(hacc=20.0), None),  # in AID_ABSOLUTE: fused with R = hAcc^2, whatever calcGpsGoodToAlign says
    (dict(hdop=3.1, sats=4), None),
])
def test_ardupilot_in_flight_fuses_gps_input_and_moves_the_ekf(kwargs, params):
    with emulator_and_sender("ardupilot", params) as (emu, link):
        real_gnss(emu)
        v = only(send_and_judge(emu, link, [gps_input(link, 2_000_000, lat=LAT + 0.001, **kwargs)]))
        assert v.accepted and v.reason is None
        assert emu.ekf_latlon == pytest.approx((LAT + 0.001, LON))


def test_ardupilot_noise_is_the_hacc_envelope_floored_at_posne_m_nse():
    with emulator_and_sender("ardupilot") as (emu, link):
        real_gnss(emu)
        vs = send_and_judge(emu, link, [gps_input(link, 2_000_000, hacc=20.0), gps_input(link, 3_000_000, hacc=2.0),
                                        gps_input(link, 9_000_000, hacc=0.2),
                                        gps_input(link, 9_500_000, hacc=0.2, sats=5),
                                        gps_input(link, 9_600_000, ignore_flags=64)])
        assert all(v.accepted for v in vs)
        # 20 m, then 20 x (1 - 0.0002 x 1000 ms) = 16 m, then after 6 s the envelope has decayed: the 0.5 m floor;
        # 5 satellites: gpsNoiseScaler 1.4; no hAcc: EK3_POSNE_M_NSE (gpsPosAccuracy = 0)
        assert [v.noise_m for v in vs] == pytest.approx([20.0, 16.0, 0.5, 0.7, 0.5])


def test_ardupilot_unaligned_ekf_needs_10_s_of_passing_checks_to_start():
    with emulator_and_sender("ardupilot") as (emu, link):
        vs = send_and_judge(emu, link, [gps_input(link, i * 1_000_000, hacc=2.0) for i in range(1, 13)])
        assert [v.reason for v in vs] == ["not_aligned"] * 11 + [None]
        assert vs[-1].text == "EKF3 started using GPS: position reset to the sample"
    with emulator_and_sender("ardupilot") as (emu, link):  # a failing hAcc restarts the 10 s
        vs = send_and_judge(emu, link, [gps_input(link, i * 1_000_000, hacc=2.0 if i != 6 else 8.0)
                                        for i in range(1, 18)])
        assert [v.reason for v in vs].index(None) == 16 and "hacc 8.0 m > 5.0 m" in vs[6].text


def test_ardupilot_after_15_s_without_position_the_ekf_stops_aiding_and_must_realign():
    with emulator_and_sender("ardupilot") as (emu, link):
        real_gnss(emu)
        bad, good = send_and_judge(emu, link, [gps_input(link, 20_000_000, hacc=20.0),
                                               gps_input(link, 21_000_000, hacc=3.0)])
        # attAidLossCritical -> AID_NONE; the 20 m sample fails calcGpsGoodToAlign and 19 s without a pass
        # clears gpsGoodToAlign, so the next good one must wait 10 s
        assert bad.reason == good.reason == "not_aligned"
    with emulator_and_sender("ardupilot") as (emu, link):
        real_gnss(emu)
        v = only(send_and_judge(emu, link, [gps_input(link, 20_000_000, hacc=6.0)]))  # 6 m < 5 m x 1.3: passes
        assert v.accepted and v.text == "EKF3 started using GPS: position reset to the sample"


def test_ardupilot_position_timeout_resets_to_the_sample():
    with emulator_and_sender("ardupilot") as (emu, link):
        real_gnss(emu)
        v = only(send_and_judge(emu, link, [gps_input(link, 10_000_000, hacc=30.0)]))
        assert v.accepted and v.text == "position timeout (9.0 s): reset to the sample"


@pytest.mark.parametrize("auto_switch, reason", [(0, "not_primary"), (1, None), (2, None), (3, None)])
def test_ardupilot_gps2_takes_over_when_the_real_receiver_is_denied(auto_switch, reason):
    params = {"GPS1_TYPE": 1, "GPS2_TYPE": 14, "GPS_AUTO_SWITCH": auto_switch}
    with emulator_and_sender("ardupilot", params) as (emu, link):
        real_gnss(emu, 1_000_000)
        during, after = send_and_judge(emu, link, [gps_input(link, 1_000_000, gps_id=1),
                                                   gps_input(link, 2_000_000, gps_id=1)])
        assert during.reason == "not_primary" and during.text.startswith("GPS2 not primary (GPS1 selected")
        assert after.reason == reason
        if reason is None:
            assert after.text == "GPS2 now in use: position reset to the sample"


def test_ardupilot_hil_gps_uses_eph_as_hdop():
    with emulator_and_sender("ardupilot", PREARM) as (emu, link):
        good, bad = send_and_judge(emu, link, [hil_gps(link, eph_cm=120), hil_gps(link, 2_000_000, eph_cm=300)])
        assert good.reason == "not_aligned"  # passes the thresholds, but the EKF is not aligned yet
        assert (bad.accepted, bad.reason, bad.text) == (False, "hdop", "hdop 3.0 > 2.5")
    with emulator_and_sender("ardupilot") as (emu, link):
        real_gnss(emu)
        v = only(send_and_judge(emu, link, [hil_gps(link, 2_000_000, eph_cm=300)]))
        assert v.accepted and v.noise_m == pytest.approx(0.5)  # no hAcc: EK3_POSNE_M_NSE


# -- ArduPilot: ExternalNav ----------------------------------------------------------------------------------------

EXTNAV = {"VISO_TYPE": 1, "EK3_SRC1_POSXY": 6}


def test_ardupilot_odometry_frames():
    with emulator_and_sender("ardupilot", EXTNAV) as (emu, link):
        emu.origin = (LAT, LON)
        a, b = send_and_judge(emu, link, [odometry(link, 1_000_000, frame_id=1),
                                          odometry(link, 1_100_000, child_frame_id=8)])
        assert (a.reason, a.text) == ("frame_id", "odometry frame_id 1 != 20")
        assert (b.reason, b.text) == ("child_frame_id", "odometry child_frame_id 8 != 12")


def test_ardupilot_odometry_needs_viso_and_extnav_source():
    with emulator_and_sender("ardupilot") as (emu, link):
        emu.origin = (LAT, LON)
        v = only(send_and_judge(emu, link, [odometry(link, 1_000_000)]))
        assert (v.reason, v.text) == ("viso_type", "ODOMETRY ignored: VISO_TYPE=0")
    with emulator_and_sender("ardupilot", {"VISO_TYPE": 1}) as (emu, link):
        emu.origin = (LAT, LON)
        v = only(send_and_judge(emu, link, [odometry(link, 1_000_000)]))
        assert v.reason == "posxy_source" and "EK3_SRC1_POSXY=3" in v.text


def test_ardupilot_external_nav_rate():
    with emulator_and_sender("ardupilot", EXTNAV) as (emu, link):
        emu.origin = (LAT, LON)
        slow = send_and_judge(emu, link, [odometry(link, 1_000_000 + int(i * 476_190)) for i in range(3)])
        assert [v.reason for v in slow] == ["rate", "rate", "rate"]
        assert slow[0].text == "external nav rate unknown (first sample) < 4 Hz"
        assert slow[-1].text == "external nav rate 2.1 Hz < 4 Hz"
        assert emu.ekf_latlon is None
    with emulator_and_sender("ardupilot", EXTNAV) as (emu, link):
        emu.origin = (LAT, LON)
        fast = send_and_judge(emu, link, [odometry(link, 1_000_000 + i * 100_000, x=100.0) for i in range(4)])
        assert [v.accepted for v in fast] == [False, True, True, True]
        lat, lon = emu.ekf_latlon
        assert lon == pytest.approx(LON, abs=1e-9) and lat > LAT  # 100 m north of the origin
        assert 111_000 * (lat - LAT) == pytest.approx(100.0, rel=0.01)


def test_ardupilot_vision_position_estimate_and_missing_origin():
    with emulator_and_sender("ardupilot", EXTNAV) as (emu, link):
        vs = send_and_judge(emu, link, [vpe(link, 1_000_000 + i * 50_000) for i in range(3)])
        assert vs[0].reason == "rate" and vs[-1].reason == "no_origin"
        emu.origin = (LAT, LON)
        v = only(send_and_judge(emu, link, [vpe(link, 1_200_000, x=0.0, y=50.0)]))
        assert v.accepted and emu.ekf_latlon[1] > LON


def test_ardupilot_set_gps_global_origin_sets_the_origin():
    with emulator_and_sender("ardupilot", EXTNAV) as (emu, link):
        link.send(link.codec.set_gps_global_origin_encode(1, int(LAT * 1e7), int(LON * 1e7), 0))
        vs = send_and_judge(emu, link, [odometry(link, 1_000_000 + i * 100_000, x=0.0) for i in range(2)])
        assert emu.origin == pytest.approx((LAT, LON)) and vs[-1].accepted


# -- PX4 -----------------------------------------------------------------------------------------------------------

def test_px4_heartbeat_and_gps_input_ignored():
    with emulator_and_sender("px4") as (emu, link):
        assert emu.connection._hb_autopilot == mav.MAV_AUTOPILOT_PX4
        v = only(send_and_judge(emu, link, [gps_input(link)]))
        assert (v.accepted, v.reason, v.text) == (False, "no_handler", "GPS_INPUT ignored: PX4 has no handler")
        assert len(emu.gps_inputs) == 1 and emu.ekf_latlon is None


def test_ardupilot_heartbeat_type():
    with emulator_and_sender("ardupilot") as (emu, _link):
        assert emu.connection._hb_autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA


def test_px4_hil_gps_needs_usehilgps():
    with emulator_and_sender("px4") as (emu, link):
        v = only(send_and_judge(emu, link, [hil_gps(link)]))
        assert (v.reason, v.text) == ("hil_disabled", "HIL_GPS ignored: MAV_USEHILGPS=0")


def test_px4_hil_gps_needs_matching_system_id():
    with emulator_and_sender("px4", {"MAV_USEHILGPS": 1}, sender_sysid=2) as (emu, link):
        v = only(send_and_judge(emu, link, [hil_gps(link)]))
        assert (v.reason, v.text) == ("sysid", "HIL_GPS ignored: sender system id 2 != MAV_SYS_ID 1")


@pytest.mark.parametrize("kwargs, params, reason, text", [
    (dict(), None, None, ""),
    (dict(eph_cm=720), None, None, ""),  # in flight: hAcc <= 50 m (GnssChecks::runSimplifiedChecks)
    (dict(sats=4), None, None, ""),      # the satellite count is a pre-flight check only
    (dict(eph_cm=6000), None, "hacc", "hacc 60.0 m > 50.0 m"),
    (dict(fix_type=1), None, "fix_type", "fix_type 1 < 3"),
    (dict(eph_cm=720), PREARM, "hacc", "hacc 7.2 m > 3.0 m"),  # pre-flight checks: EKF2_REQ_EPH
    (dict(sats=4), PREARM, "sats", "sats 4 < 6"),
])
def test_px4_hil_gps_ekf2_checks(kwargs, params, reason, text):
    with emulator_and_sender("px4", {"MAV_USEHILGPS": 1, **(params or {})}) as (emu, link):
        real_gnss(emu)
        v = only(send_and_judge(emu, link, [hil_gps(link, 2_000_000, lat=LAT + 0.001, **kwargs)]))
        assert (v.accepted, v.reason, v.text) == (reason is None, reason, text)
        assert (emu.ekf_latlon != (LAT, LON)) == (reason is None)
        if reason is None:  # Ekf::updateGnssPos: max(hacc, EKF2_GPS_P_NOISE)
            assert v.noise_m == pytest.approx(max(kwargs.get("eph_cm", 150) / 100, 0.5))


def test_px4_hil_gps_needs_10_s_of_passing_checks_after_a_failure():
    with emulator_and_sender("px4", {"MAV_USEHILGPS": 1}) as (emu, link):
        vs = send_and_judge(emu, link, [hil_gps(link, i * 1_000_000) for i in range(1, 13)])
        # isTimedOut: "timestamp + timeout < now", so 10 s after the first sample is not yet enough
        assert [v.reason for v in vs] == ["gnss_checks"] * 11 + [None]
        assert vs[0].text == "GNSS checks passing 0.0 s < EKF2_REQ_GPS_H 10 s (last: first sample)"
    with emulator_and_sender("px4", {"MAV_USEHILGPS": 1}) as (emu, link):
        real_gnss(emu)
        vs = send_and_judge(emu, link, [hil_gps(link, 2_000_000, eph_cm=6000), hil_gps(link, 3_000_000)])
        assert [v.reason for v in vs] == ["hacc", "gnss_checks"]


def test_px4_odometry_frames_estimator_and_rate():
    with emulator_and_sender("px4") as (emu, link):
        emu.origin = (LAT, LON)
        vs = send_and_judge(emu, link, [odometry(link, 1_000_000, frame_id=8),
                                        odometry(link, 1_000_000, estimator_type=6),  # MOCAP
                                        odometry(link, 1_000_000, frame_id=1),
                                        odometry(link, 1_100_000, frame_id=1),  # 10 Hz >= 5 Hz
                                        odometry(link, 1_600_000, frame_id=20)])  # 3.3 Hz over the window
        assert [v.reason for v in vs] == ["frame_id", "estimator_type", "rate", None, "rate"]
        assert vs[0].text == "odometry frame_id 8 not in (1, 20)"
        assert vs[-1].text == "external nav rate 3.3 Hz < 5 Hz"


def test_px4_ev_ctrl_and_vision_position_estimate():
    with emulator_and_sender("px4", {"EKF2_EV_CTRL": 0}) as (emu, link):
        emu.origin = (LAT, LON)
        v = only(send_and_judge(emu, link, [vpe(link, 1_000_000)]))
        assert (v.reason, v.text) == ("ev_ctrl", "VISION_POSITION_ESTIMATE not used: EKF2_EV_CTRL=0 (bit 0 clear)")
    with emulator_and_sender("px4") as (emu, link):
        emu.origin = (LAT, LON)
        vs = send_and_judge(emu, link, [vpe(link, 1_000_000 + i * 50_000) for i in range(3)])
        assert [v.accepted for v in vs] == [False, True, True]


# -- pieces --------------------------------------------------------------------------------------------------------

def test_unknown_parameter_and_flavour_are_refused():
    with pytest.raises(EmulatorError, match="unknown ardupilot parameter"):
        AutopilotEmulator(flavour="ardupilot", params={"MAV_USEHILGPS": 1})
    with pytest.raises(ValueError, match="flavour"):
        AutopilotEmulator(flavour="inav")


def test_rate_tracker_and_ned_conversion():
    r = RateTracker()
    assert r.rate_hz() is None
    for i in range(10):
        r.add(i * 250_000)
    assert r.rate_hz() == pytest.approx(4.0)
    r.add(0)  # time went backwards: restart
    assert r.rate_hz() is None
    lat, lon = ned_to_latlon((LAT, LON), 0.0, 100.0)
    assert lat == pytest.approx(LAT, abs=1e-6)
    assert (lon - LON) * 111_320 * math.cos(math.radians(LAT)) == pytest.approx(100.0, rel=0.01)
