"""The replay report carries the emulated autopilot's acceptance counts next to the fix counts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from navsvc.cli import main
from sim.replay import replay
from sim.sequence import FolderCsvSequence
from tests.conftest import SENECA, copy_seneca_subset

N_FRAMES = 8


@pytest.fixture(scope="module")
def short_flight(tmp_path_factory):
    return copy_seneca_subset(tmp_path_factory.mktemp("acc") / "seneca_short", N_FRAMES)


def _check_consistent(report):
    fixed = [r for r in report.per_frame if r.fixed]
    accepted = [r for r in fixed if r.accepted]
    assert report.fixes == len(fixed) and report.accepted_fixes == len(accepted)
    assert sum(report.rejected.values()) == report.fixes - report.accepted_fixes
    for r in fixed:
        assert (r.reject_reason is None) == bool(r.accepted)
    errs = np.array([r.error_m for r in accepted])
    for k, frac in report.accepted_within_m.items():
        assert frac == pytest.approx(float((errs < float(k)).sum()) / report.frames)
    if accepted:
        assert report.accepted_error_m["median"] == pytest.approx(float(np.median(errs)))
    return fixed


def test_prearm_ekf3_checks_refuse_fixes_whose_sigma_exceeds_5_m(short_flight):
    report = replay(FolderCsvSequence(short_flight), SENECA / "ortho_0p30m.tif", localizer="ncc",
                    autopilot_params={"EMU_PREARM_GPS_CHECKS": 1})
    fixed = _check_consistent(report)
    # (3, not 8: the integrity monitor withholds the first fixes taken through the wide gate after the GNSS start)
    assert report.autopilot == "ardupilot" and report.fixes >= 3
    # every fix whose reported 1-sigma is above 5 m is refused by EKF3's hAcc check, with its number in the text
    for r in fixed:
        if r.sigma_m > 5.0:
            assert not r.accepted and r.reject_reason == f"hacc {r.sigma_m:.1f} m > 5.0 m"
    assert report.rejected.get("hacc", 0) == sum(1 for r in fixed if r.sigma_m > 5.0)


def test_in_flight_ekf3_fuses_gps_input_with_its_hacc_unless_it_stopped_aiding(short_flight):
    report = replay(FolderCsvSequence(short_flight), SENECA / "ortho_0p30m.tif", localizer="ncc")
    fixed = _check_consistent(report)
    assert set(report.rejected) <= {"not_aligned", "fix_type"}  # a gap > 15 s drops EKF3 to AID_NONE
    assert all(r.reject_reason is None or r.reject_reason.startswith("EKF3 not using GPS") for r in fixed)


def test_a_looser_check_scale_accepts_fixes(short_flight):
    report = replay(FolderCsvSequence(short_flight), SENECA / "ortho_0p30m.tif", localizer="ncc",
                    autopilot_params={"EK3_CHECK_SCALE": 1000, "EK3_GPS_CHECK": 31 & ~2,  # HDOP check off
                                      "EMU_PREARM_GPS_CHECKS": 1})
    _check_consistent(report)
    assert report.accepted_fixes == report.fixes > 0 and report.rejected == {}


def test_px4_flavour_ignores_every_gps_input(short_flight):
    report = replay(FolderCsvSequence(short_flight), SENECA / "ortho_0p30m.tif", localizer="ncc", autopilot="px4")
    _check_consistent(report)
    assert report.accepted_fixes == 0 and report.rejected == {"no_handler": report.fixes}


def test_report_json_and_summary_have_the_acceptance_fields(short_flight, tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["replay", str(short_flight), "--map", str(SENECA / "ortho_0p30m.tif"), "--report", str(out)]) == 0
    data = json.loads((out / "report.json").read_text())
    for key in ("accepted_fixes", "rejected", "accepted_error_m", "accepted_within_m", "autopilot", "fixes"):
        assert key in data
    assert isinstance(data["rejected"], dict) and data["accepted_fixes"] <= data["fixes"]
    # no --output: the stack's recommended one, ODOMETRY through ExternalNav
    assert data["output"] == "odometry" and data["autopilot_params"] == {"VISO_TYPE": 1, "EK3_SRC1_POSXY": 6}
    assert {"accepted", "reject_reason"} <= set(data["per_frame"][0])
    assert "accepted by autopilot (ardupilot rules)" in capsys.readouterr().out
