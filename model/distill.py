"""Distillation of a pretrained teacher's dense descriptors into the backbone (an emulated pretraining).

The student's backbone maps of stages ``stages`` (OS-FPI: stage 0 at stride 4, stage 1 at stride 8) are pooled to
the teacher's stride (8), projected by a trainable 1x1 convolution per stage to the teacher's 64 channels and pulled
towards the teacher's unit-norm descriptors of the *same* image by a cosine loss, for both views (UAV and
satellite). The projections belong to the trainer (saved in its checkpoints as ``aux``), not to the exported model.

Tensor frames: ``(B, C, H, W)`` maps whose pixel (row, col) is a cell of the image's stride grid.
"""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from model.errors import ConfigError, InputShapeError


class DistillHead(nn.Module):
    """1x1 projections of the student's stage maps to the teacher's descriptor width.

    ``channels``: channels of each distilled stage; ``strides``: their strides (pixels per cell);
    ``teacher_dim`` / ``teacher_stride``: the teacher's descriptor width and stride.
    """

    def __init__(self, channels: Sequence[int], strides: Sequence[int], teacher_dim: int = 64,
                 teacher_stride: int = 8) -> None:
        super().__init__()
        if len(channels) != len(strides) or not channels:
            raise ConfigError(f"distillation needs one stride per stage, got channels={list(channels)}, "
                              f"strides={list(strides)}")
        for s in strides:
            if s <= 0 or teacher_stride % s:
                raise ConfigError(f"stage stride {s} does not divide the teacher stride {teacher_stride}")
        self.pool = [teacher_stride // int(s) for s in strides]
        self.proj = nn.ModuleList(nn.Conv2d(int(c), teacher_dim, 1) for c in channels)

    def forward(self, maps: Sequence[torch.Tensor], target: torch.Tensor) -> torch.Tensor:
        """Mean over stages, images and cells of ``1 - cos(student, teacher)``; ``target`` ``(B, D, h, w)``."""
        if len(maps) != len(self.proj):
            raise InputShapeError(f"{len(maps)} stage maps for {len(self.proj)} projections")
        terms = []
        for x, k, proj in zip(maps, self.pool, self.proj):
            if k > 1:
                x = F.avg_pool2d(x.float(), k)
            y = proj(x.float())
            if y.shape[-2:] != target.shape[-2:]:
                y = F.interpolate(y, size=target.shape[-2:], mode="bilinear", align_corners=False)
            terms.append(1.0 - F.cosine_similarity(y, target.float(), dim=1).mean())
        return torch.stack(terms).mean()


def distill_loss(head: DistillHead, teacher: nn.Module, stages: Sequence[int],
                 views: Sequence[tuple[torch.Tensor, Sequence[torch.Tensor]]]) -> torch.Tensor:
    """Teacher loss averaged over ``views``: pairs of (image ``(B, 3, H, W)`` in [0, 1], the student's backbone maps
    of that image); ``stages`` picks the maps that ``head`` was built for."""
    losses = []
    for image, feats in views:
        with torch.no_grad():
            target = teacher(image)
        losses.append(head([feats[s] for s in stages], target))
    return torch.stack(losses).mean()
