"""Heads that turn features into a heatmap over the satellite window (and, for OS-FPI, pixel offsets).

All heads return maps at the satellite *input* resolution (nearest upsampling, as the authors do), so a pixel
``(row, col)`` of the output is a pixel of the satellite window.
"""

from __future__ import annotations

import contextlib
import threading
from typing import Iterator, Sequence

import torch
import torch.nn.functional as F
from torch import nn

from model.errors import ConfigError, InputShapeError

Size = tuple[int, int]


_DIRECT = threading.local()


@contextlib.contextmanager
def direct_correlation() -> Iterator[None]:
    """Within this block :func:`cross_correlate` uses the direct grouped convolution (what MAC counters see)
    instead of the FFT; both compute the same correlation."""
    prev = getattr(_DIRECT, "on", False)
    _DIRECT.on = True
    try:
        yield
    finally:
        _DIRECT.on = prev


def _check_pair(search: torch.Tensor, kernel: torch.Tensor) -> None:
    if search.ndim != 4 or kernel.ndim != 4:
        raise InputShapeError("cross_correlate needs 4-D search and kernel maps")
    if kernel.shape[0] != search.shape[0] or kernel.shape[1] != search.shape[1]:
        raise InputShapeError(f"kernel {tuple(kernel.shape)} does not fit search {tuple(search.shape)}")


def _padded_spectrum(search: torch.Tensor, kh: int, kw: int) -> tuple[torch.Tensor, tuple[int, int]]:
    """rfft2 of ``search`` (float32 NCHW-contiguous ``(B, C, H, W)``) zero-padded by ``kh//2`` / ``kw//2`` on each
    side, as ``(B*C, Hp, Wp//2+1)``, and ``(Hp, Wp)``.

    The transforms run over 3-D ``(B*C, H, W)`` tensors (on CPU a 4-D or
    channels-last input made the same rfft2 several times slower: 2.8 vs 0.46 ms for 64 x 120 x 120 on this
    project's 2-core machine)."""
    b, c, h, w = search.shape
    ph, pw = kh // 2, kw // 2
    padded = F.pad(search, (pw, pw, ph, ph))
    hp, wp = h + 2 * ph, w + 2 * pw
    return torch.fft.rfft2(padded.reshape(b * c, hp, wp)), (hp, wp)


def _correlate_spectra(spec_s: torch.Tensor, spec_k: torch.Tensor, b: int, hp_wp: tuple[int, int], kh: int,
                       kw: int) -> torch.Tensor:
    """Valid part of the channel-summed circular correlation of two spectra ``(B*C, Hp, Wf)`` -> ``(B, 1, h, w)``."""
    hp, wp = hp_wp
    spec = (spec_s * torch.conj(spec_k)).reshape(b, -1, hp, spec_s.shape[-1]).sum(dim=1)
    full = torch.fft.irfft2(spec, s=(hp, wp)).unsqueeze(1)
    return full[..., : hp - kh + 1, : wp - kw + 1]


def cross_correlate(search: torch.Tensor, kernel: torch.Tensor) -> torch.Tensor:
    """SiamFC per-sample cross-correlation summed over channels.

    ``search`` ``(B, C, H, W)``, ``kernel`` ``(B, C, h, w)`` -> ``(B, 1, H + 2*(h//2) - h + 1, ...)``, padding
    ``h//2`` (``w//2``): a 24x24 kernel on a 96x96 map gives 97x97.

    Computed by FFT in float32 (the grouped-convolution backward with a per-sample 24x24 kernel is two orders of
    magnitude slower on CPU); :func:`direct_correlation` selects the grouped convolution, e.g. for MAC counting.
    """
    _check_pair(search, kernel)
    b, c, h, w = search.shape
    kh, kw = kernel.shape[-2:]
    if getattr(_DIRECT, "on", False):
        dt = torch.promote_types(search.dtype, kernel.dtype)
        out = F.conv2d(search.to(dt).reshape(1, b * c, h, w), kernel.to(dt), groups=b, padding=(kh // 2, kw // 2))
        return out.reshape(b, 1, out.shape[-2], out.shape[-1])
    return _fft_impl(search, kernel)


def _fft_correlate(search: torch.Tensor, kernel: torch.Tensor) -> torch.Tensor:
    """The FFT form of :func:`cross_correlate`."""
    b, c = search.shape[:2]
    kh, kw = kernel.shape[-2:]
    with torch.autocast(device_type=search.device.type, enabled=False):
        # NCHW before the cast: a channels-last bf16 map transposes several times faster than its float32 copy
        spec_s, hp_wp = _padded_spectrum(search.contiguous().float(), kh, kw)
        spec_k = torch.fft.rfft2(kernel.float().reshape(b * c, kh, kw).contiguous(), s=hp_wp)
        return _correlate_spectra(spec_s, spec_k, b, hp_wp, kh, kw)


_fft_impl = _fft_correlate


def keep_fft_out_of_compiled_graphs() -> None:
    """Make the FFT correlation a graph break under ``torch.compile``, so it runs eagerly: inside an Inductor
    graph the same transforms took ~5x longer (1.9 vs 0.4 ms per rfft2 of 64 x 120 x 120 on this project's 2-core
    machine). Called by :mod:`model.fastpath` before it compiles; not at import, because ``torch.compiler.disable``
    loads TorchDynamo (~70 MB of resident memory in every process that imports the model)."""
    global _fft_impl
    _fft_impl = torch.compiler.disable(_fft_correlate)


def _box_mean(x: torch.Tensor, kh: int, kw: int) -> torch.Tensor:
    """Mean over a kh x kw box (zero padding counted, stride 1), as two separable 1-D pools, in channels-last
    memory order when ``x`` has several channels (CPU average pooling over NCHW maps was ~7x slower)."""
    if x.shape[1] > 1:
        x = x.contiguous(memory_format=torch.channels_last)
    x = F.avg_pool2d(x, (kh, 1), stride=1, padding=(kh // 2, 0))
    return F.avg_pool2d(x, (1, kw), stride=1, padding=(0, kw // 2))


def normalized_cross_correlate(search: torch.Tensor, kernel: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """Zero-mean normalised cross-correlation in [-1, 1], per channel centred, summed over channels.

    Same shapes and padding as :func:`cross_correlate` (zero padding counts as image content, like the plain
    correlation). The window statistics are box filters over each channel.
    """
    _check_pair(search, kernel)
    # computed in float32 whatever the autocast: E[x^2] - E[x]^2 cancels catastrophically in bf16/fp16
    with torch.autocast(device_type=search.device.type, enabled=False):
        kernel = kernel.float()
        kh, kw = kernel.shape[-2:]
        n = kh * kw
        kc = kernel - kernel.mean(dim=(2, 3), keepdim=True)
        num = cross_correlate(search, kc)  # given the map as it is: the FFT path transposes it before the cast
        search = search.float()
        mean_sq = _box_mean(search.pow(2).sum(dim=1, keepdim=True), kh, kw)
        sq_mean = _box_mean(search, kh, kw).pow(2).sum(dim=1, keepdim=True)
        # floor the variance relative to the energy so flat regions cannot blow the ratio up
        var = torch.maximum(mean_sq - sq_mean, 1e-3 * mean_sq).clamp_min(0.0) * n
        k_norm = kc.flatten(1).norm(dim=1).view(-1, 1, 1, 1)
        # Cauchy-Schwarz bounds the exact value to [-1, 1]; rounding can step outside
        return (num / (k_norm * var.add(eps).sqrt() + eps)).clamp(-1.0, 1.0)


def upsample_to(x: torch.Tensor, size: Size) -> torch.Tensor:
    """Nearest upsampling of ``(B, C, h, w)`` to ``(B, C, *size)`` (the authors' choice)."""
    return F.interpolate(x, size=tuple(size), mode="nearest")


class CorrelationHead(nn.Module):
    """Classification head: correlation of a search map with a kernel map -> logits ``(B, 1, *out_size)``.

    Args:
        scale: output scale of the plain correlation (OS-FPI/WAMF-FPI 0.01, FPI 0.001).
        normalized: use :func:`normalized_cross_correlate` and map it to logits with a learnable affine
            ``logit_scale * ncc + logit_bias`` (ours, for training from scratch; 2 extra parameters).
        init_logit_scale, init_logit_bias: starting affine of the normalised mode.
    """

    def __init__(
        self,
        scale: float = 0.01,
        normalized: bool = False,
        init_logit_scale: float = 10.0,
        init_logit_bias: float = -5.0,
    ) -> None:
        super().__init__()
        self.scale = float(scale)
        self.normalized = bool(normalized)
        if self.normalized:
            self.logit_scale = nn.Parameter(torch.tensor(float(init_logit_scale)))
            self.logit_bias = nn.Parameter(torch.tensor(float(init_logit_bias)))

    def forward(self, search: torch.Tensor, kernel: torch.Tensor, out_size: Size) -> torch.Tensor:
        if self.normalized:
            corr = normalized_cross_correlate(search, kernel) * self.logit_scale + self.logit_bias
        else:
            corr = cross_correlate(search, kernel) * self.scale
        return upsample_to(corr, out_size)

    def extra_repr(self) -> str:
        return f"scale={self.scale}, normalized={self.normalized}"


class OffsetHead(nn.Module):
    """Sub-pixel offset head: conv 3x3 ``in -> hidden`` (no bias), BatchNorm, ReLU, conv 1x1 ``hidden -> 2``
    (no bias). Forward: ``(B, in, h, w)`` -> raw offsets ``(B, 2, *out_size)`` in satellite-window pixels,
    channel 0 = row, channel 1 = col."""

    def __init__(self, in_channels: int = 64, hidden: int = 32) -> None:
        super().__init__()
        self.project_xy = nn.Sequential(
            nn.Conv2d(in_channels, hidden, 3, padding=1, bias=False),
            nn.BatchNorm2d(hidden),
            nn.ReLU(),
            nn.Conv2d(hidden, 2, 1, bias=False),
        )

    def forward(self, x: torch.Tensor, out_size: Size) -> torch.Tensor:
        return upsample_to(self.project_xy(x), out_size)


class MapHead(nn.Module):
    """OS-FPI(FPN*) head: a 1x1 conv mapping the satellite FPN output straight to one logit channel, upsampled.

    The published paper does not give this head; this is the simplest one that fits the published count.
    Forward: ``(B, C, h, w)`` -> ``(B, 1, *out_size)``.
    """

    def __init__(self, in_channels: int) -> None:
        super().__init__()
        self.cls = nn.Conv2d(in_channels, 1, kernel_size=1)

    def forward(self, x: torch.Tensor, out_size: Size) -> torch.Tensor:
        return upsample_to(self.cls(x), out_size)


class WeightedCorrelationHead(nn.Module):
    """WAMF-FPI head: each UAV pyramid level is correlated with the satellite map and the heatmaps are combined
    with learnable weights normalised to sum 1 (``w / w.sum()``, all ones at start).

    Forward: ``search`` ``(B, C, H, W)``, ``kernels`` ``[(B, C, h_l, w_l), ...]`` -> ``(B, 1, *out_size)``.
    All levels must give the same correlation size (true when ``h_l`` is even, as 24/12/6).
    """

    def __init__(self, num_levels: int = 3, scale: float = 0.01) -> None:
        super().__init__()
        if num_levels < 1:
            raise ConfigError("num_levels must be >= 1")
        self.scale = float(scale)
        self.w1 = nn.Parameter(torch.ones(num_levels))

    def forward(self, search: torch.Tensor, kernels: Sequence[torch.Tensor], out_size: Size) -> torch.Tensor:
        if len(kernels) != self.w1.numel():
            raise InputShapeError(f"expected {self.w1.numel()} kernels, got {len(kernels)}")
        w = self.w1 / self.w1.sum()
        maps = [cross_correlate(search, k) * self.scale for k in kernels]
        if len({m.shape for m in maps}) != 1:
            raise InputShapeError(f"correlation sizes differ across levels: {[tuple(m.shape) for m in maps]}")
        out = sum(w[i] * m for i, m in enumerate(maps))
        return upsample_to(out, out_size)
