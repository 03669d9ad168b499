"""Log + frames sequences (sim.tlog_sequence): a .tlog written here with pymavlink's codec (and the same flight as
an ArduPilot DataFlash .bin) along a straight path with a yaw that crosses north-south wrap (180 deg = +-pi), frames
rendered from the Seneca ortho at the track; the truth, yaw and heights against the analytic track, the errors,
and an end-to-end replay (API and CLI)."""

from __future__ import annotations

import csv
import json
import math
import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from maps import Mosaic
from navsvc.cli import main
from sim.cli import detect_format
from sim.errors import SequenceError
from sim.replay import replay
from sim.tlog_sequence import TlogSequence, read_frame_times, read_log_tracks, time_from_name
from tests.conftest import SENECA
from tests.sim.render_helpers import render_photo, utm17_to_latlon

ORTHO = SENECA / "ortho_0p30m.tif"
T0_S = 1_700_000_000.0  # UNIX time of the first log record
DURATION_S = 30.0
LAT_A, LON_A = utm17_to_latlon(306_240.0, 4_545_420.0)  # straight 150 m path, 5 m/s, south-east
LAT_B, LON_B = utm17_to_latlon(306_330.0, 4_545_300.0)
GROUND_MSL_M = 200.0
HFOV_DEG = math.degrees(2 * math.atan(120.0 / (2 * 80.0)))
CAMERA_LAG_S = 2.5  # the camera clock runs this much behind the log: t_log = t_frame + 2.5
FRAME_T_S = [5.3 + 2.0 * k for k in range(8)]  # seconds after T0, on the log clock
GNSS_OFFSET_DEG = 1e-5  # GPS_RAW_INT reads this much north of GLOBAL_POSITION_INT (to tell the sources apart)


def track(t: float) -> tuple[float, float, float, float]:
    """The analytic flight at t s after T0: (lat, lon, height above home m, yaw deg clockwise from north)."""
    f = t / DURATION_S
    return LAT_A + (LAT_B - LAT_A) * f, LON_A + (LON_B - LON_A) * f, 80.0 + 0.1 * t, (170.0 + 1.0 * t) % 360.0


def write_tlog(path, records) -> None:
    """tlog: each record an 8-byte big-endian microsecond timestamp, then the packet: from system 1 (ATTITUDE in
    MAVLink 1 framing, the rest MAVLink 2), except a GLOBAL_POSITION_INT with ``lat`` = 0.1 deg from system 2 (an
    other vehicle on the link, to be ignored)."""
    vehicle = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    other = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
    with open(path, "wb") as fh:
        for t_s, msg in records:
            if msg.get_type() == "GLOBAL_POSITION_INT" and msg.lat == 1_000_000:
                packet = msg.pack(other)
            else:
                packet = msg.pack(vehicle, force_mavlink1=msg.get_type() == "ATTITUDE")
            fh.write(struct.pack(">Q", int(round(t_s * 1e6))) + packet)


def flight_records() -> list:
    recs = [(T0_S - 0.5, mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)),
            (T0_S - 0.4, mavlink2.MAVLink_gps_raw_int_message(0, 0, 0, 0, 0, 65535, 65535, 0, 0, 0))]  # no fix
    for i in range(int(DURATION_S * 10) + 1):  # ATTITUDE at 10 Hz, positions at 5 Hz
        t = i / 10.0
        lat, lon, rel, yaw = track(t)
        yaw_rad = math.atan2(math.sin(math.radians(yaw)), math.cos(math.radians(yaw)))
        recs.append((T0_S + t, mavlink2.MAVLink_attitude_message(int(t * 1000), 0.0, 0.0, yaw_rad, 0, 0, 0)))
        if i % 2 == 0:
            alt_mm = int(round((GROUND_MSL_M + rel) * 1000))
            recs.append((T0_S + t, mavlink2.MAVLink_global_position_int_message(
                int(t * 1000), round(lat * 1e7), round(lon * 1e7), alt_mm, int(round(rel * 1000)), 0, 0, 0, 0)))
            recs.append((T0_S + t, mavlink2.MAVLink_gps_raw_int_message(
                int((T0_S + t) * 1e6), 3, round((lat + GNSS_OFFSET_DEG) * 1e7), round(lon * 1e7), alt_mm, 80,
                120, 0, 0, 12)))
    recs.append((T0_S + 9.31, mavlink2.MAVLink_global_position_int_message(9310, 1_000_000, 0, 0, 0, 0, 0, 0, 0)))
    return recs


def df_message(type_id: int, payload: bytes) -> bytes:
    return bytes((0xA3, 0x95, type_id)) + payload


def df_format(type_id: int, name: str, fmt: str, columns: str, struct_fmt: str) -> bytes:
    length = 3 + struct.calcsize("<" + struct_fmt)
    return df_message(0x80, struct.pack("<BB4s16s64s", type_id, length, name.encode(), fmt.encode(),
                                        columns.encode()))


def write_dataflash(path) -> None:
    """The same flight as ArduPilot DataFlash (POS / GPS / ATT), on the boot clock: TimeUS = (t + 1 s) * 1e6."""
    out = [df_format(0x81, "POS", "QLLff", "TimeUS,Lat,Lng,Alt,RelHomeAlt", "Qiiff"),
           df_format(0x82, "ATT", "QccC", "TimeUS,Roll,Pitch,Yaw", "QhhH"),
           df_format(0x83, "GPS", "QBBLLf", "TimeUS,I,Status,Lat,Lng,Alt", "QBBiif")]
    for i in range(int(DURATION_S * 10) + 1):
        t = i / 10.0
        lat, lon, rel, yaw = track(t)
        us = int(round((t + 1.0) * 1e6))
        out.append(df_message(0x82, struct.pack("<QhhH", us, 0, 0, int(round(yaw * 100)) % 36000)))
        if i % 2 == 0:
            out.append(df_message(0x81, struct.pack("<Qiiff", us, round(lat * 1e7), round(lon * 1e7),
                                                    GROUND_MSL_M + rel, rel)))
            out.append(df_message(0x83, struct.pack("<QBBiif", us, 0, 3,
                                                    round((lat + GNSS_OFFSET_DEG) * 1e7), round(lon * 1e7),
                                                    GROUND_MSL_M + rel)))
    path.write_bytes(b"".join(out))


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """(tlog path, frames folder): frames.csv on the camera clock (log time - CAMERA_LAG_S)."""
    tmp = tmp_path_factory.mktemp("tlog")
    write_tlog(tmp / "flight.tlog", flight_records())
    frames = tmp / "frames"
    frames.mkdir()
    rows = []
    with Mosaic(ORTHO) as mosaic:
        for k, t in enumerate(FRAME_T_S):
            lat, lon, rel, yaw = track(t)
            name = f"f{k:02d}.jpg"
            render_photo(mosaic, lat, lon, yaw, 2 * rel * math.tan(math.radians(HFOV_DEG) / 2), frames / name)
            rows.append({"file": name, "time_s": f"{T0_S + t - CAMERA_LAG_S:.6f}"})
    with open(frames / "frames.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["file", "time_s"])
        w.writeheader()
        w.writerows(rows)
    with open(frames / "frames_boot.csv", "w", newline="") as fh:  # the DataFlash boot clock, in microseconds
        fh.write("file,time_usec\n" + "".join(f"f{k:02d}.jpg,{int(round((t + 1.0) * 1e6))}\n"
                                              for k, t in enumerate(FRAME_T_S)))
    (frames / "camera.json").write_text(json.dumps({"hfov_deg": HFOV_DEG}))
    return tmp / "flight.tlog", frames


def check_against_track(seq: TlogSequence, gnss: bool = False) -> None:
    items = list(seq)
    assert len(items) == len(FRAME_T_S)
    for it, t in zip(items, FRAME_T_S):
        lat, lon, rel, yaw = track(t)
        assert it.t_us == int(round((t - FRAME_T_S[0]) * 1e6))
        assert it.truth_lat_deg == pytest.approx(lat + (GNSS_OFFSET_DEG if gnss else 0.0), abs=2e-7)
        assert it.truth_lon_deg == pytest.approx(lon, abs=2e-7)
        assert it.yaw_deg == pytest.approx(yaw, abs=1e-3)
        assert it.alt_agl_m == pytest.approx(rel, abs=2e-3)
        assert it.alt_msl_m == pytest.approx(GROUND_MSL_M + rel, abs=2e-3)


def test_tlog_truth_yaw_and_heights_follow_the_track(flight):
    tlog, frames = flight
    seq = TlogSequence(tlog, frames, time_offset_s=CAMERA_LAG_S)
    assert seq.name == "flight" and seq.hfov_deg == pytest.approx(HFOV_DEG) and detect_format(tlog) == "tlog"
    assert seq.tracks.position.name == "GLOBAL_POSITION_INT"
    check_against_track(seq)
    # yaw across the +-pi wrap: frames at 5.3 .. 19.3 s see 175.3 .. 189.3 deg, never the 0-deg average
    assert [round(it.yaw_deg, 1) for it in seq][:4] == [175.3, 177.3, 179.3, 181.3]
    check_against_track(TlogSequence(tlog, frames, time_offset_s=CAMERA_LAG_S, position_source="gnss"), gnss=True)
    ground = TlogSequence(tlog, frames, time_offset_s=CAMERA_LAG_S, ground_alt_msl_m=GROUND_MSL_M + 10.0)
    assert [it.alt_agl_m for it in ground] == pytest.approx([track(t)[2] - 10.0 for t in FRAME_T_S], abs=2e-3)


def test_dataflash_bin_gives_the_same_sequence(flight, tmp_path):
    _, frames = flight
    write_dataflash(tmp_path / "flight.bin")
    tracks = read_log_tracks(tmp_path / "flight.bin")
    assert tracks.position.name == "POS" and len(tracks.position) == 151 and len(tracks.yaw) == 301
    check_against_track(TlogSequence(tmp_path / "flight.bin", frames, csv_name="frames_boot.csv"))
    check_against_track(TlogSequence(tmp_path / "flight.bin", frames, csv_name="frames_boot.csv",
                                     position_source="gnss"), gnss=True)


def test_frames_outside_the_log_and_other_errors_are_named(flight, tmp_path):
    tlog, frames = flight
    with pytest.raises(SequenceError, match=r"f07.jpg: frame time 1700000030.300 s \(log clock\) is outside the "
                                            r"log's GLOBAL_POSITION_INT span 1700000000.000-1700000030.000 s"):
        TlogSequence(tlog, frames, time_offset_s=CAMERA_LAG_S + 11.0)
    with pytest.raises(SequenceError, match=r"f00.jpg: frame time 1699999999.900 s \(log clock\) is outside"):
        TlogSequence(tlog, frames, time_offset_s=CAMERA_LAG_S - 5.4)
    with pytest.raises(SequenceError, match=r"no height above home .* give the ground altitude"):
        only_gnss = tmp_path / "gnss.tlog"
        write_tlog(only_gnss, [r for r in flight_records() if r[1].get_type() != "GLOBAL_POSITION_INT"])
        TlogSequence(only_gnss, frames, time_offset_s=CAMERA_LAG_S)
    assert TlogSequence(only_gnss, frames, time_offset_s=CAMERA_LAG_S,
                        ground_alt_msl_m=GROUND_MSL_M).tracks.position.name == "GPS_RAW_INT"
    gappy = tmp_path / "gap.tlog"
    write_tlog(gappy, [r for r in flight_records() if not 8.0 < r[0] - T0_S < 16.0])
    with pytest.raises(SequenceError, match=r"f02.jpg: frame time 1700000009.300 s falls in a "
                                            r"8.0 s gap of GLOBAL_POSITION_INT \(more than 5 s\)"):
        TlogSequence(gappy, frames, time_offset_s=CAMERA_LAG_S, max_gap_s=5.0)
    (tmp_path / "junk.tlog").write_bytes(b"\x00" * 8 + b"hello world")
    with pytest.raises(SequenceError, match=r"junk.tlog: byte 0: not a tlog record"):
        read_log_tracks(tmp_path / "junk.tlog")


def test_frame_times_from_file_names(tmp_path):
    assert time_from_name("cam_1700000001.250.jpg") == 1700000001.25
    assert time_from_name("1700000001250.png") == pytest.approx(1700000001.25)  # milliseconds
    assert time_from_name("img_1700000001250000.jpg") == pytest.approx(1700000001.25)  # microseconds
    assert time_from_name("frame.jpg") is None
    for name in ("b_1700000002.5.jpg", "a_1700000001.0.jpg"):
        (tmp_path / name).write_bytes(b"x")
    assert [(p.name, t) for p, t in read_frame_times(tmp_path)] == [("a_1700000001.0.jpg", 1700000001.0),
                                                                      ("b_1700000002.5.jpg", 1700000002.5)]
    (tmp_path / "frame.jpg").write_bytes(b"x")
    with pytest.raises(SequenceError, match=r"frame.jpg: no frames.csv .* carries no timestamp"):
        read_frame_times(tmp_path)


def test_replay_end_to_end_api_and_cli(flight, tmp_path, capsys):
    tlog, frames = flight
    seq = TlogSequence(tlog, frames, time_offset_s=CAMERA_LAG_S)
    report = replay(seq, ORTHO, localizer="ncc")
    assert report.frames == len(FRAME_T_S) and report.unreadable_frames == 0
    assert report.fixes >= len(FRAME_T_S) - 2 and report.error_m["median"] < 3.0, report.per_frame
    out = tmp_path / "rep"
    rc = main(["replay", str(tlog), "--frames", str(frames), "--time-offset-s", str(CAMERA_LAG_S),
               "--map", str(ORTHO), "--report", str(out)])
    assert rc == 0, capsys.readouterr().err
    data = json.loads((out / "report.json").read_text())
    assert data["sequence"] == "flight" and data["frames"] == len(FRAME_T_S) and data["fixes"] >= 6
    assert main(["replay", str(tlog), "--map", str(ORTHO)]) == 2
    assert "a tlog replay needs --frames DIR" in capsys.readouterr().err
