"""OS-FPI (one-stream finding-point-in-image network), OS-FPI(FPN*), and our small CPU variant.

Model -> private builder -> registered factory per variant, as in timm. Tensor frames: images ``(B, 3, H, W)``
in [0, 1]; the outputs are over the satellite window, pixel ``(row, col)``.
"""

from __future__ import annotations

from functools import partial
from typing import Any, Sequence

import torch
from torch import nn

from model.base import FPIModel, FPIOutput
from model.errors import ConfigError
from model.heads import CorrelationHead, MapHead, OffsetHead
from model.neck import ASPP, FPN
from model.pcpvt import PCPVT
from model.registry import PaperRef, register_model

_PAPER = "Chen et al., OS-FPI, IEEE TGRS 2024, Table (96/384 inputs)"


class OSFPINeck(nn.Module):
    """Satellite-only FPN (output P3) followed by ASPP.

    Forward: satellite stage maps ``[C1, C2, C3]`` -> search map ``(B, aspp_channels, H/4, W/4)``.
    """

    def __init__(self, in_channels: Sequence[int], fpn_width: int, aspp_channels: int, aspp_rates: Sequence[int],
                 aspp_dropout: float, fpn_extra_levels: bool, zero_init_aspp: bool) -> None:
        super().__init__()
        self.fpn = FPN(in_channels, fpn_width, extra_levels=fpn_extra_levels)
        self.aspp = ASPP(fpn_width, aspp_channels, aspp_rates, aspp_dropout, zero_init_last=zero_init_aspp)

    def forward(self, sat_feats: Sequence[torch.Tensor]) -> torch.Tensor:
        return self.aspp(self.fpn(sat_feats)[0])


class OSFPIHead(nn.Module):
    """Classification by correlation with the stage-1 UAV map, plus the offset head."""

    def __init__(self, channels: int, corr_scale: float, normalized_corr: bool, offset_hidden: int) -> None:
        super().__init__()
        self.cls = CorrelationHead(scale=corr_scale, normalized=normalized_corr)
        self.offset = OffsetHead(channels, offset_hidden)

    def forward(self, search: torch.Tensor, uav_kernel: torch.Tensor, out_size: tuple[int, int]) -> FPIOutput:
        return FPIOutput(self.cls(search, uav_kernel, out_size), self.offset(search, out_size))


class OSFPI(FPIModel):
    """OS-FPI: one-stream OS-PCPVT backbone over ``[UAV, satellite]`` tokens, FPN + ASPP on the satellite maps,
    correlation with the stage-1 UAV map as kernel (x ``corr_scale``) and an offset head.

    Our options (all off in the published variant):
        normalized_corr: zero-mean normalised cross-correlation with a learnable logit affine.
        search_residual: add the satellite stage-1 backbone map to the ASPP output, with the ASPP's last
            BatchNorm zero-initialised, so at step 0 the correlation compares backbone features of the two views
            produced by the same weights (template matching from the first step).
        zero_init_peg: PEG convs start at zero (see :class:`~model.pcpvt.PCPVT`); needed for the above to hold.
        input_norm: ImageNet mean/std normalisation of both images (the authors feed raw [0, 1]).

    Forward: ``uav (B, 3, Hu, Wu)``, ``sat (B, 3, Hs, Ws)`` -> :class:`FPIOutput` with ``cls (B, 1, Hs, Ws)`` and
    ``offset (B, 2, Hs, Ws)``. At 96/384: kernel 64@24x24, search 64@96x96, correlation 97x97 -> 384x384.
    """

    def __init__(
        self,
        *,
        embed_dims: Sequence[int] = (64, 128, 320),
        num_heads: Sequence[int] = (1, 2, 5),
        mlp_ratios: Sequence[float] = (8, 8, 4),
        depths: Sequence[int] = (3, 4, 6),
        sr_ratios: Sequence[int] = (8, 4, 2),
        drop_path_rate: float = 0.2,
        norm_layer: Any = partial(nn.LayerNorm, eps=1e-6),
        act_layer: type[nn.Module] = nn.GELU,
        fpn_width: int = 128,
        fpn_extra_levels: bool = True,
        aspp_rates: Sequence[int] = (12, 24, 32),
        aspp_dropout: float = 0.5,
        corr_scale: float = 0.01,
        offset_hidden: int = 32,
        normalized_corr: bool = False,
        search_residual: bool = False,
        zero_init_peg: bool = False,
        input_norm: bool = False,
        uav_size: int = 96,
        sat_size: int = 384,
    ) -> None:
        super().__init__(uav_size, sat_size, input_norm)
        if len(embed_dims) != 3:
            raise ConfigError("OS-FPI uses exactly three backbone stages")
        self.search_residual = bool(search_residual)
        self.backbone = PCPVT(embed_dims, num_heads, mlp_ratios, depths, sr_ratios, qkv_bias=True,
                              drop_path_rate=drop_path_rate, norm_layer=norm_layer, act_layer=act_layer,
                              zero_init_peg=zero_init_peg)
        self.neck = OSFPINeck(embed_dims, fpn_width, embed_dims[0], aspp_rates, aspp_dropout, fpn_extra_levels,
                              zero_init_aspp=search_residual)
        self.head = OSFPIHead(embed_dims[0], corr_scale, normalized_corr, offset_hidden)

    def features(self, uav: torch.Tensor, sat: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """Backbone maps: (UAV ``[64@Hu/4, 128@Hu/8, 320@Hu/16]``, satellite ``[... @Hs/4, /8, /16]``)."""
        uav, sat = self._prepare(uav, sat)
        feats_uav, feats_sat = self.backbone([uav, sat])
        return feats_uav, feats_sat

    def forward(self, uav: torch.Tensor, sat: torch.Tensor) -> FPIOutput:
        return self.forward_with_features(uav, sat)[0]

    def forward_with_features(self, uav: torch.Tensor, sat: torch.Tensor
                              ) -> tuple[FPIOutput, list[torch.Tensor], list[torch.Tensor]]:
        """The forward pass and the backbone maps it used (UAV, satellite), e.g. for a teacher loss."""
        feats_uav, feats_sat = self.features(uav, sat)
        search = self.neck(feats_sat)
        if self.search_residual:
            search = search + feats_sat[0]
        return self.head(search, feats_uav[0], (sat.shape[-2], sat.shape[-1])), feats_uav, feats_sat


class OSFPIFPN(FPIModel):
    """OS-FPI(FPN*): the OS-PCPVT backbone, a satellite-only FPN (width 64 with the authors' unused P6/P7) and a
    1x1 conv from P3 straight to the heatmap: no correlation, no ASPP, no offset head. The UAV image acts only
    through the backbone's attention. The paper gives no head; this is the simplest that fits its count.

    Forward: as :class:`OSFPI`, ``offset`` is ``None``.
    """

    def __init__(
        self,
        *,
        embed_dims: Sequence[int] = (64, 128, 320),
        num_heads: Sequence[int] = (1, 2, 5),
        mlp_ratios: Sequence[float] = (8, 8, 4),
        depths: Sequence[int] = (3, 4, 6),
        sr_ratios: Sequence[int] = (8, 4, 2),
        drop_path_rate: float = 0.2,
        norm_layer: Any = partial(nn.LayerNorm, eps=1e-6),
        fpn_width: int = 64,
        fpn_extra_levels: bool = True,
        input_norm: bool = False,
        uav_size: int = 96,
        sat_size: int = 384,
    ) -> None:
        super().__init__(uav_size, sat_size, input_norm)
        self.backbone = PCPVT(embed_dims, num_heads, mlp_ratios, depths, sr_ratios, qkv_bias=True,
                              drop_path_rate=drop_path_rate, norm_layer=norm_layer)
        self.neck = FPN(embed_dims, fpn_width, extra_levels=fpn_extra_levels)
        self.head = MapHead(fpn_width)

    def forward(self, uav: torch.Tensor, sat: torch.Tensor) -> FPIOutput:
        uav, sat = self._prepare(uav, sat)
        _, feats_sat = self.backbone([uav, sat])
        return FPIOutput(self.head(self.neck(feats_sat)[0], (sat.shape[-2], sat.shape[-1])), None)


def _create_osfpi(**kwargs: Any) -> OSFPI:
    return OSFPI(**kwargs)


@register_model("osfpi", uav_size=96, sat_size=384, paper=PaperRef(14.76, 14.28, _PAPER),
                description="OS-FPI as published: OS-PCPVT-S (3 stages), FPN-128, ASPP, correlation, offsets")
def osfpi(**kwargs: Any) -> OSFPI:
    """OS-FPI exactly as published (released configuration)."""
    return _create_osfpi(**kwargs)


@register_model("osfpi_fpn", uav_size=96, sat_size=384, paper=PaperRef(13.84, 10.42, _PAPER),
                description="OS-FPI(FPN*): backbone + satellite FPN-64 -> 1x1 conv heatmap (head not published)")
def osfpi_fpn(**kwargs: Any) -> OSFPIFPN:
    """OS-FPI(FPN*) ablation of the paper."""
    return OSFPIFPN(**kwargs)


@register_model("osfpi_s", uav_size=96, sat_size=384, ours=True,
                description="ours: small CPU OS-FPI (32/64/128, depths 1/1/2), NCC correlation, search residual")
def osfpi_s(**kwargs: Any) -> OSFPI:
    """Our small OS-FPI for CPU training from scratch (not a published model)."""
    args: dict[str, Any] = dict(
        embed_dims=(32, 64, 128), num_heads=(1, 2, 4), mlp_ratios=(8, 8, 4), depths=(1, 1, 2),
        sr_ratios=(8, 4, 2), drop_path_rate=0.0, fpn_width=32, fpn_extra_levels=False,
        normalized_corr=True, search_residual=True, zero_init_peg=True)
    args.update(kwargs)
    return _create_osfpi(**args)
