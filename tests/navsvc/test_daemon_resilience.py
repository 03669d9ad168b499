"""The daemon over a loopback link keeps running through camera stalls, undecodable and stale frames, and tilted
frames; it sends several outputs at once and writes the track log."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import threading
import time

import cv2
import numpy as np
import pytest

from maps import Mosaic
from navsvc.camera import Frame, FrameFeed, ImageFolderSource
from navsvc.config import NavConfig
from navsvc.daemon import NavDaemon
from navsvc.link import MavlinkConnection, wait_for
from navsvc.localizers import create_localizer
from navsvc.telemetry import local_monotonic_us
from navsvc.tracklog import TrackLog


class Rig:
    """An autopilot end and a daemon on a loopback link over the 200 m textured map."""

    def __init__(self, map_path, name, source, outputs=("gps_input",), tracklog=None, **estimator):
        self.ap = MavlinkConnection.open(f"loop:{name}", system_id=1, component_id=1, heartbeat_hz=0)
        self.link = MavlinkConnection.open(f"loop:{name}", heartbeat_hz=0)
        self.received: list = []
        self.ap.add_listener(lambda m: self.received.append(m))
        self.mosaic = Mosaic(map_path)
        base = NavConfig()
        cfg = dataclasses.replace(base, estimator=dataclasses.replace(base.estimator, **{"hfov_deg": 90.0, "init_fixes": 1, **estimator}),
                                  outputs=dataclasses.replace(base.outputs, enabled=list(outputs), propagate_hz=0))
        self.ap.start(), self.link.start()
        self.daemon = NavDaemon(cfg, self.mosaic, create_localizer("ncc", window_m_per_px=0.5), self.link, source,
                                tracklog=tracklog)
        self.worker = threading.Thread(target=self.daemon.run, daemon=True)
        self.lat, self.lon = self.mosaic.center_latlon_deg

    def view(self, de_m=0.0):
        lat, lon = self.mosaic.frame.to_latlon(de_m, 0.0)
        return self.mosaic.crop(float(lat), float(lon), 60.0, 240).image

    def state(self, t_us, roll_deg=0.0, gnss=True):
        ap = self.ap
        ap.send(ap.codec.attitude_encode(t_us // 1000, math.radians(roll_deg), 0.0, 0.0, 0, 0, 0))
        if gnss:
            ap.send(ap.codec.gps_raw_int_encode(t_us, 3, int(self.lat * 1e7), int(self.lon * 1e7), 0, 100, 100, 0, 0,
                                                10))
        ap.send(ap.codec.global_position_int_encode(t_us // 1000, 0, 0, 250_000, 30_000, 0, 0, 0, 0))
        assert wait_for(lambda: self.daemon.telemetry.latest() is not None
                        and self.daemon.telemetry.latest().t_us >= t_us, 2.0)

    def of(self, kind):
        return [m for m in self.received if m.get_type() == kind]

    def close(self):
        self.worker.join(15)
        self.ap.close(), self.link.close(), self.mosaic.close()


@pytest.mark.timeout(60)
def test_camera_stall_of_5_s_and_a_frame_that_fails(textured_map):
    feed = FrameFeed()
    rig = Rig(textured_map, "stall", feed)
    rig.worker.start()
    rig.state(1_000_000)
    assert feed.push(Frame(rig.view(), 1_000_000, clock="autopilot", name="a"), wait=True, timeout_s=10)
    assert feed.push(Frame(np.zeros((4, 4), np.uint8), 1_100_000, clock="autopilot", name="broken"), wait=True)
    time.sleep(5.0)  # the camera stalls
    assert rig.worker.is_alive()
    rig.state(6_000_000, gnss=False)
    assert feed.push(Frame(rig.view(3.0), 6_000_000, clock="autopilot", name="b"), wait=True, timeout_s=10)
    feed.close()
    rig.close()
    st = rig.daemon.stats
    assert st.frames == 3 and st.errors == 1 and st.fixes_sent == 2
    assert wait_for(lambda: len(rig.of("GPS_INPUT")) == 2, 2.0)
    assert [m.time_usec for m in rig.of("GPS_INPUT")] == [1_000_000, 6_000_000]


@pytest.mark.timeout(60)
def test_image_folder_with_an_undecodable_file_and_csv_timestamps(textured_map, tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    with Mosaic(textured_map) as m:
        img = m.crop(*m.center_latlon_deg, 60.0, 240).image
    for name in ("a.png", "c.png"):
        cv2.imwrite(str(folder / name), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    (folder / "b.png").write_bytes(b"\x89PNG not really")
    stamps = tmp_path / "stamps.csv"
    stamps.write_text("file,t_us\na.png,2000000\nb.png,2500000\nc.png,3000000\n")
    source = ImageFolderSource(folder, timestamps=f"csv:{stamps}")
    rig = Rig(textured_map, "folder", source)
    rig.state(2_500_000)
    rig.worker.start()
    rig.close()
    assert source.skipped == 1
    assert rig.daemon.stats.frames == 2 and rig.daemon.stats.fixes_sent == 2


@pytest.mark.timeout(60)
def test_tilted_and_stale_frames_are_dropped_and_counted(textured_map):
    feed = FrameFeed()
    rig = Rig(textured_map, "tilt", feed, max_tilt_deg=10.0)
    rig.worker.start()
    rig.state(1_000_000, roll_deg=25.0)
    assert feed.push(Frame(rig.view(), 1_000_000, clock="autopilot", name="tilted"), wait=True, timeout_s=10)
    old = Frame(rig.view(), local_monotonic_us() - 5_000_000, clock="local", name="old")
    assert feed.push(old, wait=True, timeout_s=10)
    rig.state(4_000_000, roll_deg=3.0)
    assert feed.push(Frame(rig.view(), 1_500_000, clock="autopilot", name="late"), wait=True, timeout_s=10)
    assert feed.push(Frame(rig.view(), 4_000_000, clock="autopilot", name="ok"), wait=True, timeout_s=10)
    feed.close()
    rig.close()
    st = rig.daemon.stats
    assert st.tilted == 1 and st.stale == 2 and st.fixes_sent == 1 and st.errors == 0


@pytest.mark.timeout(60)
def test_several_outputs_at_once_and_the_track_log(textured_map, tmp_path):
    feed = FrameFeed()
    log = TrackLog(tmp_path / "track")
    rig = Rig(textured_map, "outs", feed, outputs=("gps_input", "odometry", "vision_position_estimate",
                                                   "named_value_float", "statustext"), tracklog=log)
    rig.worker.start()
    for k in range(3):
        t = 1_000_000 * (k + 1)
        rig.state(t, gnss=k == 0)
        assert feed.push(Frame(rig.view(2.0 * k), t, clock="autopilot", name=f"f{k}"), wait=True, timeout_s=10)
    feed.close()
    rig.close()
    log.close()
    assert wait_for(lambda: len(rig.of("ODOMETRY")) == 3, 2.0)
    assert len(rig.of("GPS_INPUT")) == 3 and len(rig.of("VISION_POSITION_ESTIMATE")) == 3
    assert len(rig.of("SET_GPS_GLOBAL_ORIGIN")) == 1 and len(rig.of("NAMED_VALUE_FLOAT")) == 9  # 3 per fix
    names = [m.name if isinstance(m.name, str) else m.name.decode() for m in rig.of("NAMED_VALUE_FLOAT")]
    assert {n.rstrip("\x00") for n in names} == {"vn_conf", "vn_sigma", "vn_risk"}
    assert any(b"acquired" in bytes(m.text, "ascii") if isinstance(m.text, str) else b"acquired" in m.text
               for m in rig.of("STATUSTEXT"))
    odo = rig.of("ODOMETRY")[-1]
    assert odo.frame_id == 20 and odo.child_frame_id == 12
    assert all(math.isfinite(v) for v in odo.pose_covariance)
    assert len({m.reset_counter for m in rig.of("ODOMETRY")}) == 1  # no jump, no reset
    rows = list(csv.DictReader(open(tmp_path / "track.csv")))
    assert len(rows) == 3 and rows[0]["state"] == "TRACKING" and float(rows[0]["var_e_m2"]) > 0
    doc = json.loads((tmp_path / "track.geojson").read_text())
    assert doc["type"] == "FeatureCollection" and len(doc["features"]) == 3
    assert doc["features"][0]["geometry"]["coordinates"][1] == pytest.approx(rig.lat, abs=1e-4)
