"""The one place where views are joined into one token sequence and split back (like OSTrack's
``combine_tokens``/``recover_tokens``).

Token order is fixed: view 0 first (the UAV image in OS-FPI), then view 1 (the satellite window), each view
flattened row-major from its ``(B, C, H, W)`` map. A *size* is ``(H, W)`` in tokens.
"""

from __future__ import annotations

from typing import Sequence

import torch

from model.errors import InputShapeError

Size = tuple[int, int]


def map_to_tokens(x: torch.Tensor) -> torch.Tensor:
    """``(B, C, H, W)`` map -> ``(B, H*W, C)`` tokens (row-major)."""
    return x.flatten(2).transpose(1, 2)


def tokens_to_map(x: torch.Tensor, size: Size) -> torch.Tensor:
    """``(B, H*W, C)`` tokens -> ``(B, C, H, W)`` map: a view in channels-last memory order (no copy), which
    convolutions take as it is (oneDNN's fast layout); call ``.contiguous()`` where NCHW memory is needed."""
    b, n, c = x.shape
    h, w = size
    if n != h * w:
        raise InputShapeError(f"{n} tokens do not form a {h}x{w} map")
    return x.transpose(1, 2).unflatten(2, (h, w))


def tokens_to_patches(x: torch.Tensor, size: Size, patch: int) -> torch.Tensor:
    """``(B, H*W, C)`` tokens of an ``H x W`` map -> ``(B, H/p * W/p, p*p*C)``: each non-overlapping ``p x p``
    patch (row-major over patches) flattened as ``(row in patch, col in patch, channel)``.

    A convolution with ``kernel = stride = p`` is then one matrix product with its weight permuted to
    ``(out, p, p, in)`` — see :func:`patch_conv_weight`.
    """
    b, n, c = x.shape
    h, w = size
    if n != h * w:
        raise InputShapeError(f"{n} tokens do not form a {h}x{w} map")
    if h % patch or w % patch:
        raise InputShapeError(f"map {h}x{w} is not divisible by the patch size {patch}")
    x = x.reshape(b, h // patch, patch, w // patch, patch, c).permute(0, 1, 3, 2, 4, 5)
    return x.reshape(b, (h // patch) * (w // patch), patch * patch * c)


def patch_conv_weight(weight: torch.Tensor) -> torch.Tensor:
    """Conv weight ``(out, in, p, p)`` -> linear weight ``(out, p*p*in)`` for :func:`tokens_to_patches`."""
    return weight.permute(0, 2, 3, 1).flatten(1)


def combine_tokens(views: Sequence[torch.Tensor]) -> torch.Tensor:
    """Concatenate per-view tokens ``[(B, N_i, C), ...]`` along the token axis -> ``(B, sum N_i, C)``."""
    if len(views) == 1:
        return views[0]
    return torch.cat(list(views), dim=1)


def split_tokens(x: torch.Tensor, sizes: Sequence[Size]) -> list[torch.Tensor]:
    """Inverse of :func:`combine_tokens`: ``(B, sum H_i*W_i, C)`` -> ``[(B, H_i*W_i, C), ...]``."""
    counts = [h * w for h, w in sizes]
    if sum(counts) != x.shape[1]:
        raise InputShapeError(f"{x.shape[1]} tokens do not match view sizes {list(sizes)}")
    if len(counts) == 1:
        return [x]
    return list(torch.split(x, counts, dim=1))
