"""An outage made visible (issue 21, ArduPilot #32895): over a featureless stretch navsvc stops claiming fixes,
the emulated EKF's reported accuracy grows and ArduCopter's EKF failsafe condition becomes true
(:mod:`sim.ekf_failsafe`), then clears once fixes are fused again."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin

from sim.closed_loop import ClosedLoop, ClosedLoopConfig
from sim.ekf_failsafe import EKF_CHECK_ITERATIONS_MAX, POS_TIMEOUT_S, CopterEkfFailsafe
from sim.replay import replay
from sim.sequence import SequenceItem
from sim.stacks import dense_stacks
from sim.synthetic import CameraSpec, SyntheticFlight, SyntheticSequence

from .render_helpers import utm17_to_latlon

E0, N0, GSD_M = 300_000.0, 4_540_000.0, 0.5  # map's north-west corner (UTM 17N) and resolution
WIDTH_M, HEIGHT_M = 500.0, 160.0
BAND_M = (180.0, 330.0)  # east offsets of the featureless stretch


def _items(n: int, dt_s: float, speed_mps: float) -> list[SequenceItem]:
    out = []
    for i in range(n):
        lat, lon = utm17_to_latlon(E0 + 10.0 + speed_mps * dt_s * i, N0 - 80.0)
        out.append(SequenceItem(index=i, t_us=int(round(i * dt_s * 1e6)), image_path=None, truth_lat_deg=lat,
                                truth_lon_deg=lon, yaw_deg=90.0, alt_agl_m=30.0, alt_msl_m=None))
    return out


def test_the_failsafe_trips_after_the_position_timeout_and_clears_once_fixes_are_fused_again():
    items = _items(121, 0.5, 5.0)  # 60 s at 2 Hz
    loop = ClosedLoop(ClosedLoopConfig(seed=1), items)
    gap = (20.0, 40.0)
    sigmas, failsafe = [], []
    for it in items:
        loop.advance(it)
        t = it.t_us / 1e6
        if not gap[0] <= t < gap[1]:
            loop.correct(it.truth_lat_deg, it.truth_lon_deg, 2.0)
        loop.record()
        sigmas.append(loop.position_sigma_m)
        failsafe.append(loop.ekf.failsafe)
    t = np.array([it.t_us / 1e6 for it in items])
    in_gap = (t >= gap[0]) & (t < gap[1])
    assert np.all(np.diff(np.array(sigmas)[in_gap]) > 0)  # the reported accuracy grows while nothing is fused
    assert sigmas[int(np.flatnonzero(in_gap)[-1])] > 2 * sigmas[int(np.flatnonzero(in_gap)[0]) - 1]
    first = t[np.argmax(failsafe)]
    last_fused = gap[0] - 0.5
    # posTimeout 7 s after the last fused fix, then ekf_check's 10 iterations at 10 Hz
    assert last_fused + POS_TIMEOUT_S + EKF_CHECK_ITERATIONS_MAX * 0.1 - 0.15 <= first <= last_fused + 8.6
    assert not any(f for f, tt in zip(failsafe, t) if tt < gap[0] + POS_TIMEOUT_S)
    assert failsafe[int(np.flatnonzero(t >= gap[1] - 0.5)[0])]  # still on at the end of the gap
    assert not failsafe[-1]  # cleared: fail_count back to 0 one second after fusion resumed
    summary = loop.summary()
    assert summary["ekf_failsafe"]["first_t_s"] == pytest.approx(first, abs=0.11)
    assert summary["position_sigma_max_m"] >= max(sigmas) - 1e-9  # the peak before the fix that ended the gap


def test_the_position_variance_alone_never_trips_the_threshold_route():
    fs = CopterEkfFailsafe(0.0)
    fs.tested(100.0)  # sqrt(ratio) = 10 >> FS_EKF_THRESH, but compass and velocity ratios are 0
    assert not fs.over_threshold()
    fs.advance(5.0)
    assert not fs.failsafe  # a position was fused at t = 0 and the timeout is 7 s


@pytest.fixture(scope="module")
def band_map(tmp_path_factory):
    """Textured ground with a uniform grey stretch across it (a lake, fresh snow): nothing for a matcher."""
    rng = np.random.default_rng(3)
    h, w = int(HEIGHT_M / GSD_M), int(WIDTH_M / GSD_M)
    img = np.zeros((h, w), np.float32)
    for sigma in (1.5, 4.0, 12.0):
        img += cv2.GaussianBlur(rng.normal(0.0, 1.0, (h, w)).astype(np.float32), (0, 0), sigma) * sigma
    img = (img - img.mean()) / img.std() * 45.0 + 128.0
    c0, c1 = (int(b / GSD_M) for b in BAND_M)
    img[:, c0:c1] = 128.0
    rgb = np.clip(np.stack([img, img * 0.9 + 10, img * 0.8 + 20]), 0, 255).astype(np.uint8)
    path = tmp_path_factory.mktemp("outage") / "band.tif"
    with rasterio.open(path, "w", driver="GTiff", width=w, height=h, count=3, dtype="uint8", crs="EPSG:32617",
                       transform=from_origin(E0, N0, GSD_M, GSD_M)) as dst:
        dst.write(rgb)
    return path


def test_a_featureless_stretch_stops_good_messages_grows_the_ekf_sigma_and_trips_the_ardupilot_failsafe(band_map,
                                                                                                       tmp_path):
    start, end = utm17_to_latlon(E0 + 30.0, N0 - 80.0), utm17_to_latlon(E0 + 470.0, N0 - 80.0)
    flight = SyntheticFlight(waypoints=(start, end), alt_agl_m=30.0, speed_mps=10.0, frame_rate_hz=2.0,
                             camera=CameraSpec(width_px=320, height_px=240))
    with SyntheticSequence(band_map, flight, cache_dir=tmp_path / "frames") as seq:
        report = replay(seq, band_map, localizer="ncc", autopilot="ardupilot", output="odometry",
                        closed_loop=ClosedLoopConfig(corridor_m=10.0), stacks=dense_stacks()[:1])
    frames = report.per_frame
    east = np.array([30.0 + 10.0 * f.t_s for f in frames])
    half_fp = 0.5 * 30.0 * 2 * math.tan(math.radians(CameraSpec.hfov_deg) / 2)
    blind = (east - half_fp > BAND_M[0] + 5) & (east + half_fp < BAND_M[1] - 5)
    assert blind.sum() >= 15
    # navsvc says so: no message claims a fix (ODOMETRY quality <= 0) while the view is featureless
    assert not any(f.fixed for f, b in zip(frames, blind) if b)
    assert {f.state for f, b in zip(frames, blind) if b} >= {"LOST"}  # DEGRADED (dead reckoning), then LOST
    assert sum(f.fixed for f, b in zip(frames, blind) if not b and east[frames.index(f)] < BAND_M[0]) >= 10
    loop = report.closed_loop
    samples = loop["per_frame"]
    sig = np.array([s["position_sigma_m"] for s in samples])
    idx = np.flatnonzero(blind)
    assert np.all(np.diff(sig[idx]) > 0) and sig[idx[-1]] > 1.5 * sig[idx[0] - 1]
    # ArduCopter's failsafe condition becomes true over the stretch, 7 s + 1 s after the last fused fix
    assert any(s["ekf_failsafe"] for s, b in zip(samples, blind) if b)
    assert not any(s["ekf_failsafe"] for s, e in zip(samples, east) if e < BAND_M[0])
    assert loop["ekf_failsafe"]["first_t_s"] is not None
    # the stack panel's own closed loop over the same run agrees
    stack = report.stacks["ardupilot/odometry/recommended"]["closed_loop"]
    assert stack["ekf_failsafe"]["first_t_s"] == pytest.approx(loop["ekf_failsafe"]["first_t_s"], abs=0.6)
