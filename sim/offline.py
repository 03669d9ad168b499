"""The estimator alone over a sequence: every frame through :class:`navsvc.estimator.Estimator` in-process, without
the daemon, the MAVLink link or the emulator, with the integrity beliefs recorded frame by frame.

It applies what the daemon applies (:func:`navsvc.integrity.good_fix` with ``[gps_input]`` ``min_confidence_3d``
and ``max_integrity_risk``) to say which frames would be *sent* as a good fix, and scores each against the
sequence's truth. The initial position is the first frame's truth (as the replay's GNSS), at the first frame's
time. Deterministic and several times faster than :func:`sim.replay.replay`, so that calibration
(:mod:`sim.calibration`) can replay many flights and maps; the replay stays the measure of record.

Frames: errors are distances in the mosaic's local ENU frame (metres).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from pathlib import Path

from maps import Mosaic
from navsvc.camera import CameraModel, read_image
from navsvc.config import NavConfig
from navsvc.errors import FrameError
from navsvc.estimator import Estimator
from navsvc.integrity import good_fix
from navsvc.localizers import create_localizer
from navsvc.telemetry import Telemetry

from .localizer_alone import estimator_setup
from .sequence import Sequence

log = logging.getLogger(__name__)

#: the autopilot clock at the sequence's start (as the replay's)
BOOT_OFFSET_US = 10_000_000


@dataclass(frozen=True)
class TrackFrame:
    """One frame: the state before and after, the outcome (``accepted`` / ``jump`` / ``gated`` / ``no_fix`` /
    ``map_edge`` / ``tilt`` / ``unreadable``), the best fix's confidence and error (m), the estimate's error and
    reported 1-sigma (m; ``None`` without an estimate), the integrity beliefs after the frame, and ``sent``; for an
    accepted or jumped-to fix its likelihood ratio false / true ``lr``, whether it followed a weak frame
    (``after_miss``, :data:`navsvc.integrity.WEAK_CONFIDENCE`), the windows searched, the innovation's squared
    Mahalanobis distance, and as how many calibrated windows the monitor priced its false-match rate
    (``rate_windows``, :attr:`navsvc.integrity.TrackIntegrity.last_windows`); the estimate's WGS84 position."""

    index: int
    t_s: float
    state_before: str
    state: str
    outcome: str
    confidence: float | None
    fix_error_m: float | None
    error_m: float | None
    sigma_m: float | None
    risk: float
    track_risk: float
    map_risk: float
    offset_risk: float
    sent: bool
    lr: float | None = None
    after_miss: bool = False
    windows: int = 0
    d2: float | None = None
    lat_deg: float | None = None  # the estimate, WGS84 (``None`` without one)
    lon_deg: float | None = None
    rate_windows: int = 1

    @property
    def beyond_3_sigma(self) -> bool:
        return self.sent and self.error_m is not None and self.sigma_m is not None and self.error_m > 3 * self.sigma_m


def run_track(sequence: Sequence, map_path: str | Path, localizer: str = "ncc", config: NavConfig | None = None,
              hfov_deg: float | None = None) -> tuple[TrackFrame, ...]:
    """Every frame of ``sequence`` through an estimator on ``map_path`` (module docstring)."""
    base, hfov, est_cfg, options = estimator_setup(sequence, localizer, config, hfov_deg)
    gps = base.gps_input
    out: list[TrackFrame] = []
    with Mosaic(map_path, in_memory_mb=base.map.in_memory_mb) as mosaic, \
            create_localizer(localizer, **options) as loc:
        camera = CameraModel.from_config(dataclasses.replace(base.camera, hfov_deg=float(hfov)))
        est = Estimator(mosaic, loc, est_cfg, camera=camera)
        for item in sequence:
            t_us = BOOT_OFFSET_US + item.t_us
            if not est.initialised:
                est.reset(item.truth_lat_deg, item.truth_lon_deg, t_us)
            before = str(est.state)
            try:
                image = read_image(item.image_path)
            except FrameError as exc:
                log.warning("offline: %s", exc)
                out.append(TrackFrame(item.index, item.t_us / 1e6, before, before, "unreadable", None, None, None,
                                      None, est.integrity.risk, est.integrity.track_risk, est.integrity.map_risk,
                                      est.integrity.offset_risk, False))
                continue
            tel = Telemetry(t_us, item.yaw_deg, item.roll_deg, item.pitch_deg, item.alt_agl_m, item.alt_msl_m)
            after_miss = bool(est.integrity.after_miss)
            estimate = est.process(image, t_us, tel)
            fixed = est.last_outcome in ("accepted", "jump")
            te, tn = (float(v) for v in mosaic.frame.to_enu(item.truth_lat_deg, item.truth_lon_deg))
            fix = est.last_fix_enu
            fix_err = None if fix is None else math.hypot(fix[0] - te, fix[1] - tn)
            err = sigma = None
            sent = False
            if estimate is not None:
                err = math.hypot(estimate.east_m - te, estimate.north_m - tn)
                sigma = float(estimate.sigma_m)
                sent = good_fix(estimate.state, estimate.confidence, estimate.integrity_risk, gps.min_confidence_3d,
                                gps.max_integrity_risk)
            integ = est.integrity
            out.append(TrackFrame(item.index, item.t_us / 1e6, before, str(est.state), est.last_outcome,
                                  None if fix is None else float(fix[2]), fix_err, err, sigma, float(integ.risk),
                                  float(integ.track_risk), float(integ.map_risk), float(integ.offset_risk), sent,
                                  float(integ.last_lr) if fixed else None, after_miss,
                                  int(est.last_windows), est.last_d2,
                                  None if estimate is None else float(estimate.lat_deg),
                                  None if estimate is None else float(estimate.lon_deg),
                                  int(integ.last_windows) if fixed else 1))
    return tuple(out)
