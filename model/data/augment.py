"""Photometric and optical shift between a drone camera and an orthophoto, as named profiles.

Each profile is a frozen set of ranges (plain data, in :mod:`model.data.profiles`); :func:`apply_shift` draws from
them with the caller's ``numpy`` Generator, so a fixed seed gives the same image. Operations, in order: exposure /
white balance / gamma / saturation, haze, blur, sensor noise, JPEG round trip. Images are RGB uint8.

:func:`apply_domain` is the other kind of change: one colour mapping applied to *both* views of a pair (map and
camera share a sensor, but not the training maps' one) — a channel permutation, grey, or a near-infrared false
colour like the Seneca camera's (vegetation bright red). It teaches the network features that do not depend on
which colour space the pair came in.

The ``time_*`` fields drive the third kind, the change of the ground's appearance between the map's date and the
flight's (season, sun, changed patches, haze, another map's colours); ``model.data.timegap`` applies them to the
satellite window. They default to 0 (off), and nothing is drawn for a field that is 0, so the profiles without
them give the same pairs for the same seed as before they existed.
"""

from __future__ import annotations

import cv2
import numpy as np

from model.data.profiles import PROFILES, ShiftProfile, get_profile  # noqa: F401  (re-exported)
from model.errors import DataError

DOMAINS = ("permute", "grey", "false_nir")


def apply_shift(image: np.ndarray, profile: ShiftProfile, rng: np.random.Generator) -> np.ndarray:
    """The photometric part of ``profile`` applied to an RGB uint8 image (geometry is done by the renderer)."""
    img = image.astype(np.float32) / 255.0
    gain = rng.uniform(*profile.exposure) * (1.0 + rng.uniform(-profile.white_balance, profile.white_balance, 3))
    img = np.clip(img * gain.astype(np.float32), 0.0, 1.0) ** np.float32(rng.uniform(*profile.gamma))
    grey = img.mean(axis=2, keepdims=True)
    img = grey + (img - grey) * np.float32(rng.uniform(*profile.saturation))
    if profile.haze > 0:
        veil = np.float32(rng.uniform(0.0, profile.haze))
        img = img * (1 - veil) + veil * np.float32(rng.uniform(0.7, 1.0))
    sigma = rng.uniform(*profile.blur_sigma)
    if sigma > 0.2:
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    noise = rng.uniform(*profile.noise_sigma) / 255.0
    if noise > 0:
        img = img + rng.normal(0.0, noise, img.shape).astype(np.float32)
    return jpeg_round_trip(np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8), profile, rng)


def jpeg_round_trip(image: np.ndarray, profile: ShiftProfile, rng: np.random.Generator) -> np.ndarray:
    """The last step of :func:`apply_shift`: a JPEG encode / decode of the uint8 image at a quality drawn from
    ``profile.jpeg_quality`` (none at 100)."""
    q = int(rng.integers(profile.jpeg_quality[0], profile.jpeg_quality[1] + 1))
    if q < 100:
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, q])
        if ok:
            return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    return image


def pseudo_nir(image: np.ndarray) -> np.ndarray:
    """A near-infrared-like band (float32 in [0, 1]) from RGB uint8: vegetation (green above red and blue) is
    bright, as chlorophyll reflects NIR; bare soil, roads and roofs keep about their brightness."""
    img = image.astype(np.float32) / 255.0
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    veg = np.clip((g - np.maximum(r, b)) * 4.0 + 0.15 * (g > r), 0.0, 1.0)
    return np.clip(0.55 * (r + g + b) / 3.0 + veg * 0.75, 0.0, 1.0)


def apply_domain(images: list[np.ndarray], kind: str, rng: np.random.Generator) -> list[np.ndarray]:
    """The same colour-space change applied to every RGB uint8 image of ``images`` (the two views of a pair).
    ``kind``: ``permute`` (a random non-identity channel order), ``grey`` (luminance in all three channels) or
    ``false_nir`` (bands (NIR, R, G) as a colour-infrared camera records them)."""
    if kind == "permute":
        orders = [(0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)]
        order = list(orders[int(rng.integers(len(orders)))])
        return [np.ascontiguousarray(im[..., order]) for im in images]
    if kind == "grey":
        return [np.repeat(cv2.cvtColor(im, cv2.COLOR_RGB2GRAY)[..., None], 3, axis=2) for im in images]
    if kind == "false_nir":
        out = []
        for im in images:
            nir = (pseudo_nir(im) * 255.0 + 0.5).astype(np.uint8)
            out.append(np.ascontiguousarray(np.stack([nir, im[..., 0], im[..., 1]], axis=2)))
        return out
    raise DataError(f"unknown colour domain {kind!r}; known: {', '.join(DOMAINS)}")


def draw_domain(profile: ShiftProfile, rng: np.random.Generator) -> str | None:
    """None (keep the maps' colours) or one of :data:`DOMAINS`, drawn with ``profile.domain_colour``."""
    if profile.domain_colour <= 0 or rng.uniform() >= profile.domain_colour:
        return None
    return DOMAINS[int(rng.integers(len(DOMAINS)))]
