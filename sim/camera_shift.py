"""The camera shift of a synthetic frame, fast: :func:`model.data.augment.apply_shift`'s operations and draws, at a
fraction of its cost (a 10-minute flight renders 1,200 to 3,000 frames).

The same parameters are drawn from the Generator in the same order (exposure, white balance, gamma, saturation,
haze, blur sigma, noise sigma, JPEG quality) from the same ranges, and the same operations applied in the same
order, so a frame shows the same change statistically; only the arithmetic is cheaper:

- exposure x white balance, the clip to [0, 1] and the gamma act on each channel's uint8 value alone: one 256-entry
  float32 table per channel (``cv2.LUT``), the same float32 arithmetic as ``apply_shift`` on every level;
- saturation (towards the pixel's grey, the mean of its channels) and haze (a uniform veil) are one affine colour
  map, a 3 x 4 matrix (``cv2.transform``) instead of a per-pixel mean and four array passes;
- the sensor noise is Gaussian of the same sigma, drawn by OpenCV's generator (``cv2.randn``, about 3 times faster
  than numpy's) seeded by one integer drawn from the Generator, so the frame stays a function of the seed. This is
  the one change of the random stream: with noise on, the JPEG quality that follows is drawn from a different state
  than ``apply_shift`` would draw it from (with noise sigma 0 both give the same image up to float rounding).

Blur and the uint8 rounding are ``apply_shift``'s; the JPEG round trip is its own function
(:func:`model.data.augment.jpeg_round_trip`).
"""

from __future__ import annotations

import cv2
import numpy as np

from model.data.augment import ShiftProfile, jpeg_round_trip

from .errors import SimConfigError

_LEVELS = np.arange(256, dtype=np.float32) / 255.0


def camera_shift(image: np.ndarray, profile: ShiftProfile, rng: np.random.Generator) -> np.ndarray:
    """The photometric part of ``profile`` applied to an RGB uint8 H x W x 3 frame (module docstring)."""
    if not (isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3):
        desc = f"{image.dtype} {image.shape}" if isinstance(image, np.ndarray) else type(image).__name__
        raise SimConfigError(f"camera shift expects an RGB uint8 H x W x 3 frame, got {desc}")
    gain = rng.uniform(*profile.exposure) * (1.0 + rng.uniform(-profile.white_balance, profile.white_balance, 3))
    gamma = np.float32(rng.uniform(*profile.gamma))
    lut = np.clip(_LEVELS[:, None] * gain.astype(np.float32), 0.0, 1.0) ** gamma  # 256 x 3
    img = cv2.LUT(np.ascontiguousarray(image), np.ascontiguousarray(lut.reshape(256, 1, 3)))
    sat = float(rng.uniform(*profile.saturation))
    veil, air = 0.0, 0.0
    if profile.haze > 0:
        veil = float(rng.uniform(0.0, profile.haze))
        air = float(rng.uniform(0.7, 1.0))
    # grey + (x - grey) * sat, then x * (1 - veil) + veil * air; the 255 of the uint8 output folded in
    mix = (1.0 - veil) * (sat * np.eye(3) + (1.0 - sat) / 3.0 * np.ones((3, 3)))
    affine = np.hstack([mix, np.full((3, 1), veil * air)]) * 255.0
    img = cv2.transform(img, affine.astype(np.float32))
    sigma = rng.uniform(*profile.blur_sigma)
    if sigma > 0.2:
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    noise = rng.uniform(*profile.noise_sigma)  # grey levels
    if noise > 0:
        cv2.setRNGSeed(int(rng.integers(0, 2 ** 31 - 1)))
        flat = np.empty((img.shape[0], img.shape[1] * 3), np.float32)
        cv2.randn(flat, 0.0, float(noise))
        img += flat.reshape(img.shape)
    img += np.float32(0.5)
    return jpeg_round_trip(np.clip(img, 0.0, 255.0, out=img).astype(np.uint8), profile, rng)
