"""OS-FPI localizer: the trained network of :mod:`model` behind the ``Localizer`` seam.

Pipeline for one frame: the north-up UAV view is resized to the network's ``uav_size`` (96) and the window to its
``sat_size`` (384; :meth:`OsfpiLocalizer.window_px` asks the estimator for windows of that size, so usually no
resampling happens); off-map window pixels are filled with the mean colour of the valid ones (as in training);
one forward pass on an inference path of :mod:`model.fastpath` (default ``auto``, :func:`model.path_select.choose_path`:
``bf16`` autocast on CPUs with AMX/AVX-512-bf16; elsewhere the fastest of that CPU's candidates in a probe of a few
seconds at construction, cached per machine and weights; ``path`` overrides, e.g. ``compile`` — faster, but tens of
seconds of compilation in the warm-up pass at construction); :func:`model.postprocess`
(sigmoid, 33x33 Hanning filter, argmax, plus the predicted sub-pixel offset at the argmax when ``use_offset``).
The network's position is in pixel-index coordinates of the 384 window (centre of pixel i at i); the window
convention puts it at i + 0.5, and a window of another size is reached by scaling with
``window.size_px / sat_size``.

Confidence (in [0, 1]): ``(p1 - p2) / p1`` where ``p1`` is the Hanning-filtered heatmap at its peak and ``p2`` the
highest filtered value outside a disc of ``exclusion_frac * sat_size`` pixels around the peak: a single isolated peak
gives ~1, two equal peaks (repeated texture) give ~0, a flat map gives 0.

sigma_m (1-sigma horizontal error, metres): ``sigma_px * (window side in m / sat_size) / max(confidence, 0.05)``,
i.e. ``sigma_px`` network pixels for a fully confident peak, growing as the peak becomes ambiguous. This formula is
uncalibrated (Step 5 calibrates it against measured errors).

Weights: a file written by :func:`model.train.export_weights` (``{"arch", "model_kwargs", "state_dict", ...}``,
fp16) or a training checkpoint (``{"model", "config", ...}``); both are read with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import logging
import math
import os
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

import model as _model_pkg
from maps import Window
from model import postprocess
from model.checkpoint import load_network
from model.errors import CheckpointError
from model.errors import ConfigError
from model.fastpath import PATHS, make_runner
from model.path_select import PathChoice, choose_path, weights_digest

from ..errors import LocalizerError
from ..preprocess import UavView
from .base import Fix, Localizer, on_map, register_localizer

log = logging.getLogger(__name__)

#: the shipped weights (``model/weights/osfpi.pt`` inside the installed ``model`` package)
DEFAULT_WEIGHTS = Path(_model_pkg.__file__).resolve().parent / "weights" / "osfpi.pt"


def load_weights(path: str | os.PathLike[str], arch: str | None = None) -> tuple[torch.nn.Module, dict[str, Any]]:
    """Build the network stored in ``path`` (float32, eval mode); returns it and the file's metadata (no tensors).

    ``arch`` overrides the architecture recorded in the file. Raises :class:`LocalizerError` for a missing or
    unusable file (see :func:`model.checkpoint.load_network`).
    """
    try:
        return load_network(path, arch)
    except CheckpointError as exc:
        raise LocalizerError(f"osfpi: {exc}") from exc


def _resize(image: np.ndarray, size: int) -> np.ndarray:
    if image.shape[0] == size and image.shape[1] == size:
        return image
    interp = cv2.INTER_AREA if image.shape[0] > size else cv2.INTER_LINEAR
    return cv2.resize(image, (size, size), interpolation=interp)


def _mask_off_map(cls: torch.Tensor, valid: np.ndarray) -> torch.Tensor:
    """Heatmap logits ``(B, 1, H, W)`` with the cells over invalid (off-map) window pixels pushed far down, so that
    no peak, nor a side peak of the confidence, lies off the map."""
    h, w = cls.shape[-2:]
    keep = valid if valid.shape == (h, w) else \
        cv2.resize(valid.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
    return cls.masked_fill(torch.from_numpy(~keep).to(cls.device), -1e4)


def _to_tensor(image: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float().div_(255.0).unsqueeze(0)


@register_localizer("osfpi")
class OsfpiLocalizer(Localizer):
    """OS-FPI heatmap localizer.

    ``weights``: weights file (default: the shipped ``model/weights/osfpi.pt``); ``arch``: override the recorded
    architecture; ``use_offset``: add the offset head's sub-pixel refinement; ``threads``: torch CPU threads
    (``torch.set_num_threads``, process-wide); ``path``: inference path, ``"auto"`` or one of
    :data:`model.fastpath.PATHS` (``fp32``, ``bf16``, ``bf16_cl``, ``compile``); ``bf16``: legacy switch, ``False``
    means ``path="fp32"``, ``True`` means ``"bf16_cl"``, ``"auto"`` leaves ``path`` alone;
    ``device``: ``"cpu"``, ``"cuda"`` or None (CUDA when available); ``exclusion_frac``: side-peak exclusion radius
    as a fraction of ``sat_size``; ``sigma_px``: 1-sigma error of a fully confident peak in network pixels;
    ``min_confidence``: below it no fix is returned (default 0: always a fix, as the paper evaluates);
    ``scale_match``: resample the window so that it has the UAV input's ground resolution (``footprint_m /
    uav_size``), i.e. the satellite input is ``side_m * uav_size / footprint_m`` pixels (a multiple of 32 within
    ``[min_sat_px, max_sat_px]``) instead of always ``sat_size``: the network then compares the two views at one
    scale, as template matching does (on 64 Susch hard pairs with a 100 m footprint in a 400 m window, the shipped
    ``osfpi_s`` scores RDS 88.5 at matched scale against 56.8 over the training mix of scales); needs the view's
    footprint (``needs_footprint``). On by default; ``scale_match=False`` feeds every window at ``sat_size`` as the
    paper does. ``probe_s``: seconds of timing for ``auto``'s probe where the CPU's capability does not settle the
    path (0: no probe, the capability's pick; default ``$NAVSVC_PROBE_S`` or 4; :mod:`model.path_select`); ``probe_compile_s``: > 0 lets the probe try
    ``fp32_compile`` too, rejected if compiling takes longer than that (only with ``scale_match=False``: a compiled
    path recompiles for every new input size). The choice is in :attr:`path_choice`.
    """

    needs_footprint = True  # with the default scale_match (set per instance)
    #: the training windows' ground sides (metres)
    window_side_range_m = (180.0, 463.0)

    def __init__(self, weights: str | os.PathLike[str] | None = None, arch: str | None = None,
                 use_offset: bool = True, threads: int | None = None, bf16: bool | str = "auto",
                 device: str | None = None, path: str = "auto", exclusion_frac: float = 0.1, sigma_px: float = 3.0,
                 min_confidence: float = 0.0, scale_match: bool = True, min_sat_px: int = 128,
                 max_sat_px: int = 768, probe_s: float | None = None, probe_compile_s: float = 0.0):
        if bf16 not in ("auto", True, False):
            raise LocalizerError(f"bf16 must be 'auto', True or False, got {bf16!r}")
        if threads:
            torch.set_num_threads(int(threads))
        self.weights = Path(weights) if weights is not None else DEFAULT_WEIGHTS
        net, self.meta = load_weights(self.weights, arch)
        self.arch = self.meta["arch"]
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        if isinstance(bf16, bool) and path == "auto":
            path = "bf16_cl" if bf16 else "fp32"
        if path != "auto" and path not in PATHS:
            raise LocalizerError(f"osfpi path must be 'auto' or one of {', '.join(PATHS)}, got {path!r}")
        self.use_offset = bool(use_offset)
        self.uav_size = int(net.uav_size)
        self.sat_size = int(net.sat_size)
        self.exclusion_frac = float(exclusion_frac)
        self.sigma_px = float(sigma_px)
        self.min_confidence = float(min_confidence)
        if not isinstance(scale_match, bool):
            raise LocalizerError(f"osfpi scale_match must be true or false, got {scale_match!r}")
        for name, v in (("min_sat_px", min_sat_px), ("max_sat_px", max_sat_px)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 32 or v % 32:
                raise LocalizerError(f"osfpi {name} must be a multiple of 32 >= 32, got {v!r}")
        if min_sat_px > max_sat_px:
            raise LocalizerError(f"osfpi min_sat_px {min_sat_px} exceeds max_sat_px {max_sat_px}")
        self.scale_match = scale_match
        self.needs_footprint = scale_match
        self.min_sat_px, self.max_sat_px = int(min_sat_px), int(max_sat_px)
        net = net.to(self.device)
        self.path_choice: PathChoice | None = None
        if path == "auto":
            for name, v in (("probe_s", probe_s), ("probe_compile_s", probe_compile_s)):
                if v is None and name == "probe_s":
                    continue
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0:
                    raise LocalizerError(f"osfpi {name} must be a number of seconds >= 0, got {v!r}")
            self.path_choice = choose_path(
                net, weights_id=weights_digest(self.weights), uav_px=self.uav_size, sat_px=self.sat_size,
                device=self.device, allow_compile=probe_compile_s > 0 and not scale_match, budget_s=None if probe_s is None else float(probe_s),
                compile_budget_s=float(probe_compile_s))
            path = self.path_choice.path
        self.path = path
        self.net = net  # builds the runner of ``path``

    @property
    def net(self) -> torch.nn.Module:
        """The float32 network; assigning one rebuilds the inference runner on :attr:`path`."""
        return self._net

    @net.setter
    def net(self, value: torch.nn.Module) -> None:
        try:
            run = make_runner(value, self.path, self.device)
        except ConfigError as exc:
            raise LocalizerError(f"osfpi path {self.path!r}: {exc}") from exc
        # one warm-up pass now, so that the first camera frame does not pay for it: oneDNN primitive creation,
        # and on the ``compile`` path the whole compilation (tens of seconds, before the daemon takes frames)
        t0 = time.perf_counter()
        with torch.no_grad():
            run(torch.zeros(1, 3, int(value.uav_size), int(value.uav_size), device=self.device),
                torch.zeros(1, 3, int(value.sat_size), int(value.sat_size), device=self.device))
        log.info("osfpi: inference path %s ready (warm-up %.1f s)", self.path, time.perf_counter() - t0)
        self._run = run
        self._net = value

    def window_px(self, side_m: float) -> int:
        return self.max_sat_px if self.scale_match else self.sat_size

    def net_sat_px(self, view: UavView, window: Window) -> int:
        """Side in pixels of the satellite input for ``window``: ``sat_size``, or with ``scale_match`` the size at
        which the window has the UAV input's ground resolution, rounded to a multiple of 32 and clamped."""
        foot = float(view.footprint_m)
        if not self.scale_match or not math.isfinite(foot) or foot <= 0:
            return self.sat_size
        px = window.m_per_px * window.size_px * self.uav_size / foot
        return int(min(self.max_sat_px, max(self.min_sat_px, 32 * round(px / 32))))

    # -- inference -------------------------------------------------------------------------------------------------
    @torch.no_grad()
    def _forward(self, view: UavView, window: Window):
        sat = window.image
        if not window.valid.all():
            sat = sat.copy()
            fill = sat[window.valid].mean(axis=0) if window.valid.any() else np.full(3, 127.0)
            sat[~window.valid] = fill.astype(np.uint8)
        uav_t = _to_tensor(_resize(view.image, self.uav_size)).to(self.device)
        sat_t = _to_tensor(_resize(sat, self.net_sat_px(view, window))).to(self.device)
        out = self._run(uav_t, sat_t)
        cls = out.cls if window.valid.all() else _mask_off_map(out.cls, window.valid)
        return cls, out.offset

    def _confidence(self, filtered: np.ndarray, peak_r: int, peak_c: int) -> float:
        p1 = float(filtered[peak_r, peak_c])
        if not p1 > 0:
            return 0.0
        h, w = filtered.shape
        rr, cc = np.ogrid[:h, :w]
        radius = max(1.0, self.exclusion_frac * h)
        outside = (rr - peak_r) ** 2 + (cc - peak_c) ** 2 > radius ** 2
        p2 = float(filtered[outside].max()) if outside.any() else 0.0
        return float(np.clip((p1 - p2) / p1, 0.0, 1.0))

    def _fix(self, rc_index: np.ndarray, confidence: float, window: Window, net_px: int) -> Fix | None:
        if confidence < self.min_confidence:
            return None
        scale = window.size_px / net_px
        row = (float(rc_index[0]) + 0.5) * scale
        col = (float(rc_index[1]) + 0.5) * scale
        if not on_map(window, row, col):  # the filtered peak (or its offset) can still step off the map's edge
            return None
        m_per_net_px = window.m_per_px * window.size_px / net_px
        sigma_m = self.sigma_px * m_per_net_px / max(confidence, 0.05)
        return Fix(row=row, col=col, confidence=confidence, sigma_m=sigma_m)

    def localize_variants(self, view: UavView, window: Window) -> dict[str, Fix | None]:
        """Both refinements from one forward pass: ``{"offset": fix, "no_offset": fix}`` (``offset`` is absent
        for a network without an offset head)."""
        cls, offset = self._forward(view, window)
        pred = postprocess(cls, offset)
        peak = pred.peak_rc[0].cpu().numpy()
        conf = self._confidence(pred.filtered[0].cpu().numpy(), int(peak[0]), int(peak[1]))
        net_px = int(cls.shape[-1])
        out: dict[str, Fix | None] = {}
        if offset is not None:
            out["offset"] = self._fix(pred.rc[0].cpu().numpy().astype(np.float64), conf, window, net_px)
        out["no_offset"] = self._fix(peak.astype(np.float64), conf, window, net_px)
        return out

    def primary_variant(self, variants: dict[str, Fix | None]) -> str:
        """The key of ``variants`` that :meth:`localize` returns."""
        return "offset" if self.use_offset and "offset" in variants else "no_offset"

    def localize(self, view: UavView, window: Window) -> Fix | None:
        variants = self.localize_variants(view, window)
        return variants[self.primary_variant(variants)]
