"""The localizer alone: each frame of a sequence localized against one map window near its truth, with no filter,
no gate and no track, so that what the localizer can do on a flight is measured apart from what the service makes
of it.

Definition (what :func:`localizer_alone` does for every frame):

- the view: the frame prepared as the daemon prepares it (:func:`navsvc.preprocess.prepare_view`, the camera of the
  sequence's field of view, the frame's yaw, roll, pitch and height above ground); a frame the daemon would skip
  (camera tilted beyond ``max_tilt_deg``) or cannot read is a miss;
- the window centre: the frame's truth moved ``offset_m`` (default 20 m, the order of the prior error while
  tracking) along a geodesic in a bearing drawn uniformly at random, from a generator seeded with ``seed`` (one
  bearing per frame, in frame order, so a run is repeatable and every localizer sees the same windows);
- the window side: the estimator's own tracking-window rule (:func:`navsvc.tracking.single_window`:
  ``2 n_sigma_window sigma + footprint`` clamped into the estimator's side bounds for this localizer, read from an
  :class:`navsvc.estimator.Estimator` built on the map), with ``sigma`` = ``offset_m``; with the default
  configuration this is ``search_side_m`` (300 m) for a footprint under 180 m. A window partly off the map is
  searched as the map returns it (off-map pixels invalid); one with no map pixel at all is a miss;
- a frame counts when the localizer returns a fix (any confidence: the confidence is recorded, not gated) whose
  geodesic error from the truth is below ``within_m`` (default 10 m).

``rate`` = counted frames / all frames.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pyproj import Geod

from maps import MapError, Mosaic
from navsvc.camera import CameraModel, read_image
from navsvc.config import EstimatorConfig, NavConfig
from navsvc.errors import FrameError
from navsvc.estimator import Estimator
from navsvc.localizers import create_localizer
from navsvc.preprocess import prepare_view
from navsvc.tracking import single_window

from .errors import SequenceError, SimConfigError
from .scoring import geodesic_error_m
from .sequence import Sequence, SequenceItem

log = logging.getLogger(__name__)

_GEOD = Geod(ellps="WGS84")


@dataclass(frozen=True)
class AloneConfig:
    """The window's displacement from the truth (m), the seed of its bearings, and the error threshold (m)."""

    offset_m: float = 20.0
    seed: int = 0
    within_m: float = 10.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.offset_m) and self.offset_m >= 0):
            raise SimConfigError(f"localizer-alone offset must be >= 0 m, got {self.offset_m!r}")
        if not (math.isfinite(self.within_m) and self.within_m > 0):
            raise SimConfigError(f"localizer-alone threshold must be > 0 m, got {self.within_m!r}")


@dataclass(frozen=True)
class AloneFrame:
    """One frame: the bearing of the window centre from the truth (degrees clockwise from north), the window side
    (m) and map share, and the fix's error (m), confidence and the localizer's 1-sigma (m) (``None`` each without a
    fix)."""

    index: int
    bearing_deg: float
    window_side_m: float | None
    valid_fraction: float | None
    error_m: float | None
    confidence: float | None
    sigma_m: float | None = None


@dataclass(frozen=True)
class AloneResult:
    """The pass over one sequence with one localizer; ``rate`` = ``within`` / ``frames``."""

    localizer: str
    offset_m: float
    seed: int
    within_m: float
    frames: int
    fixes: int
    within: int
    rate: float
    median_error_m: float | None
    median_window_side_m: float | None
    wall_s: float
    per_frame: tuple[AloneFrame, ...]

    def good_indices(self) -> frozenset[int]:
        """The frames whose fix is within ``within_m``."""
        return frozenset(f.index for f in self.per_frame if f.error_m is not None and f.error_m < self.within_m)


def _displaced(item: SequenceItem, bearing_deg: float, offset_m: float) -> tuple[float, float]:
    lon, lat, _ = _GEOD.fwd(item.truth_lon_deg, item.truth_lat_deg, bearing_deg, offset_m)
    return float(lat), float(lon)


def _frame(est: Estimator, item: SequenceItem, bearing_deg: float, alone: AloneConfig) -> AloneFrame:
    cfg = est.config
    miss = AloneFrame(item.index, bearing_deg, None, None, None, None)
    try:
        image = read_image(item.image_path)
    except FrameError as exc:
        log.warning("localizer alone: %s", exc)
        return miss
    view = prepare_view(image, est.camera, item.yaw_deg, item.roll_deg, item.pitch_deg, item.alt_agl_m,
                        cfg.max_tilt_deg, out_px=cfg.view_px)
    if view is None:
        return miss
    side_m = single_window(0.0, 0.0, alone.offset_m, cfg.n_sigma_window, view.footprint_m, est.side_lo_m,
                           est.side_hi_m).side_m
    lat, lon = _displaced(item, bearing_deg, alone.offset_m)
    try:
        window = est.mosaic.crop(lat, lon, side_m, est.localizer.window_px(side_m))
    except MapError as exc:
        log.info("localizer alone: frame %d: no map window: %s", item.index, exc)
        return dataclasses.replace(miss, window_side_m=side_m, valid_fraction=0.0)
    fix = est.localizer.localize(view, window)
    if fix is None:
        return dataclasses.replace(miss, window_side_m=side_m, valid_fraction=window.valid_fraction)
    fix_lat, fix_lon = window.pixel_to_latlon(fix.row, fix.col)
    error_m = geodesic_error_m(float(fix_lat), float(fix_lon), item.truth_lat_deg, item.truth_lon_deg)
    return AloneFrame(item.index, bearing_deg, side_m, window.valid_fraction, error_m, float(fix.confidence),
                      float(fix.sigma_m))


def estimator_setup(sequence: Sequence, localizer: str, config: NavConfig | None,
                    hfov_deg: float | None) -> tuple[NavConfig, float, EstimatorConfig, dict]:
    """The config, the camera's field of view (``hfov_deg``, else the sequence's), the estimator config with it and
    the localizer's options (``[localizer.options]`` when ``config`` names this localizer) for a run outside the
    daemon; :class:`SequenceError` without a field of view."""
    hfov = hfov_deg if hfov_deg is not None else sequence.hfov_deg
    if hfov is None:
        raise SequenceError(f"{sequence.name}: camera field of view unknown: give --hfov-deg or a camera.json")
    base = config or NavConfig()
    options = dict(base.localizer.options) if base.localizer.name == localizer else {}
    return base, float(hfov), dataclasses.replace(base.estimator, hfov_deg=float(hfov)), options


def localizer_alone(sequence: Sequence, map_path: str | Path, localizer: str = "ncc",
                    hfov_deg: float | None = None, config: NavConfig | None = None,
                    alone: AloneConfig | None = None) -> AloneResult:
    """Localize every frame of ``sequence`` on its own (see the module docstring) and count those within
    ``alone.within_m``."""
    alone = alone or AloneConfig()
    base, hfov, est_cfg, options = estimator_setup(sequence, localizer, config, hfov_deg)
    items = list(sequence)
    rng = np.random.default_rng(alone.seed)
    bearings = rng.uniform(0.0, 360.0, size=len(items))
    t0 = time.perf_counter()
    with Mosaic(map_path, in_memory_mb=base.map.in_memory_mb) as mosaic, \
            create_localizer(localizer, **options) as loc:
        camera = CameraModel.from_config(dataclasses.replace(base.camera, hfov_deg=float(hfov)))
        est = Estimator(mosaic, loc, est_cfg, camera=camera)
        frames = tuple(_frame(est, item, float(b), alone) for item, b in zip(items, bearings))
    wall_s = time.perf_counter() - t0
    errors = [f.error_m for f in frames if f.error_m is not None]
    within = sum(1 for e in errors if e < alone.within_m)
    sides = [f.window_side_m for f in frames if f.window_side_m is not None]
    result = AloneResult(
        localizer=localizer, offset_m=alone.offset_m, seed=alone.seed, within_m=alone.within_m, frames=len(frames),
        fixes=len(errors), within=within, rate=within / len(frames) if frames else 0.0,
        median_error_m=float(np.median(errors)) if errors else None,
        median_window_side_m=float(np.median(sides)) if sides else None, wall_s=wall_s, per_frame=frames)
    log.info("%s: localizer %s alone: %d of %d frames within %g m (window %s m, %.1f s)", sequence.name, localizer,
             within, len(frames), alone.within_m, result.median_window_side_m, wall_s)
    return result
