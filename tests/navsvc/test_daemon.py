"""The daemon over a loopback link: telemetry in, GPS_INPUT out, and it survives bad frames."""

from __future__ import annotations

import dataclasses
import math
import threading

import numpy as np

from maps import Mosaic
from navsvc.camera import Frame, FrameFeed
from navsvc.config import NavConfig
from navsvc.daemon import NavDaemon
from navsvc.link import MavlinkConnection, wait_for
from navsvc.localizers import create_localizer


def test_daemon_localizes_and_survives_a_bad_frame(textured_map):
    ap = MavlinkConnection.open("loop:daemon", system_id=1, component_id=1, heartbeat_hz=0)
    link = MavlinkConnection.open("loop:daemon", heartbeat_hz=0)
    inputs = []
    ap.add_listener(lambda m: inputs.append(m) if m.get_type() == "GPS_INPUT" else None)
    feed = FrameFeed()
    with Mosaic(textured_map) as mosaic, ap, link:
        loc = create_localizer("ncc", window_m_per_px=0.5)
        base = NavConfig()
        cfg = dataclasses.replace(base, estimator=dataclasses.replace(base.estimator, hfov_deg=90.0, init_fixes=1))
        daemon = NavDaemon(cfg, mosaic, loc, link, feed)
        worker = threading.Thread(target=daemon.run)
        worker.start()
        lat, lon = mosaic.center_latlon_deg
        # the camera image: a 60 m x 60 m map patch at the centre; camera of 90 deg HFOV at 30 m covers 60 m
        view = mosaic.crop(lat, lon, 60.0, 240).image
        t_us = 5_000_000
        ap.send(ap.codec.attitude_encode(t_us // 1000, 0.0, 0.0, math.radians(0.0), 0, 0, 0))
        ap.send(ap.codec.gps_raw_int_encode(t_us, 3, int((lat + 1e-4) * 1e7), int(lon * 1e7), 0, 100, 100, 0, 0, 10))
        ap.send(ap.codec.global_position_int_encode(t_us // 1000, 0, 0, 250_000, 30_000, 0, 0, 0, 0))
        bad = Frame(np.zeros((4, 4), np.uint8), t_us, clock="autopilot", name="broken")
        assert feed.push(bad, wait=True, timeout_s=10)
        good = Frame(view, t_us, clock="autopilot", name="good")
        assert feed.push(good, wait=True, timeout_s=10)
        feed.close()
        worker.join(10)
        assert wait_for(lambda: len(inputs) >= 1, 2.0)
    assert daemon.stats.frames == 2 and daemon.stats.errors == 1
    msg = inputs[0]
    assert msg.time_usec == t_us and msg.fix_type == 3
    # 90 deg HFOV at 30 m above ground covers exactly the 60 m patch: the fix is the patch centre, not the
    # GNSS initial position 11 m north of it
    err_m = math.hypot((msg.lat / 1e7 - lat) * 111_320, (msg.lon / 1e7 - lon) * 111_320 * math.cos(math.radians(lat)))
    assert err_m < 1.0
