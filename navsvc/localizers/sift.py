"""Feature-matching localizer: OpenCV SIFT, Lowe ratio test, RANSAC homography (the GISNav / WildNav approach).

Both images are grey, contrast-equalised (CLAHE). The view is first resampled to the window's ground resolution, so a correct homography is close to a rotation-free
similarity of scale 1; matches whose homography strays far from that (degenerate, mirrored, strongly scaled or
perspective) are rejected rather than reported.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from maps import Window

from ..preprocess import UavView
from .base import Fix, Localizer, on_map, register_localizer


@register_localizer("sift")
class SiftLocalizer(Localizer):
    def __init__(self, window_m_per_px: float = 0.3, ratio: float = 0.8, min_inliers: int = 9,
                 ransac_px: float = 4.0, max_scale_error: float = 0.35, n_features: int = 4000):
        self.window_m_per_px = float(window_m_per_px)
        self.ratio = float(ratio)
        self.min_inliers = int(min_inliers)
        self.ransac_px = float(ransac_px)
        self.max_scale_error = float(max_scale_error)
        self._sift = cv2.SIFT_create(nfeatures=int(n_features))
        self._matcher = cv2.BFMatcher(cv2.NORM_L2)
        self._clahe = cv2.createCLAHE(clipLimit=2.0, tileGridSize=(8, 8))

    def localize(self, view: UavView, window: Window) -> Fix | None:
        tpl_px = int(round(view.footprint_m / window.m_per_px))
        if tpl_px < 16:
            return None
        interp = cv2.INTER_AREA if tpl_px < view.image.shape[0] else cv2.INTER_LINEAR
        tpl = self._clahe.apply(cv2.cvtColor(cv2.resize(view.image, (tpl_px, tpl_px), interpolation=interp),
                                            cv2.COLOR_RGB2GRAY))
        img = self._clahe.apply(cv2.cvtColor(window.image, cv2.COLOR_RGB2GRAY))
        kp_t, des_t = self._sift.detectAndCompute(tpl, None)
        kp_w, des_w = self._sift.detectAndCompute(img, window.valid.astype(np.uint8) * 255)
        if des_t is None or des_w is None or len(kp_t) < self.min_inliers or len(kp_w) < self.min_inliers:
            return None
        pairs = self._matcher.knnMatch(des_t, des_w, k=2)
        good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < self.ratio * p[1].distance]
        if len(good) < self.min_inliers:
            return None
        src = np.float32([kp_t[m.queryIdx].pt for m in good]).reshape(-1, 1, 2)
        dst = np.float32([kp_w[m.trainIdx].pt for m in good]).reshape(-1, 1, 2)
        h, inlier_mask = cv2.findHomography(src, dst, cv2.RANSAC, self.ransac_px, maxIters=2000, confidence=0.995)
        if h is None or inlier_mask is None:
            return None
        inliers = int(inlier_mask.sum())
        if inliers < self.min_inliers or not self._plausible(h):
            return None
        centre = np.float32([[[tpl_px / 2.0, tpl_px / 2.0]]])  # pixel-corner convention: centre of the view
        x, y = cv2.perspectiveTransform(centre, h)[0, 0]
        if not (0 <= x <= window.size_px and 0 <= y <= window.size_px) or not on_map(window, float(y), float(x)):
            return None  # outside the window, or over off-map pixels: the view's centre is not on the map
        sel = inlier_mask.ravel() > 0
        proj = cv2.perspectiveTransform(src[sel], h)
        rms_px = float(np.sqrt(np.mean(np.sum((proj - dst[sel]) ** 2, axis=-1))))
        confidence = float(np.clip((inliers - self.min_inliers + 1) / 40.0, 0.0, 1.0) * inliers / len(good))
        confidence = min(1.0, max(confidence, 1e-3))
        sigma_m = max(rms_px, 1.0) * window.m_per_px / math.sqrt(inliers) * 3.0
        return Fix(row=float(y), col=float(x), confidence=confidence, sigma_m=max(sigma_m, window.m_per_px))

    def _plausible(self, h: np.ndarray) -> bool:
        if not np.all(np.isfinite(h)) or abs(h[2, 2]) < 1e-9:
            return False
        h = h / h[2, 2]
        a = h[:2, :2]
        det = float(np.linalg.det(a))
        if det <= 0:  # mirrored or collapsed
            return False
        scale = math.sqrt(det)
        if abs(scale - 1.0) > self.max_scale_error:
            return False
        sv = np.linalg.svd(a, compute_uv=False)
        if sv[1] <= 0 or sv[0] / sv[1] > 1.0 + 2 * self.max_scale_error:
            return False
        return bool(np.abs(h[2, :2]).max() < 2e-3)
