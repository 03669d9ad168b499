"""Camera faults into the running daemon (UDP link): unusable images (empty, 1x1, 16-bit, NaN-filled float, other
channel counts, not an array), grey and noise frames, a frame ten times the usual size, a burst, and a stall.
The daemon logs, counts and carries on, and never sends a fix it cannot stand behind."""

from __future__ import annotations

import threading
import time

import cv2
import numpy as np
import pytest

from navsvc.camera import Frame, FrameFeed, FrameSource, LatestFrameReader
from navsvc.link import wait_for

from .fault_rig import VIEW_PX, udp_rig  # noqa: F401  (fixture)

UNUSABLE = {
    "empty": np.zeros((0, 0, 3), np.uint8),
    "1x1": np.full((1, 1, 3), 128, np.uint8),
    "2x2-grey": np.full((2, 2), 128, np.uint8),
    "16-bit": np.full((VIEW_PX, VIEW_PX, 3), 40_000, np.uint16),
    "nan-float": np.full((VIEW_PX, VIEW_PX, 3), np.nan, np.float32),
    "float-0..1": np.random.default_rng(1).random((VIEW_PX, VIEW_PX, 3)).astype(np.float32),
    "rgba": np.zeros((VIEW_PX, VIEW_PX, 4), np.uint8),
    "5-d": np.zeros((2, 2, 2, 2, 2), np.uint8),
    "not-an-array": b"\xff\xd8\xff\xe0 jpeg bytes handed over undecoded",
    "none": None,
}


@pytest.mark.timeout(60)
def test_unusable_frames_are_refused_counted_and_survived(textured_map, udp_rig):
    rig = udp_rig(textured_map)
    rig.start_tracking(1_000_000)
    for k, (name, image) in enumerate(UNUSABLE.items()):
        rig.push(image, 1_000_000 + 1000 * (k + 1), name=name)
        assert rig.worker.is_alive(), name
    st = rig.daemon.stats
    assert st.bad_frames == len(UNUSABLE) and st.errors == len(UNUSABLE), st
    assert len(rig.gps_inputs()) == 1  # nothing was sent for them
    rig.ap.state(2_000_000)
    assert rig.wait_telemetry(2_000_000)
    rig.push(rig.view(2.0), 2_000_000, name="good")
    assert wait_for(lambda: len(rig.gps_inputs()) == 2, 3.0)
    assert rig.gps_inputs()[-1].fix_type == 3 and rig.error_m(rig.gps_inputs()[-1], de_m=2.0) < 1.0


@pytest.mark.timeout(60)
def test_grey_frames_are_used_and_noise_or_blank_frames_give_no_fix(textured_map, udp_rig):
    rig = udp_rig(textured_map)
    rig.start_tracking(1_000_000)
    grey = cv2.cvtColor(rig.view(1.0), cv2.COLOR_RGB2GRAY)
    rig.ap.state(2_000_000)
    assert rig.wait_telemetry(2_000_000)
    rig.push(grey, 2_000_000, name="grey")  # a monochrome camera: H x W
    rig.push(grey[:, :, None], 2_000_000, name="grey-1ch")  # H x W x 1
    assert wait_for(lambda: len(rig.gps_inputs()) == 3, 3.0)
    assert all(rig.error_m(m, de_m=1.0) < 1.0 and m.fix_type == 3 for m in rig.gps_inputs()[1:])
    rng = np.random.default_rng(7)
    rig.ap.state(3_000_000)
    assert rig.wait_telemetry(3_000_000)
    for k, image in enumerate((rng.integers(0, 256, (VIEW_PX, VIEW_PX, 3), dtype=np.uint8),  # sensor noise
                               np.full((VIEW_PX, VIEW_PX, 3), 200, np.uint8))):  # over-exposed, blank
        rig.push(image, 3_000_000, name=f"junk{k}")
    time.sleep(0.2)
    assert len(rig.gps_inputs()) == 3 and rig.daemon.stats.no_fix == 2 and rig.daemon.stats.errors == 0


@pytest.mark.timeout(60)
def test_a_frame_ten_times_the_usual_size_is_localized(textured_map, udp_rig):
    rig = udp_rig(textured_map)
    rig.start_tracking(1_000_000)
    big = rig.view(-2.0, px=10 * VIEW_PX)  # same ground footprint, 10x the pixels per side (100x the pixels)
    assert big.shape == (10 * VIEW_PX, 10 * VIEW_PX, 3)
    rig.ap.state(2_000_000)
    assert rig.wait_telemetry(2_000_000)
    t0 = time.monotonic()
    rig.push(big, 2_000_000, name="big")
    took_s = time.monotonic() - t0
    assert wait_for(lambda: len(rig.gps_inputs()) == 2, 3.0)
    assert rig.error_m(rig.gps_inputs()[-1], de_m=-2.0) < 1.0
    assert took_s < 10.0 and rig.daemon.stats.errors == 0


@pytest.mark.timeout(60)
def test_a_burst_of_frames_is_not_queued_the_latest_wins(textured_map, udp_rig):
    rig = udp_rig(textured_map)
    rig.start_tracking(1_000_000)
    rig.ap.state(2_100_000)
    assert rig.wait_telemetry(2_100_000)
    view = rig.view(1.0)
    burst = 40
    frames_before = rig.daemon.stats.frames
    for k in range(burst - 1):  # the camera delivers 40 frames faster than the daemon can take them
        assert rig.feed.push(Frame(view, 2_000_000 + 1000 * k, clock="autopilot", name=f"b{k}"))
    rig.push(view, 2_000_000 + 1000 * (burst - 1), name="last")  # and waits for the last one
    processed = rig.daemon.stats.frames - frames_before
    assert processed + rig.feed.dropped == burst
    assert processed <= burst // 4 and rig.feed.dropped >= burst - burst // 4
    assert wait_for(lambda: len(rig.gps_inputs()) == 1 + processed, 3.0)
    assert rig.gps_inputs()[-1].time_usec == 2_000_000 + 1000 * (burst - 1)  # the newest frame was used


@pytest.mark.timeout(30)
def test_a_waiting_push_whose_frame_is_replaced_returns_at_once():
    feed, image = FrameFeed(), np.zeros((16, 16, 3), np.uint8)
    result: list[bool] = []
    producer = threading.Thread(target=lambda: result.append(
        feed.push(Frame(image, 1, name="old"), wait=True, timeout_s=10)))
    producer.start()
    assert wait_for(lambda: feed._slot is not None, 2.0)
    t0 = time.monotonic()
    assert feed.push(Frame(image, 2, name="new"))  # a newer frame before the consumer took the old one
    producer.join(2.0)
    assert result == [False] and time.monotonic() - t0 < 1.0 and feed.dropped == 1
    assert next(iter(feed)).name == "new"


@pytest.mark.timeout(60)
def test_a_camera_stall_keeps_heartbeat_and_stops_odometry_once_the_prediction_is_too_uncertain(textured_map,
                                                                                               udp_rig):
    propagate_hz, lost_sigma_m, hb_hz = 20.0, 12.0, 5.0
    rig = udp_rig(textured_map, outputs=("gps_input", "odometry"), propagate_hz=propagate_hz,
                  heartbeat_hz=hb_hz, lost_sigma_m=lost_sigma_m, init_sigma_m=5.0)
    boot_s = time.monotonic() - 1.0
    rig.start_tracking(int((time.monotonic() - boot_s) * 1e6))
    t0 = time.monotonic()  # from here on the camera is silent
    stall_s = 4.0
    time.sleep(stall_s)
    t1 = time.monotonic()
    odo = [(t, m) for t, m in list(rig.ap.received) if m.get_type() == "ODOMETRY" and t >= t0]
    assert len(odo) >= 0.5 * propagate_hz * 1.0, "propagation did not run"
    var = [m.pose_covariance[0] for _, m in odo]
    assert all(b >= a for a, b in zip(var, var[1:])), "the covariance must grow while no frame comes"
    # with a velocity 1-sigma of 5 m/s from one fix, the prediction passes lost_sigma_m after ~2.5 s: then stop
    assert odo[-1][0] < t1 - 0.8, f"ODOMETRY still sent {t1 - odo[-1][0]:.2f} s before the end of the stall"
    assert all(m.quality > 0 for _, m in odo)  # while it was sent, the track was still TRACKING
    hb = rig.ap.times_of("HEARTBEAT", t0)
    assert len(hb) >= 0.6 * hb_hz * stall_s and rig.worker.is_alive()


@pytest.mark.timeout(30)
def test_a_camera_that_fails_ends_its_stream_logged_not_silently(caplog):
    class Broken(FrameSource):
        def __iter__(self):
            yield Frame(np.zeros((16, 16, 3), np.uint8), 0, name="ok")
            raise OSError("USB camera disconnected")

    reader = LatestFrameReader(Broken())
    got = list(reader)  # ends instead of hanging or raising into the daemon
    assert len(got) <= 1
    assert any("USB camera disconnected" in r.getMessage() for r in caplog.records)
