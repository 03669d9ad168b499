"""On the embedded Seneca replay (the real daemon over UDP to the emulator): the demo stays good, and the reported
1-sigma (GPS_INPUT horiz_accuracy) is at least 2/3 and at most 2.5 times the measured RMS error: with the integrity
monitor withholding the fixes likely to be false, the sent ones are mostly true and their sigma keeps the allowance
for a false match in the gate (README "Track integrity": with report_scale 0.7 one would be beyond 3 sigma).
Slow (~30-60 s)."""

from __future__ import annotations

import math

import pytest

from sim.replay import replay
from sim.sequence import FolderCsvSequence
from tests.conftest import SENECA


@pytest.mark.timeout(300)
def test_reported_sigma_matches_the_measured_rms_error_on_the_seneca_replay():
    report = replay(FolderCsvSequence(SENECA), SENECA / "ortho_0p30m.tif", localizer="ncc")
    fixed = [r for r in report.per_frame if r.fixed]
    assert report.daemon_errors == 0 and len(fixed) >= 80
    rms_err = math.sqrt(sum(r.error_m ** 2 for r in fixed) / len(fixed))
    rms_sigma = math.sqrt(sum(r.sigma_m ** 2 for r in fixed) / len(fixed))
    assert 1 / 1.5 <= rms_sigma / rms_err <= 2.5, (rms_sigma, rms_err)
    assert all(r.error_m <= 3 * r.sigma_m for r in fixed)
    # within 10 m of all frames: 62 % before the integrity monitor withheld the risky fixes, 49 % with it
    assert report.error_m["median"] < 10.0 and report.within_m["10"] >= 0.45
