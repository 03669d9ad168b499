"""Turn network outputs into a position in the satellite window.

sigmoid -> filter with the 33x33 Hanning kernel -> argmax -> add the predicted offset at the argmax ->
(row, col) in window pixels (float). The sigmoid heatmap and its filtered version are returned for confidence
estimation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from model.errors import InputShapeError


@dataclass
class Prediction:
    """rc: ``(B, 2)`` float (row, col) in window pixels; peak_rc: ``(B, 2)`` long argmax of the filtered map;
    score: ``(B,)`` filtered value at the peak; heatmap: ``(B, H, W)`` sigmoid probabilities;
    filtered: ``(B, H, W)`` Hanning-filtered heatmap."""

    rc: torch.Tensor
    peak_rc: torch.Tensor
    score: torch.Tensor
    heatmap: torch.Tensor
    filtered: torch.Tensor


def hanning_filter(heatmap: torch.Tensor, size: int = 33) -> torch.Tensor:
    """Smooth ``(B, H, W)`` with the ``size`` Hanning kernel (normalised to sum 1, zero padding) -> same shape.

    Border choice, measured on a Gaussian blob (sigma 4 px) whose true row is 0 / 3 / 8: zero padding finds
    3 / 4 / 8, the authors' ``cv2.filter2D`` (BORDER_REFLECT_101) 0 / 0 / 0 and a mass-normalised filter
    0 / 0 / 4. Zero padding has the smallest bias, so it is kept; the interior is identical in all three."""
    if heatmap.ndim != 3:
        raise InputShapeError(f"heatmap must be (B, H, W), got {tuple(heatmap.shape)}")
    # The kernel is the outer product of one 1-D Hanning window with itself, so the 2-D filter is a column pass
    # and a row pass (2 x size taps a pixel instead of size^2: on a 384^2 map 0.04 s instead of 1.8-4.9 s on an
    # AVX2 CPU, where a one-channel 33 x 33 convolution is slow); the result equals the 2-D convolution to float
    # rounding (tests/model/test_model_postprocess_metrics.py).
    h = hanning_1d(size).to(device=heatmap.device, dtype=heatmap.dtype)
    cols = F.conv2d(heatmap.unsqueeze(1), h.view(1, 1, size, 1), padding=(size // 2, 0))
    return F.conv2d(cols, h.view(1, 1, 1, size), padding=(0, size // 2)).squeeze(1)


def hanning_1d(size: int = 33) -> torch.Tensor:
    """``(size,)`` float64: the 1-D factor of :func:`model.losses.hanning_window` (``np.hanning(size + 2)`` without
    its zero ends), normalised to sum 1, so that ``outer(h, h)`` is that kernel normalised to sum 1."""
    if size < 1:
        raise InputShapeError(f"filter size must be >= 1, got {size!r}")
    h = torch.from_numpy(np.hanning(size + 2)[1:-1].copy())
    return h / h.sum()


@torch.no_grad()
def postprocess(cls_logits: torch.Tensor, offset: torch.Tensor | None = None, filter_size: int = 33) -> Prediction:
    """``cls_logits`` ``(B, 1, H, W)``, ``offset`` ``(B, 2, H, W)`` or ``None`` -> :class:`Prediction`."""
    if cls_logits.ndim != 4 or cls_logits.shape[1] != 1:
        raise InputShapeError(f"cls_logits must be (B, 1, H, W), got {tuple(cls_logits.shape)}")
    heat = torch.sigmoid(cls_logits[:, 0].float())
    filt = hanning_filter(heat, filter_size) if filter_size > 1 else heat
    b, h, w = filt.shape
    score, idx = filt.reshape(b, -1).max(dim=1)
    peak = torch.stack([idx // w, idx % w], dim=1)
    rc = peak.to(torch.float32)
    if offset is not None:
        if offset.shape != (b, 2, h, w):
            raise InputShapeError(f"offset must be {(b, 2, h, w)}, got {tuple(offset.shape)}")
        rc = rc + offset[torch.arange(b), :, peak[:, 0], peak[:, 1]].float()
    return Prediction(rc, peak, score, heat, filt)
