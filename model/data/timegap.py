"""Appearance change over time between a satellite map and a later drone flight (season, sun, land use, sensor).

A real map is years older than the flight: vegetation is in another season, the sun stood elsewhere (other
shadows), buildings were built or removed, forest cleared and fields ploughed, the haze and the sensor's colours
differ. These functions make such changes on an RGB uint8 H x W x 3 image (arrays indexed (row, col), row 0 the
north edge of a north-up window); spatial fields are H x W float32 in [0, 1]. Appearance only: no pixel moves.

:func:`apply_time_gap` draws them from a :class:`~model.data.augment.ShiftProfile`'s ``time_*`` fields and is applied
to the *satellite window* of a pair only. The map is the older record of the ground; the UAV view stands for today
and gets the camera's own shift (``augment.apply_shift``). Changing one view makes the two differ in content, as
real pairs do (a change made to both alike would teach nothing), and the window is the larger view, so the smooth
fields and the changed patches keep realistic sizes in it. Nothing is drawn from the Generator for an operation
whose probability (or count) is 0, so profiles without a time gap render exactly as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from model.errors import DataError

from .augment import ShiftProfile


@dataclass(frozen=True, eq=False)
class LabStats:
    """Per-channel mean and standard deviation of an image in CIE L*a*b* (OpenCV float: L* in [0, 100])."""

    mean: np.ndarray  # (3,) float64
    std: np.ndarray  # (3,) float64


def _check_rgb(image: np.ndarray) -> None:
    if not (isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3):
        desc = f"{image.dtype} {image.shape}" if isinstance(image, np.ndarray) else type(image).__name__
        raise DataError(f"expected an RGB uint8 H x W x 3 image, got {desc}")


def _as_float(image: np.ndarray) -> np.ndarray:
    _check_rgb(image)
    return image.astype(np.float32) / 255.0


def _to_uint8(img: np.ndarray) -> np.ndarray:
    return np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)


def _check_unit(name: str, value: float, lo: float = 0.0, hi: float = 1.0) -> None:
    if not lo <= value <= hi:
        raise DataError(f"{name} must be in [{lo}, {hi}], got {value!r}")


def lab_stats(image: np.ndarray, valid: np.ndarray | None = None, max_px: int = 250_000) -> LabStats:
    """L*a*b* mean/std over the ``valid`` pixels of ``image`` (all if None), on a regular subsample of at most
    about ``max_px`` pixels (a whole map is summarised once, cheaply)."""
    _check_rgb(image)
    stride = max(1, math.ceil(math.sqrt(image.shape[0] * image.shape[1] / max_px)))
    lab = cv2.cvtColor(_as_float(np.ascontiguousarray(image[::stride, ::stride])), cv2.COLOR_RGB2Lab)
    mask = None if valid is None else np.ascontiguousarray(valid[::stride, ::stride]).astype(np.uint8)
    if mask is not None and not mask.any():
        raise DataError(f"no valid pixel to take colour statistics from (image {image.shape})")
    mean, std = cv2.meanStdDev(lab, mask=mask)
    return LabStats(mean=mean.ravel(), std=std.ravel())


def colour_transfer(image: np.ndarray, target: LabStats, strength: float = 1.0,
                    max_shift: tuple[float, float, float] = (20.0, 8.0, 8.0), max_ratio: float = 1.6) -> np.ndarray:
    """Reinhard colour transfer: the image's L*a*b* channels moved to ``target``'s mean and std, blended with the
    original by ``strength`` in [0, 1] (1 = full transfer). The mean moves at most ``max_shift`` (L*, a*, b*) and
    each std changes at most ``max_ratio`` times, so a forest stays a plausible colour (an unbounded transfer to a
    red-soil map turns conifers maroon)."""
    _check_unit("strength", strength)
    if not max_ratio >= 1.0:
        raise DataError(f"max_ratio must be >= 1, got {max_ratio!r}")
    lab = cv2.cvtColor(_as_float(image), cv2.COLOR_RGB2Lab)
    mean, std = (v.ravel() for v in cv2.meanStdDev(lab))
    ratio = np.clip(target.std / np.maximum(std, 1e-3), 1.0 / max_ratio, max_ratio)
    goal = mean + np.clip(target.mean - mean, -np.asarray(max_shift), np.asarray(max_shift))
    moved = (lab - mean.astype(np.float32)) * ratio.astype(np.float32) + goal.astype(np.float32)
    out = lab + np.float32(strength) * (moved - lab)
    out[..., 0] = np.clip(out[..., 0], 0.0, 100.0)
    return _to_uint8(cv2.cvtColor(out, cv2.COLOR_Lab2RGB))


def smooth_field(shape: tuple[int, int], cells: int, rng: np.random.Generator) -> np.ndarray:
    """A smooth random H x W field in [0, 1]: a ``cells`` x ``cells`` grid of uniform values, cubic-upsampled."""
    h, w = shape
    grid = rng.uniform(size=(max(2, cells), max(2, cells))).astype(np.float32)
    field = cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
    lo, hi = float(field.min()), float(field.max())
    return (field - lo) / (hi - lo) if hi > lo else np.full((h, w), 0.5, np.float32)


def vegetation_weight(image: np.ndarray) -> np.ndarray:
    """How vegetation-like each pixel is, in [0, 1]: green clearly above both red and blue."""
    img = _as_float(image)
    excess = img[..., 1] - np.maximum(img[..., 0], img[..., 2])
    return np.clip((excess - 0.01) * 12.0, 0.0, 1.0)


def season_change(image: np.ndarray, amount: float, rng: np.random.Generator, cells: int = 4) -> np.ndarray:
    """Vegetation moved towards another season: ``amount`` < 0 dry (hue to yellow-brown, paler, brighter),
    > 0 lush (hue to deep green, more saturated, darker); |amount| <= 1 is the strength, modulated over the image
    by a smooth random field (a season does not change every field alike)."""
    _check_unit("amount", amount, -1.0, 1.0)
    img = _as_float(image)
    w = vegetation_weight(image) * smooth_field(image.shape[:2], cells, rng) * np.float32(abs(amount))
    hue, sat, val = (38.0, 0.75, 1.3) if amount < 0 else (105.0, 1.35, 0.8)
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)  # H in degrees [0, 360), S and V in [0, 1]
    hsv[..., 0] += w * (np.float32(hue) - hsv[..., 0])
    hsv[..., 1] = np.clip(hsv[..., 1] * (1.0 + w * np.float32(sat - 1.0)), 0.0, 1.0)
    hsv[..., 2] = np.clip(hsv[..., 2] * (1.0 + w * np.float32(val - 1.0)), 0.0, 1.0)
    return _to_uint8(cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB))


def _shift(field: np.ndarray, drow: float, dcol: float) -> np.ndarray:
    """``field`` sampled at (row + drow, col + dcol), edges replicated."""
    m = np.float32([[1, 0, dcol], [0, 1, drow]])
    return cv2.warpAffine(field, m, field.shape[::-1], flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE)


def sun_change(image: np.ndarray, azimuth_deg: float, strength: float, shadow_px: float) -> np.ndarray:
    """The image as lit by a sun at ``azimuth_deg`` (clockwise from north = up), ``strength`` in [0, 1]: the
    darkest areas (the old shadows) lifted, relief shading from the smoothed luminance taken as a surface, and
    shadows up to ``shadow_px`` long cast away from the sun by tall-looking things (small bright blobs such as
    roofs, dark vegetation such as tree crowns)."""
    _check_unit("strength", strength)
    img = _as_float(image)
    h, w = img.shape[:2]
    lum = cv2.GaussianBlur(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), (0, 0), 1.0)
    dark = float(np.percentile(lum[::3, ::3], 15))
    lift = np.clip(1.0 - lum / max(dark, 1e-3), 0.0, 1.0) if dark > 0.02 else np.zeros_like(lum)
    a = math.radians(azimuth_deg)
    sun_r, sun_c = -math.cos(a), math.sin(a)  # towards the sun, in (row, col)
    f = 4 if min(h, w) >= 128 else 1  # the relief is smooth: computed at 1/f of the resolution
    surface = cv2.GaussianBlur(cv2.resize(lum, (w // f, h // f), interpolation=cv2.INTER_AREA), (0, 0),
                               max(2.0, max(h, w) / 30.0) / f)
    slope = (cv2.Sobel(surface, cv2.CV_32F, 0, 1, scale=0.125) * sun_r
             + cv2.Sobel(surface, cv2.CV_32F, 1, 0, scale=0.125) * sun_c)  # luminance per px towards the sun
    slope = cv2.resize(slope, (w, h), interpolation=cv2.INTER_LINEAR)
    relief = np.clip(-slope / max(float(np.percentile(np.abs(slope[::3, ::3]), 95)), 0.01 * f), -1.0, 1.0)
    k = max(3, int(max(h, w) / 6)) | 1
    roofs = cv2.morphologyEx(lum, cv2.MORPH_TOPHAT, cv2.getStructuringElement(cv2.MORPH_RECT, (k, k)))
    trees = vegetation_weight(image) * np.clip((0.45 - lum) / 0.25, 0.0, 1.0)
    height = np.maximum(np.clip(roofs / 0.15, 0.0, 1.0), trees) * np.float32(shadow_px)  # px, sun at 45 deg
    steps = np.linspace(0.0, shadow_px, 9)[1:]
    cast = np.full_like(height, -np.inf)
    for t in steps:  # a point is in shadow if something towards the sun rises above the sun's ray
        np.maximum(cast, _shift(height, t * sun_r, t * sun_c) - np.float32(t), out=cast)
    cast -= height
    shadow = cv2.GaussianBlur(np.clip(cast / 2.0, 0.0, 1.0), (0, 0), 1.0)
    s = np.float32(strength)
    gain = (1.0 + s * 0.6 * lift) * (1.0 + s * 0.2 * relief) * (1.0 - s * 0.55 * shadow)
    return _to_uint8(np.clip(img * gain[..., None], 0.0, 1.0))


def haze_field(image: np.ndarray, amount: float, rng: np.random.Generator, cells: int = 3) -> np.ndarray:
    """A veil of bright, slightly blue air light, up to ``amount`` in [0, 1] and thicker where a smooth random
    field is high (haze over a map is rarely even)."""
    _check_unit("amount", amount)
    img = _as_float(image)
    veil = (np.float32(amount) * (0.3 + 0.7 * smooth_field(image.shape[:2], cells, rng)))[..., None]
    air = np.float32(rng.uniform(0.7, 0.92)) + np.float32([0.0, 0.015, 0.04])
    return _to_uint8(img * (1.0 - veil) + veil * air)


# patch kinds: a texture crop (removed building, other cover), a bare or ploughed field, a new building;
# each kind's side range as a fraction of the image side (a 384 px window covers about 180 to 460 m)
PATCH_KINDS = ("texture", "field", "roof")
PATCH_SIDES = ((0.08, 0.3), (0.12, 0.4), (0.03, 0.09))


def _patch_texture(kind: str, ph: int, pw: int, source: np.ndarray, step: float, rng: np.random.Generator
                   ) -> np.ndarray:
    """A ph x pw float RGB texture of a patch kind (:data:`PATCH_KINDS`); ``step`` source px per patch px."""
    if kind == "texture":
        sh, sw = min(source.shape[0], max(1, round(ph * step))), min(source.shape[1], max(1, round(pw * step)))
        r0, c0 = int(rng.integers(0, source.shape[0] - sh + 1)), int(rng.integers(0, source.shape[1] - sw + 1))
        crop = source[r0:r0 + sh, c0:c0 + sw]
        return cv2.resize(crop, (pw, ph), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
    rr, cc = np.mgrid[0:ph, 0:pw].astype(np.float32)
    theta = rng.uniform(0.0, math.pi)
    along = rr * np.float32(math.cos(theta)) + cc * np.float32(math.sin(theta))
    if kind == "field":
        base = rng.choice([[0.47, 0.38, 0.28], [0.62, 0.56, 0.36], [0.38, 0.46, 0.24]]) * rng.uniform(0.8, 1.15)
        furrows = 1.0 + rng.uniform(0.02, 0.1) * np.sin(along * np.float32(2 * math.pi / rng.uniform(3.0, 8.0)))
        grain = 1.0 + cv2.GaussianBlur(rng.normal(0.0, 0.1, (ph, pw)).astype(np.float32), (0, 0), 1.0)
        moisture = 0.9 + 0.2 * smooth_field((ph, pw), 3, rng)
        return np.float32(base) * (furrows * grain * moisture)[..., None]
    base = rng.choice([[0.55, 0.55, 0.57], [0.58, 0.33, 0.26], [0.3, 0.3, 0.32], [0.8, 0.8, 0.78]])
    face = np.where(along > np.median(along), 1.0, rng.uniform(0.65, 0.9)).astype(np.float32)  # gable roof
    return np.float32(base) * rng.uniform(0.85, 1.15) * face[..., None]


def patch_change(image: np.ndarray, n: int, rng: np.random.Generator, source: np.ndarray | None = None,
                 step: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` rotated rectangles or ellipses replaced, with feathered edges, by a crop of ``source`` (default the
    image itself; ``step`` source px per image px), a bare/ploughed field, or a new building with its shadow
    (sides: :data:`PATCH_SIDES`). Returns (image, alpha): alpha H x W in [0, 1] is exactly 0 where nothing
    changed (those pixels keep their values)."""
    img = _as_float(image)
    src = image if source is None else source
    _check_rgb(src)
    h, w = img.shape[:2]
    alpha_all = np.zeros((h, w), np.float32)
    sun = rng.uniform(0.0, 2 * math.pi)  # one sun for the new buildings' shadows
    for _ in range(int(n)):
        k = int(rng.integers(len(PATCH_KINDS)))
        kind = PATCH_KINDS[k]
        ph = min(h, max(6, int(rng.uniform(*PATCH_SIDES[k]) * h)))
        pw = min(w, max(6, int(ph * rng.uniform(0.6, 1.6))))
        r0, c0 = int(rng.integers(0, h - ph + 1)), int(rng.integers(0, w - pw + 1))
        tex = np.clip(_patch_texture(kind, ph, pw, src, step, rng), 0.0, 1.0)
        feather = float(np.clip(min(ph, pw) * (0.02 if kind == "roof" else 0.03), 0.6, 3.0))  # edges stay crisp
        fill = 0.65 if kind == "roof" else 0.9  # a roof leaves room in its box for its shadow
        box = ((pw / 2.0, ph / 2.0), (max(1.0, pw * fill - 4 * feather), max(1.0, ph * fill - 4 * feather)),
               rng.uniform(-20.0, 20.0))
        mask = np.zeros((ph, pw), np.float32)
        if kind == "texture" and rng.uniform() < 0.5:  # a round clearing or copse; fields and roofs are polygons
            cv2.ellipse(mask, box, 1.0, -1)
        else:
            cv2.fillConvexPoly(mask, np.round(cv2.boxPoints(box)).astype(np.int32), 1.0)
        cover = cv2.GaussianBlur(mask, (0, 0), feather)
        cover[cover < 1e-3] = 0.0
        region, changed = img[r0:r0 + ph, c0:c0 + pw], cover
        if kind == "roof":
            d = 0.15 * min(ph, pw)
            shade = _shift(cover, -d * math.cos(sun), -d * math.sin(sun))
            region, changed = region * (1.0 - 0.5 * shade)[..., None], np.maximum(cover, shade)
        img[r0:r0 + ph, c0:c0 + pw] = region + cover[..., None] * (tex - region)
        alpha_all[r0:r0 + ph, c0:c0 + pw] = np.maximum(alpha_all[r0:r0 + ph, c0:c0 + pw], changed)
    return np.where(alpha_all[..., None] > 0, _to_uint8(img), image), alpha_all


def apply_time_gap(image: np.ndarray, profile: ShiftProfile, rng: np.random.Generator,
                   targets: Sequence[LabStats] = (), sources: Sequence[np.ndarray] = (), step: float = 1.0
                   ) -> np.ndarray:
    """The time-gap part of ``profile`` applied to an RGB uint8 image, in the order things happen: changed
    patches (texture from one of ``sources``, ``step`` source px per image px), season, sun, haze, then the colour
    of another map (one of ``targets``, its statistics jittered). Returns ``image`` itself if nothing applied."""
    p, out = profile, image
    side = max(image.shape[:2])
    if p.time_patches > 0:
        n = int(rng.integers(0, p.time_patches + 1))
        if n:
            src = sources[int(rng.integers(len(sources)))] if sources else None
            out, _ = patch_change(out, n, rng, src, step)
    if p.time_season > 0 and rng.uniform() < p.time_season:
        amount = rng.uniform(0.4, 1.0) * p.time_season_strength * (1.0 if rng.uniform() < 0.5 else -1.0)
        out = season_change(out, float(np.clip(amount, -1.0, 1.0)), rng)
    if p.time_sun > 0 and rng.uniform() < p.time_sun:
        out = sun_change(out, rng.uniform(0.0, 360.0), min(1.0, rng.uniform(0.4, 1.0) * p.time_sun_strength),
                         rng.uniform(0.01, 0.04) * side)
    if p.time_haze > 0:
        out = haze_field(out, min(1.0, rng.uniform(0.0, p.time_haze)), rng)
    if p.time_colour > 0 and targets and rng.uniform() < p.time_colour:
        t = targets[int(rng.integers(len(targets)))]
        jittered = LabStats(mean=t.mean + rng.normal(0.0, 1.0, 3) * [4.0, 3.0, 3.0],
                            std=t.std * rng.uniform(0.8, 1.25, 3))
        out = colour_transfer(out, jittered, min(1.0, rng.uniform(0.5, 1.0) * p.time_colour_strength))
    return out


class TimeGapPool:
    """What the time gap of a sampler's window needs from the other maps: each raster's L*a*b* statistics and
    image (a texture source), kept once; :meth:`apply` draws from the maps other than the window's own."""

    def __init__(self, images: Sequence[np.ndarray], valids: Sequence[np.ndarray]):
        if len(images) != len(valids) or not images:
            raise DataError(f"need one valid mask per image and at least one image, got {len(images)} images and "
                            f"{len(valids)} masks")
        self.images = list(images)
        self.stats = [lab_stats(im, v) if v.any() else None for im, v in zip(images, valids)]

    def apply(self, image: np.ndarray, raster_index: int, profile: ShiftProfile, rng: np.random.Generator,
              step: float = 1.0) -> np.ndarray:
        """:func:`apply_time_gap` on a window of raster ``raster_index`` (``step`` raster px per window px); the
        colours and textures come from the other rasters (from its own if it is the only one)."""
        others = [i for i in range(len(self.images)) if i != raster_index] or [raster_index]
        return apply_time_gap(image, profile, rng, [self.stats[i] for i in others if self.stats[i] is not None],
                              [self.images[i] for i in others], step)
