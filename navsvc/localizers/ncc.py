"""Normalised cross-correlation localizer (OpenCV ``matchTemplate``, TM_CCOEFF_NORMED).

The view is resampled to the window's ground resolution and slid over the window in grey levels, at a few
rotations around the telemetry's heading (``rotations_deg``: yaw error and camera-mount misalignment of a few
degrees are the norm, and on the Seneca flight searching +-10 deg lifts frames within 10 m from 68 % to 77 % with
a correct prior); the rotation with the highest peak wins. Confidence
compares the correlation peak with the strongest side lobe outside an exclusion disc around it: a unique peak gives
confidence near 1, a ridge (crop rows, a straight road) or a flat field gives near 0.

The rotations are correlated on ``threads`` worker threads (OpenCV releases the GIL, and one ``matchTemplate``
uses little more than one core): the same scores, about 1.8x sooner on two cores for the wide LOST windows. The
mask of placements to skip (off-map or flat) is one more task on them: with five rotations on two workers it fills
the slot the odd rotation leaves idle.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np

from maps import Window

from ..errors import ConfigError
from ..preprocess import UavView
from .base import Fix, Localizer, register_localizer


def _gray(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image


def _subpixel(score: np.ndarray, r: int, c: int) -> tuple[float, float]:
    """Parabolic refinement of an integer peak; stays on the integer peak at the border."""
    dr = dc = 0.0
    if 0 < r < score.shape[0] - 1:
        a, b, d = score[r - 1, c], score[r, c], score[r + 1, c]
        den = a - 2 * b + d
        if den < 0:
            dr = float(np.clip(0.5 * (a - d) / den, -0.5, 0.5))
    if 0 < c < score.shape[1] - 1:
        a, b, d = score[r, c - 1], score[r, c], score[r, c + 1]
        den = a - 2 * b + d
        if den < 0:
            dc = float(np.clip(0.5 * (a - d) / den, -0.5, 0.5))
    return r + dr, c + dc


def _placements_to_skip(img: np.ndarray, valid: np.ndarray, tpl_px: int, min_texture_std: float) -> np.ndarray | None:
    """Non-zero at the top-left placements (row, col) of a ``tpl_px`` template on ``img`` that touch an invalid
    (off-map) pixel or lie on a flat patch (grey-level std below ``min_texture_std``); ``None``: none to skip."""
    bad = None
    invalid = (~valid).astype(np.uint8)
    if invalid.any():  # a placement touching off-map pixels cannot be trusted
        bad = cv2.dilate(invalid, np.ones((tpl_px, tpl_px), np.uint8), anchor=(0, 0))
    if min_texture_std > 0:  # nor one on a flat map patch
        f = img.astype(np.float32)
        mean = cv2.boxFilter(f, -1, (tpl_px, tpl_px), anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)
        sq = cv2.boxFilter(f * f, -1, (tpl_px, tpl_px), anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)
        flat = (sq - mean * mean < min_texture_std ** 2).astype(np.uint8)
        bad = flat if bad is None else np.maximum(bad, flat)
    return bad


@register_localizer("ncc")
class NccLocalizer(Localizer):
    """Correlation of the scale-normalised view over the window.

    ``window_m_per_px``: working resolution; ``exclusion_frac``: side-lobe exclusion radius as a fraction of the
    template side; ``min_confidence``: below it no fix is returned; ``sigma_px``: 1-sigma error (DRMS) of a fully
    confident peak, in working pixels, the sigma growing as ``1 / confidence`` (2.0: the DRMS of true matches on
    the Seneca flight, ``python -m sim.calibration``; 0.84 of it on the held-out Caliterra and Garfield);
    ``min_texture_std``: grey-level standard deviation (0..255, at the working resolution) below which a view gives no
    fix and a map placement is not searched (flat terrain, a uniform map area: correlation there only matches noise);
    ``threads``: worker threads for the rotations (1: in the caller's thread).
    """

    def __init__(self, window_m_per_px: float = 0.75, exclusion_frac: float = 0.5, min_confidence: float = 0.05,
                 sigma_px: float = 2.0, rotations_deg: tuple[float, ...] = (-10.0, -5.0, 0.0, 5.0, 10.0),
                 min_texture_std: float = 2.0, threads: int = 2):
        if not (math.isfinite(min_texture_std) and min_texture_std >= 0):
            raise ConfigError(f"ncc min_texture_std must be >= 0 grey levels, got {min_texture_std!r}")
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ConfigError(f"ncc threads must be an integer >= 1, got {threads!r}")
        self.threads = threads
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix="ncc") if threads > 1 else None
        self.min_texture_std = float(min_texture_std)
        self.window_m_per_px = float(window_m_per_px)
        self.exclusion_frac = float(exclusion_frac)
        self.min_confidence = float(min_confidence)
        self.sigma_px = float(sigma_px)
        self.rotations_deg = tuple(float(a) for a in rotations_deg)

    def close(self) -> None:
        """Stop the rotation worker threads (later calls correlate in the caller's thread)."""
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True)

    @staticmethod
    def _score(img: np.ndarray, tpl: np.ndarray, angle_deg: float) -> np.ndarray:
        if angle_deg:
            n = tpl.shape[0]
            rot = cv2.getRotationMatrix2D(((n - 1) / 2.0, (n - 1) / 2.0), angle_deg, 1.0)
            tpl = cv2.warpAffine(tpl, rot, (n, n), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        score = cv2.matchTemplate(img, tpl, cv2.TM_CCOEFF_NORMED)
        return np.nan_to_num(score, copy=False, nan=-1.0, posinf=-1.0, neginf=-1.0)

    def localize(self, view: UavView, window: Window) -> Fix | None:
        tpl_px = int(round(view.footprint_m / window.m_per_px))
        if tpl_px < 8 or tpl_px >= window.size_px:
            return None
        interp = cv2.INTER_AREA if tpl_px < view.image.shape[0] else cv2.INTER_LINEAR
        tpl = cv2.resize(_gray(view.image), (tpl_px, tpl_px), interpolation=interp)
        img = _gray(window.image)
        if float(tpl.std()) < max(1e-3, self.min_texture_std):
            return None
        scores = bad = None
        pool = self._pool  # one read: close() may run meanwhile (then the caller's thread correlates)
        if pool is not None and len(self.rotations_deg) > 1:
            try:  # the mask is one more task: it fills the idle worker slot of an odd number of rotations
                jobs = [pool.submit(self._score, img, tpl, a) for a in self.rotations_deg]
                mask_job = pool.submit(_placements_to_skip, img, window.valid, tpl_px, self.min_texture_std)
                scores, bad = [j.result() for j in jobs], mask_job.result()
            except RuntimeError:  # "cannot schedule new futures after shutdown"
                scores = None
        if scores is None:
            scores = [self._score(img, tpl, a) for a in self.rotations_deg]
            bad = _placements_to_skip(img, window.valid, tpl_px, self.min_texture_std)
        best = None
        skip = None if bad is None else bad[: scores[0].shape[0], : scores[0].shape[1]] > 0
        for score in scores:
            if skip is not None:
                score[skip] = -1.0
            peak = float(score.max())
            if best is None or peak > best[0]:
                best = (peak, score)
        score = best[1]
        _, peak, _, (pc, pr) = cv2.minMaxLoc(score)
        if peak <= 0:
            return None
        radius = max(3, int(round(self.exclusion_frac * tpl_px)))
        lobes = score.copy()
        cv2.circle(lobes, (pc, pr), radius, -1.0, thickness=-1)
        side_lobe = max(float(lobes.max()), 0.0)
        confidence = float(np.clip((peak - side_lobe) / max(1e-6, 1.0 - side_lobe), 0.0, 1.0))
        if confidence < self.min_confidence:
            return None
        r, c = _subpixel(score, pr, pc)
        sigma_m = self.sigma_px * window.m_per_px / max(confidence, 0.05)
        return Fix(row=r + tpl_px / 2.0, col=c + tpl_px / 2.0, confidence=confidence, sigma_m=sigma_m)
