"""The integrity rule: when the estimate is not trustworthy — the track DEGRADED, LOST or not yet acquired, a
low-confidence fix, a track whose integrity risk (navsvc.integrity) is too high, a search window mostly over a hole
in the map, the camera tilted too far — no GPS_INPUT (or
HIL_GPS) with fix_type >= 3 and no ODOMETRY with quality > 0 is sent. Each condition on its own, with a control
that sends a good fix, so that every test can fail."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from maps import Mosaic
from navsvc.config import NavConfig
from navsvc.estimator import Estimate
from navsvc.link import wait_for
from navsvc.publish import OutputContext, Publisher
from navsvc.telemetry import Telemetry
from tests.conftest import ORIGIN_E, ORIGIN_N, UTM17_EPSG, texture, write_geotiff

from .fault_rig import VIEW_PX, udp_rig  # noqa: F401  (fixture)


# -- the output rule on its own ----------------------------------------------------------------------------------
class _Recorder:
    """Stands in for the MAVLink connection: keeps the output fields instead of sending them."""

    def __init__(self):
        self.fields: list = []

    def send_fields(self, fields):
        self.fields.extend(fields if isinstance(fields, (list, tuple)) else [fields])


def _published(estimate: Estimate, **gps_input) -> dict[str, object]:
    base = NavConfig()
    cfg = dataclasses.replace(base, outputs=dataclasses.replace(base.outputs, enabled=[
                                  "gps_input", "hil_gps", "odometry", "vision_position_estimate"]),
                              gps_input=dataclasses.replace(base.gps_input, **gps_input))
    rec = _Recorder()
    tel = Telemetry(estimate.t_us, 0.0, 0.0, 0.0, 30.0, 280.0)
    pub = Publisher(cfg, rec, OutputContext(target_system=lambda: 1, unix_time_us=lambda: 1_765_000_000_000_000,
                                            local_time_us=lambda t: t, telemetry=lambda: tel))
    pub.publish(estimate)
    return {f.msg_name: f for f in rec.fields}


def _estimate(**kw) -> Estimate:
    base = dict(t_us=5_000_000, lat_deg=41.0347, lon_deg=-83.3062, sigma_m=4.0, confidence=0.7, vel_east_mps=1.0,
                vel_north_mps=0.5, alt_msl_m=280.0, alt_agl_m=30.0, vel_cov=(0.5, 0.0, 0.5), state="TRACKING")
    base.update(kw)
    return Estimate(**base)


UNTRUSTWORTHY = {
    "degraded": dict(state="DEGRADED"),
    "lost": dict(state="LOST"),
    "init": dict(state="INIT"),
    "low-confidence": dict(confidence=0.04),  # below [gps_input] min_confidence_3d = 0.05
    "nan-confidence": dict(confidence=float("nan")),
    "degraded-prediction": dict(state="DEGRADED", propagated=True),
    "integrity-risk": dict(integrity_risk=0.2),  # above [gps_input] max_integrity_risk = 0.03
}


@pytest.mark.parametrize("condition", list(UNTRUSTWORTHY))
def test_an_untrustworthy_estimate_is_never_sent_as_a_good_fix(condition):
    out = _published(_estimate(**UNTRUSTWORTHY[condition]))
    assert out["odometry"].quality <= 0
    assert "vision_position_estimate" not in out  # no quality field: an untrusted pose is not sent at all
    if not UNTRUSTWORTHY[condition].get("propagated"):  # predictions only go to the local-position outputs
        assert out["gps_input"].fix_type < 3 and out["gps_input"].satellites_visible == 0
        assert out["hil_gps"].fix_type < 3


def test_a_trustworthy_estimate_is_sent_as_a_good_fix():  # the control: the rule is not "never"
    out = _published(_estimate())
    assert out["gps_input"].fix_type == 3 and out["hil_gps"].fix_type == 3 and out["odometry"].quality == 70
    assert "vision_position_estimate" in out
    assert _published(_estimate(confidence=0.5), min_confidence_3d=0.6)["odometry"].quality <= 0


# -- through the running daemon -----------------------------------------------------------------------------------
def _noise(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (VIEW_PX, VIEW_PX, 3), dtype=np.uint8)


@pytest.mark.timeout(60)
def test_a_degraded_then_lost_track_sends_no_good_fix(textured_map, udp_rig):
    rig = udp_rig(textured_map, outputs=("gps_input", "odometry"), propagate_hz=20.0, degrade_after=1,
                  lost_after=3)
    boot_s = time.monotonic() - 1.0

    def ap_us() -> int:
        return int((time.monotonic() - boot_s) * 1e6) // 1000 * 1000

    rig.start_tracking(ap_us())
    assert wait_for(lambda: len(rig.ap.of("ODOMETRY")) >= 3, 2.0)
    assert all(m.quality > 0 for m in rig.ap.of("ODOMETRY"))  # TRACKING: good
    states = []
    for k in range(4):  # frames that match nothing: a cloud, a lens cap, a map that changed
        t = ap_us()
        rig.ap.state(t)
        assert rig.wait_telemetry(t)
        rig.push(_noise(k), t, name=f"nomatch{k}")
        states.append(str(rig.daemon.estimator.state))
        if k == 0:
            t_degraded = time.monotonic() + 0.2  # an ODOMETRY computed just before may still be in flight
        time.sleep(0.3)
    assert states == ["DEGRADED", "DEGRADED", "LOST", "LOST"]
    assert len(rig.gps_inputs()) == 1  # nothing for the frames without a fix
    after = rig.ap.of("ODOMETRY", since_s=t_degraded)
    assert after, "the propagation stopped instead of reporting the degraded state"
    assert all(m.quality <= 0 for m in after), [m.quality for m in after]
    t_lost = time.monotonic()
    time.sleep(0.3)
    assert rig.ap.of("ODOMETRY", since_s=t_lost) == []  # LOST: no estimate at all


@pytest.mark.timeout(60)
def test_a_low_confidence_fix_is_sent_only_as_no_fix(textured_map, udp_rig):
    # the estimator accepts every fix the localizer returns; the outputs ask for a confidence no match reaches
    rig = udp_rig(textured_map, outputs=("gps_input", "odometry"), accept_confidence=0.0,
                  gps_input={"min_confidence_3d": 0.999})
    rig.ap.heartbeat()
    rig.ap.state(1_000_000, gnss=(rig.lat, rig.lon))
    assert rig.wait_telemetry(1_000_000)
    rig.push(rig.view(), 1_000_000)
    assert wait_for(lambda: len(rig.gps_inputs()) == 1 and len(rig.ap.of("ODOMETRY")) == 1, 3.0)
    assert rig.daemon.estimator.last_confidence < 0.999 and rig.daemon.stats.fixes_sent == 1
    assert rig.gps_inputs()[0].fix_type < 3 and rig.ap.of("ODOMETRY")[0].quality <= 0


@pytest.fixture
def holed_map(tmp_path):
    """The 200 m textured map valid (GDAL mask) only over its western 80 m and a 5 m strip along its eastern edge:
    its valid extent is the whole map, with a 115 m hole; and an unmasked copy for the camera."""
    image = texture(400, 400)
    mask = np.zeros((400, 400), np.uint8)
    mask[:, :160] = 1
    mask[:, 390:] = 1
    masked = write_geotiff(tmp_path / "masked.tif", image, ORIGIN_E, ORIGIN_N, 0.5, UTM17_EPSG, mask=mask)
    full = write_geotiff(tmp_path / "full.tif", image, ORIGIN_E, ORIGIN_N, 0.5, UTM17_EPSG)
    return masked, full


@pytest.mark.timeout(60)
@pytest.mark.parametrize("min_valid_fraction, sent", [(0.5, False), (0.05, True)], ids=["refused", "control"])
def test_a_window_mostly_over_a_hole_in_the_map_gives_no_fix(holed_map, udp_rig, min_valid_fraction, sent):
    masked, full = holed_map
    rig = udp_rig(masked, outputs=("gps_input", "odometry"), min_valid_fraction=min_valid_fraction)
    lat, lon = rig.latlon(-60.0, 0.0)  # inside the valid west; the window (the whole map) is ~40 % valid
    with Mosaic(full) as unmasked:  # the camera sees the ground, mask or not
        image = unmasked.crop(lat, lon, 60.0, VIEW_PX).image
    rig.ap.heartbeat()
    rig.ap.state(1_000_000, gnss=(lat, lon))
    assert rig.wait_telemetry(1_000_000)
    rig.push(image, 1_000_000)
    time.sleep(0.2)
    if sent:
        assert wait_for(lambda: len(rig.gps_inputs()) == 1, 3.0)
        assert rig.gps_inputs()[0].fix_type == 3 and rig.error_m(rig.gps_inputs()[0], de_m=-60.0) < 1.0
    else:
        assert rig.gps_inputs() == [] and rig.ap.of("ODOMETRY") == []
        assert rig.daemon.estimator.last_outcome == "map_edge"


@pytest.mark.timeout(60)
def test_a_tilted_camera_sends_nothing(textured_map, udp_rig):
    rig = udp_rig(textured_map, outputs=("gps_input", "odometry", "hil_gps"), max_tilt_deg=15.0)
    rig.start_tracking(1_000_000)
    # the first fix's ODOMETRY and HIL_GPS follow its GPS_INPUT on the wire: count them once they are in
    assert wait_for(lambda: rig.ap.of("ODOMETRY") and rig.ap.of("HIL_GPS"), 3.0)
    time.sleep(0.1)
    n_odo, n_hil = len(rig.ap.of("ODOMETRY")), len(rig.ap.of("HIL_GPS"))
    rig.ap.state(2_000_000, roll_deg=25.0)
    assert rig.wait_telemetry(2_000_000)
    rig.push(rig.view(), 2_000_000, name="banked")
    time.sleep(0.2)
    assert rig.daemon.stats.tilted == 1
    assert len(rig.gps_inputs()) == 1 and len(rig.ap.of("ODOMETRY")) == n_odo and len(rig.ap.of("HIL_GPS")) == n_hil
