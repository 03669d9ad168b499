"""On-the-fly UAV-view / satellite-window pairs rendered from in-memory ground rasters (unlimited, no files).

Geometry (raster index coordinates: the centre of pixel (r, c) is at (r, c); "continuous" = index + 0.5):
- a UAV position is drawn uniformly over the raster's valid area;
- the UAV view is a nadir view of a ``footprint_m`` square around it, rotated by a yaw error, scaled by a scale
  error and keystoned by a small tilt (a homography), then photometrically shifted (``augment``);
- the satellite window has a side drawn in ``sat_side_m`` (with ``matched_scale``: the side at which the window has the
  view's ground resolution, ``footprint * sat_px / uav_px``, as a localizer that knows the footprint feeds it) and its
  centre offset from the UAV position uniformly
  within +-``max_offset_frac`` of the side (the authors' crop rule); off-map and masked pixels are filled with the
  map's mean colour;
- with a profile's ``time_*`` fields the satellite window is changed as the ground changes over the years
  (``timegap``: season, sun, changed patches, haze, another map's colours), appearance only;
- with the profile's ``domain_colour`` probability both views are then moved into one other colour space.
``gt_rc`` is the UAV position in the window as (row, col) fractions of (H - 1, W - 1), the losses' convention.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np
import torch

from model.errors import DataError

from .augment import ShiftProfile, apply_domain, apply_shift, draw_domain, get_profile
from .raster import GroundRaster
from .timegap import TimeGapPool


@dataclass(frozen=True, eq=False)
class Pair:
    uav: np.ndarray  # uav_px x uav_px x 3 uint8, north-up up to the yaw error
    sat: np.ndarray  # sat_px x sat_px x 3 uint8, north-up
    gt_rc: np.ndarray  # (2,) float: (row, col) / (sat_px - 1)
    raster: str
    sat_side_m: float
    footprint_m: float
    uav_rc: tuple[float, float]  # UAV position, raster index coordinates
    sat_center_rc: tuple[float, float]  # window centre, raster index coordinates


class _Pyramid:
    """A raster at 1x, 2x, 4x its resolution, so windows are sampled from a level no finer than twice theirs."""

    def __init__(self, raster: GroundRaster):
        self.raster = raster
        self.fill = raster.mean_colour().astype(np.float64)
        img = raster.image.copy()
        img[~raster.valid] = self.fill.astype(np.uint8)
        self.levels = [(1.0, img, raster.valid.astype(np.uint8))]
        for f in (2.0, 4.0):
            h, w = img.shape[:2]
            if min(h, w) / f < 64:
                break
            size = (int(w / f), int(h / f))
            self.levels.append((f, cv2.resize(img, size, interpolation=cv2.INTER_AREA),
                                cv2.resize(raster.valid.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)))

    def level(self, step_px: float) -> tuple[float, np.ndarray, np.ndarray]:
        """The coarsest level whose pixel is at most half a sample step (``step_px`` base pixels per sample)."""
        best = self.levels[0]
        for lv in self.levels:
            if lv[0] <= step_px / 1.5:
                best = lv
        return best


def _warp(pyr: _Pyramid, src_pts_base: np.ndarray, out_px: int, step_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Render ``out_px``^2 whose corner pixel centres map to ``src_pts_base`` (4 x 2, (x=col, y=row) index
    coordinates of the base level), with the fill colour outside; returns (image, valid mask)."""
    f, img, valid = pyr.level(step_px)
    # base index -> level index: level continuous = base continuous / f
    src = ((src_pts_base + 0.5) / f - 0.5).astype(np.float32)
    n = out_px - 1
    dst = np.float32([[0, 0], [n, 0], [n, n], [0, n]])
    h = cv2.getPerspectiveTransform(dst, src)
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    fill = tuple(float(v) for v in pyr.fill)
    out = cv2.warpPerspective(img, h, (out_px, out_px), flags=flags, borderMode=cv2.BORDER_CONSTANT,
                              borderValue=fill)
    ok = cv2.warpPerspective(valid, h, (out_px, out_px), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out, ok > 0


def square_corners(center_rc: tuple[float, float], side_px: float, out_px: int, yaw_deg: float = 0.0,
                   scale: float = 1.0) -> np.ndarray:
    """(x, y) base-index coordinates of the centres of the 4 corner pixels (TL, TR, BR, BL) of an ``out_px``
    square of ground side ``side_px`` base pixels centred at ``center_rc``, its up direction rotated
    ``yaw_deg`` clockwise from north."""
    half = side_px * scale * (out_px - 1) / out_px / 2.0
    local = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])  # (x right, y down)
    a = math.radians(yaw_deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    pts = local @ rot.T
    return pts + np.array([center_rc[1], center_rc[0]])


def render_window(pyr: _Pyramid, center_rc: tuple[float, float], side_m: float, out_px: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """A north-up window (image, valid) of ground side ``side_m`` centred at raster index ``center_rc``."""
    side_px = side_m / pyr.raster.m_per_px
    return _warp(pyr, square_corners(center_rc, side_px, out_px), out_px, side_px / out_px)


class PairSampler:
    """Draws :class:`Pair` s from ``rasters`` (weighted by valid area)."""

    def __init__(self, rasters: Sequence[GroundRaster], profile: str | ShiftProfile = "hard", uav_px: int = 96,
                 sat_px: int = 384, footprint_m: tuple[float, float] = (60.0, 140.0),
                 sat_side_m: tuple[float, float] = (180.0, 463.0), max_offset_frac: float = 0.425,
                 matched_scale: bool = False):
        if not rasters:
            raise DataError("no rasters to sample pairs from")
        self.pyramids = [_Pyramid(r) for r in rasters]
        area = np.array([float(r.valid.sum()) * r.m_per_px ** 2 for r in rasters])
        if area.sum() <= 0:
            raise DataError("the rasters have no valid pixel")
        self.weights = area / area.sum()
        self.profile = get_profile(profile) if isinstance(profile, str) else profile
        self.uav_px, self.sat_px = int(uav_px), int(sat_px)
        self.footprint_m, self.sat_side_m = footprint_m, sat_side_m
        self.max_offset_frac = float(max_offset_frac)
        self.matched_scale = bool(matched_scale)
        self._valid_idx = [np.flatnonzero(r.valid.ravel()) for r in rasters]
        self._time = (TimeGapPool([pyr.levels[0][1] for pyr in self.pyramids], [r.valid for r in rasters])
                      if self.profile.has_time_gap else None)

    def sample(self, rng: np.random.Generator) -> Pair:
        for _ in range(50):
            pair = self._try(rng)
            if pair is not None:
                return pair
        raise DataError("could not draw a pair with a valid UAV footprint in 50 tries (maps too small?)")

    def _try(self, rng: np.random.Generator) -> Pair | None:
        k = int(rng.choice(len(self.pyramids), p=self.weights))
        pyr = self.pyramids[k]
        r = pyr.raster
        m = r.m_per_px
        idx = int(rng.choice(self._valid_idx[k]))
        row, col = divmod(idx, r.shape[1])
        centre = (row + rng.uniform(-0.5, 0.5), col + rng.uniform(-0.5, 0.5))
        p = self.profile
        foot_px = rng.uniform(*self.footprint_m) / m
        corners = square_corners(centre, foot_px, self.uav_px, yaw_deg=rng.uniform(-p.yaw_deg, p.yaw_deg),
                                 scale=1.0 + rng.uniform(-p.scale_frac, p.scale_frac))
        corners = corners + rng.uniform(-1, 1, corners.shape) * math.tan(math.radians(p.tilt_deg)) * foot_px / 2
        uav, uav_ok = _warp(pyr, corners, self.uav_px, foot_px / self.uav_px)
        if uav_ok.mean() < 0.98:
            return None
        # the ground point under the view's centre pixel is the UAV position (exact under the homography)
        n = self.uav_px - 1
        h = cv2.getPerspectiveTransform(np.float32([[0, 0], [n, 0], [n, n], [0, n]]), corners.astype(np.float32))
        cx, cy = cv2.perspectiveTransform(np.float32([[[n / 2.0, n / 2.0]]]), h)[0, 0]
        uav_rc = (float(cy), float(cx))
        side_m = rng.uniform(*self.sat_side_m)
        if self.matched_scale:  # the window at the view's ground resolution: side = footprint * sat_px / uav_px
            side_m = foot_px * m * self.sat_px / self.uav_px
        side_px = side_m / m
        off = rng.uniform(-self.max_offset_frac, self.max_offset_frac, 2) * side_px
        sat_c = (uav_rc[0] - off[0], uav_rc[1] - off[1])
        sat, _ = render_window(pyr, sat_c, side_m, self.sat_px)
        step = side_px / self.sat_px  # base pixels per window pixel
        gt_idx = np.array([(uav_rc[0] - sat_c[0]) / step + (self.sat_px - 1) / 2.0,
                           (uav_rc[1] - sat_c[1]) / step + (self.sat_px - 1) / 2.0])
        if self._time is not None:  # appearance only: the geometry above, gt_idx included, is final
            sat = self._time.apply(sat, k, p, rng, step)
        domain = draw_domain(p, rng)
        if domain is not None:
            uav, sat = apply_domain([uav, sat], domain, rng)
        uav = apply_shift(uav, p, rng)
        return Pair(uav=uav, sat=sat, gt_rc=gt_idx / (self.sat_px - 1), raster=r.name, sat_side_m=float(side_m),
                    footprint_m=float(foot_px * m), uav_rc=uav_rc, sat_center_rc=sat_c)

    def batch(self, n: int, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``n`` pairs as float tensors in [0, 1]: uav (n, 3, u, u), sat (n, 3, s, s), gt_rc (n, 2)."""
        pairs = [self.sample(rng) for _ in range(n)]
        return pairs_to_tensors(pairs)


def pairs_to_tensors(pairs: Sequence[Pair]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    uav = torch.from_numpy(np.stack([p.uav for p in pairs])).permute(0, 3, 1, 2).float().div_(255.0)
    sat = torch.from_numpy(np.stack([p.sat for p in pairs])).permute(0, 3, 1, 2).float().div_(255.0)
    gt = torch.from_numpy(np.stack([p.gt_rc for p in pairs])).float()
    return uav.contiguous(), sat.contiguous(), gt
