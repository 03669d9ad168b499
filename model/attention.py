"""Attention and positional-encoding layers of the (OS-)PCPVT backbone.

:class:`SubSampleAttention` is Twins' global sub-sampled attention generalised to several views that share one
token sequence (OS-FPI's "mix attention"). Spatial reduction (conv ``k = s = sr`` + LayerNorm) is applied to each
view's map separately; the reduced keys/values are concatenated in view order. View ``i``'s queries attend to the
keys/values of views ``0..i``: with ``[UAV, satellite]`` the UAV queries see only UAV keys/values, the satellite
queries see both (the asymmetry of the paper). With a single view it is exactly timm's ``GlobalSubSampleAttn``.

Parameter names (``q``, ``kv``, ``proj``, ``sr``, ``norm``; ``pos_block.N.proj.0``) match timm's twins.py.
"""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from model.errors import ConfigError
from model.tokens import (Size, combine_tokens, map_to_tokens, patch_conv_weight, split_tokens, tokens_to_map,
                          tokens_to_patches)


def _view_causal_mask(query_counts: Sequence[int], key_counts: Sequence[int], device: torch.device) -> torch.Tensor:
    """Boolean ``(sum query_counts, sum key_counts)`` mask, True where a query of view i may see a key of view
    j <= i. Under ``torch.compile`` one masked attention call replaces one call per view — the same result, and
    7-15 % faster per OS-FPI frame in one-process interleaved runs on this project's 2-core machine. Eager code keeps
    the per-view calls: no faster there, and their bf16 rounding is what the default path's accuracy guard was
    validated with (the masked call moved 2 of the small guard test's 36 Seneca pairs by more than 1 px)."""
    q_view = torch.cat([torch.full((n,), i, device=device) for i, n in enumerate(query_counts)])
    k_view = torch.cat([torch.full((n,), i, device=device) for i, n in enumerate(key_counts)])
    return k_view[None, :] <= q_view[:, None]


class SpatialReduction(nn.Conv2d):
    """Twins' spatial-reduction conv (``kernel = stride = sr``, ``dim -> dim``) over several views' tokens.

    Over non-overlapping patches the conv is one matrix product, so every view's patches go through one GEMM
    with the conv weight permuted to ``(out, sr, sr, in)`` — the same arithmetic as the conv applied to each
    view's map, without a convolution call (and its layout reorders) per view. A map not divisible by ``sr``
    goes through the conv itself (which drops the last rows/cols). Parameters are the conv's (``weight``,
    ``bias``), so checkpoints and MAC counters see an ordinary ``nn.Conv2d``.

    Forward: ``views`` ``[(B, h*w, C), ...]`` with their ``sizes`` -> ``(B, sum (h/sr)*(w/sr), C)`` in view order.
    """

    def __init__(self, dim: int, sr_ratio: int) -> None:
        super().__init__(dim, dim, kernel_size=sr_ratio, stride=sr_ratio)
        self.sr_ratio = sr_ratio

    def forward(self, views: Sequence[torch.Tensor], sizes: Sequence[Size]) -> torch.Tensor:  # type: ignore[override]
        r = self.sr_ratio
        if any(h % r or w % r for h, w in sizes):
            maps = [self._conv_forward(tokens_to_map(v, s), self.weight, self.bias) for v, s in zip(views, sizes)]
            return combine_tokens([map_to_tokens(m) for m in maps])
        patches = combine_tokens([tokens_to_patches(v, s, r) for v, s in zip(views, sizes)])
        return F.linear(patches, patch_conv_weight(self.weight), self.bias)


class SubSampleAttention(nn.Module):
    """Multi-head attention with per-view spatially reduced keys/values.

    Args:
        dim: token width ``C``.
        num_heads: heads; ``dim`` must be divisible by it.
        sr_ratio: spatial-reduction ratio (``1``: no reduction, keys/values from the full tokens).
        qkv_bias: bias on ``q`` and ``kv``.
        attn_drop: dropout on the attention weights (training only).
        proj_drop: dropout after the output projection.

    Forward: ``x`` ``(B, N, C)`` with ``N = sum(h*w for (h, w) in sizes)``, tokens ordered as ``sizes`` ->
    ``(B, N, C)``.
    """

    def __init__(
        self,
        dim: int,
        num_heads: int,
        sr_ratio: int = 1,
        qkv_bias: bool = True,
        attn_drop: float = 0.0,
        proj_drop: float = 0.0,
    ) -> None:
        super().__init__()
        if dim % num_heads != 0:
            raise ConfigError(f"dim {dim} is not divisible by num_heads {num_heads}")
        if sr_ratio < 1:
            raise ConfigError(f"sr_ratio must be >= 1, got {sr_ratio}")
        self.dim = dim
        self.num_heads = num_heads
        self.head_dim = dim // num_heads
        self.attn_drop_p = float(attn_drop)
        self.q = nn.Linear(dim, dim, bias=qkv_bias)
        self.kv = nn.Linear(dim, dim * 2, bias=qkv_bias)
        self.attn_drop = nn.Dropout(attn_drop)
        self.proj = nn.Linear(dim, dim)
        self.proj_drop = nn.Dropout(proj_drop)
        self.sr_ratio = sr_ratio
        self.sr: SpatialReduction | None
        self.norm: nn.LayerNorm | None
        if sr_ratio > 1:
            self.sr = SpatialReduction(dim, sr_ratio)
            self.norm = nn.LayerNorm(dim)  # timm/authors: default eps (1e-5) here
        else:
            self.sr = None
            self.norm = None

    def _reduce(self, views: Sequence[torch.Tensor], sizes: Sequence[Size]) -> torch.Tensor:
        """Per-view tokens ``[(B, h*w, C), ...]`` -> the reduced tokens of all views, in view order."""
        if self.sr is None:
            return combine_tokens(views)
        return self.norm(self.sr(views, sizes))

    def _heads(self, x: torch.Tensor) -> torch.Tensor:
        b, n, _ = x.shape
        return x.reshape(b, n, self.num_heads, self.head_dim).transpose(1, 2)

    def forward(self, x: torch.Tensor, sizes: Sequence[Size]) -> torch.Tensor:
        b, n, c = x.shape
        views = split_tokens(x, sizes)
        kv_counts = [(h // self.sr_ratio) * (w // self.sr_ratio) for h, w in sizes]
        kv = self.kv(self._reduce(views, sizes)).reshape(b, -1, 2, self.num_heads, self.head_dim).permute(2, 0, 3, 1, 4)
        k, v = kv.unbind(0)  # (B, heads, N_kv, head_dim)
        q = self._heads(self.q(x))
        p = self.attn_drop_p if self.training else 0.0
        if len(sizes) > 1 and torch.compiler.is_compiling():
            # view i attends to views 0..i: one call with a block lower-triangular mask (see _view_causal_mask)
            mask = _view_causal_mask([h * w for h, w in sizes], kv_counts, x.device)
            out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=p)
        else:
            outs = []
            seen = 0
            for i, q_i in enumerate(torch.split(q, [h * w for h, w in sizes], dim=2)):
                seen += kv_counts[i]  # view i attends to views 0..i
                outs.append(F.scaled_dot_product_attention(q_i, k[:, :, :seen], v[:, :, :seen], dropout_p=p))
            out = torch.cat(outs, dim=2) if len(outs) > 1 else outs[0]
        out = out.transpose(1, 2).reshape(b, n, c)
        return self.proj_drop(self.proj(out))


class PosConv(nn.Module):
    """PEG (positional encoding generator): depthwise 3x3 conv + residual, applied to each view's map separately
    with the same weights. Forward: ``(B, N, C)`` tokens ordered as ``sizes`` -> same shape."""

    def __init__(self, in_chans: int, embed_dim: int, stride: int = 1) -> None:
        super().__init__()
        self.proj = nn.Sequential(nn.Conv2d(in_chans, embed_dim, 3, stride, 1, bias=True, groups=embed_dim))
        self.stride = stride

    def forward(self, x: torch.Tensor, sizes: Sequence[Size]) -> torch.Tensor:
        outs = []
        for tokens, size in zip(split_tokens(x, sizes), sizes):
            fmap = tokens_to_map(tokens, size)
            y = self.proj(fmap)
            if self.stride == 1:
                y = y + fmap
            outs.append(map_to_tokens(y))
        return combine_tokens(outs)
