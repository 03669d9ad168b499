"""Affine resampling of an RGB + validity raster held in memory, with OpenCV's ``warpAffine``.

:func:`warp_affine` maps every output pixel centre through an affine ``out (col, row) -> source (col, row)``
(pixel-corner convention on both sides: the centre of pixel (r, c) is (r + 0.5, c + 0.5)) and samples the source
there, bilinear or nearest. OpenCV works in the pixel-centre convention, so the affine is conjugated by half-pixel
shifts before it is handed over; OpenCV quantises positions to 1/32 px (an error below 0.016 px).

Validity: the mask (0 invalid, >0 valid; outside the source counts as invalid) is warped with the same kernel as
0/255, and an output pixel is valid only when the warped mask is exactly 255, i.e. every tap with a noticeable
weight is valid. OpenCV's 15-bit fixed-point bilinear weights can round a tap of weight below 1/510 away, so such a
pixel may carry up to 0.5 grey levels of the zero fill: nothing a matcher can see. Invalid pixels are zero.
"""

from __future__ import annotations

import cv2
import numpy as np
from affine import Affine

KERNELS = ("bilinear", "nearest")
_FLAGS = {"bilinear": cv2.INTER_LINEAR, "nearest": cv2.INTER_NEAREST}
MAX_SOURCE_PX = 32_000  # OpenCV keeps warp coordinates in 16-bit integers


def warp_affine(rgb: np.ndarray, mask: np.ndarray, out_to_src: Affine, out_h: int, out_w: int,
                kernel: str = "bilinear") -> tuple[np.ndarray, np.ndarray]:
    """Resample ``rgb`` (3 x h x w uint8, band-first as rasterio reads) and ``mask`` (h x w uint8) onto an
    ``out_h`` x ``out_w`` grid.

    Returns ``(image, valid)``: H x W x 3 uint8 RGB (0 where invalid) and H x W bool.
    """
    if kernel not in KERNELS:
        raise ValueError(f"unknown kernel {kernel!r}; use one of {KERNELS}")
    if rgb.ndim != 3 or rgb.shape[0] != 3 or mask.shape != rgb.shape[1:]:
        raise ValueError(f"expected rgb 3 x h x w and mask h x w, got {rgb.shape} and {mask.shape}")
    if max(rgb.shape[1:]) > MAX_SOURCE_PX or max(out_h, out_w) > MAX_SOURCE_PX:
        raise ValueError(f"resampling is limited to {MAX_SOURCE_PX} px per side (source {rgb.shape[1:]}, "
                         f"output {out_h} x {out_w})")
    m = Affine.translation(-0.5, -0.5) * out_to_src * Affine.translation(0.5, 0.5)
    mat = np.array([[m.a, m.b, m.c], [m.d, m.e, m.f]], np.float64)
    flags = _FLAGS[kernel] | cv2.WARP_INVERSE_MAP
    size = (int(out_w), int(out_h))

    def warp(plane: np.ndarray) -> np.ndarray:
        return cv2.warpAffine(np.ascontiguousarray(plane), mat, size, flags=flags,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    valid = warp(np.where(mask > 0, np.uint8(255), np.uint8(0))) == 255
    image = cv2.merge([warp(rgb[k]) for k in range(3)])
    image[~valid] = 0
    return image, valid
