"""``navsvc replay`` options: --autopilot / --output (HIL_GPS to PX4, ODOMETRY to ArduPilot), --realtime,
--synthetic, --compare, scored on short synthetic flights over the embedded Seneca ortho."""

from __future__ import annotations

import json

import pytest

from navsvc.cli import main
from sim.replay import replay
from sim.synthetic import CameraSpec, SyntheticFlight, SyntheticSequence, YawSpec
from tests.conftest import SENECA

ORTHO = SENECA / "ortho_0p30m.tif"
N_FRAMES = 6


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """Six level frames at 4 Hz, 100 m above the Seneca field, heading changing 10 deg a frame."""
    spec = SyntheticFlight(alt_agl_m=100.0, speed_mps=12.0, frame_rate_hz=4.0, n_frames=N_FRAMES,
                           yaw=YawSpec("steps", 0.0, 10.0), camera=CameraSpec(73.7, 320, 240))
    return SyntheticSequence(ORTHO, spec, cache_dir=tmp_path_factory.mktemp("syn") / "frames")


def test_px4_takes_hil_gps_once_mav_usehilgps_is_set(flight):
    report = replay(flight, ORTHO, autopilot="px4", output="hil_gps")
    assert report.output == "hil_gps" and report.autopilot_params == {"MAV_USEHILGPS": 1}
    # in flight GnssChecks holds 10 s (EKF2_REQ_GPS_H) after a failing sample: navsvc's fix_type 1 HIL_GPS while it
    # initialises is one, so this 1.5 s flight's fixes all wait
    assert report.fixes >= N_FRAMES - 1 and report.rejected == {"gnss_checks": report.fixes}
    # the pre-flight checks on every sample without the hold: EKF2_REQ_EPH decides each fix
    strict = {"EMU_PREARM_GPS_CHECKS": 1, "EKF2_REQ_GPS_H": 0}
    report = replay(flight, ORTHO, autopilot="px4", output="hil_gps", autopilot_params=strict)
    assert report.fixes >= N_FRAMES - 1 and report.error_m["median"] < 5.0
    fixed = [r for r in report.per_frame if r.fixed]
    # PX4's EKF2_REQ_EPH (3 m) refuses every fix whose honest sigma is above it; eph is our 1-sigma in cm
    refused = [r for r in fixed if r.sigma_m > 3.0]
    assert all(r.reject_reason == f"hacc {r.sigma_m:.1f} m > 3.0 m" for r in refused)
    assert all(r.accepted for r in fixed if r.sigma_m <= 3.0)
    assert report.rejected == ({"hacc": len(refused)} if refused else {})
    stricter = replay(flight, ORTHO, autopilot="px4", output="hil_gps", autopilot_params={**strict, "EKF2_REQ_EPH": 1.0})
    assert stricter.fixes >= N_FRAMES - 1 and stricter.rejected == {"hacc": stricter.fixes}  # every sigma > 1 m
    looser = replay(flight, ORTHO, autopilot="px4", output="hil_gps", autopilot_params={**strict, "EKF2_REQ_EPH": 50.0})
    assert looser.accepted_fixes == looser.fixes >= N_FRAMES - 1 and looser.rejected == {}


def test_ardupilot_odometry_output_is_scored_and_judged_as_external_nav(flight):
    report = replay(flight, ORTHO, autopilot="ardupilot", output="odometry")
    assert report.autopilot_params == {"VISO_TYPE": 1, "EK3_SRC1_POSXY": 6}
    assert report.fixes >= N_FRAMES - 1 and report.error_m["median"] < 5.0
    fixed = [r for r in report.per_frame if r.fixed]
    assert all(r.sigma_m is not None and r.sigma_m > 0 and r.latency_ms is not None for r in fixed)
    # every scored ODOMETRY got a verdict, and ExternalNav takes them: the local stream's time_usec only increases
    # (an image fix goes out as the filter state at the time of sending, after the predictions before it), so the
    # rate tracker never restarts; the one refusal is the first sample of the stream, whose rate is not known yet
    assert report.accepted_fixes + sum(report.rejected.values()) == report.fixes
    assert report.rejected == {"rate": 1} and report.accepted_fixes == report.fixes - 1
    assert "first sample" in fixed[0].reject_reason and all(r.accepted for r in fixed[1:])


def test_realtime_paces_frames_by_their_timestamps(flight):
    items = list(flight)
    span_s = (items[-1].t_us - items[0].t_us) / 1e6
    report = replay(flight, ORTHO, realtime=True)
    assert report.realtime and report.wall_s >= span_s and report.fixes >= N_FRAMES - 1


@pytest.mark.timeout(120)
def test_cli_synthetic_compare_writes_one_report_per_localizer(tmp_path, capsys):
    out = tmp_path / "rep"
    rc = main(["replay", "--synthetic", "--map", str(ORTHO), "--frames", "4", "--image-px", "320x240",
               "--alt-m", "100", "--speed-mps", "15", "--compare", "ncc,sift", "--autopilot", "px4",
               "--output", "hil_gps", "--report", str(out)])
    printed = capsys.readouterr().out
    assert rc == 0
    for name in ("ncc", "sift"):
        data = json.loads((out / name / "report.json").read_text())
        assert data["localizer"] == name and data["frames"] == 4 and data["sequence"] == "synthetic"
        assert data["autopilot"] == "px4" and data["output"] == "hil_gps"
        assert data["autopilot_params"] == {"MAV_USEHILGPS": 1}
        assert {p["file"] for p in data["plots"].values()} == {"trajectory.png", "error_time.png", "error_cdf.png"}
        assert all((out / name / p["file"]).is_file() for p in data["plots"].values())
    table = printed[printed.index("localizer  fixes"):].splitlines()
    assert [row.split()[0] for row in table[1:3]] == ["ncc", "sift"] and table[1].split()[1].endswith("/4")


@pytest.mark.parametrize("args, message", [
    (["--synthetic", "--frames", "many"], "--synthetic needs --frames N (an integer, got 'many')"),
    (["somewhere", "--synthetic"], "--synthetic flies over --map and takes no SEQUENCE, got 'somewhere'"),
    (["--synthetic", "--compare", "ncc,nope"], "--compare: unknown localizer(s) ['nope']"),
    (["--synthetic", "--param", "EK3_CHECK_SCALE"], "--param must be NAME=NUMBER, got 'EK3_CHECK_SCALE'"),
])
def test_cli_option_errors_are_one_line(args, message, capsys):
    rc = main(["replay", "--map", str(ORTHO), "--frames", "2", "--image-px", "64x48", *args])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("navsvc: error: ") and message in err and "\n" not in err
