"""Inference fast paths for the FPI networks on CPU (and CUDA): one callable per path, the same outputs.

A path wraps a network in eval mode and returns a function ``(uav, sat) -> FPIOutput`` taking float32 tensors in
[0, 1] (``(B, 3, Hu, Wu)``, ``(B, 3, Hs, Ws)``) and returning float32 outputs, so callers do not care which one runs:

| path | what it does |
|---|---|
| ``fp32`` | the network as trained, float32, eager (the baseline) |
| ``bf16`` | bf16 autocast around (a copy of) the float32 network (matmuls and convolutions in bf16) |
| ``bf16_cl`` | the weights themselves in bf16 and channels-last activations: no per-call casts, oneDNN's fast layouts |
| ``compile`` | ``bf16`` (autocast, so the same numerics) compiled by ``torch.compile`` (Inductor) with weight |
|  | freezing: bf16 weights prepacked for oneDNN, casts and elementwise ops fused into the neighbouring kernels. |
|  | The first call compiles (tens of seconds; Inductor's on-disk cache shortens later starts); it needs a C++ |
|  | compiler |
| ``fp32_cl`` | float32, channels-last activations (oneDNN's blocked convolutions; the numerics of ``fp32`` up to |
|  | summation order) — a candidate where bf16 is not fast |
| ``fp32_compile`` | ``fp32`` compiled by ``torch.compile`` with frozen weights (float32 numerics; compiles like |
|  | ``compile``, and again for every new input size) |

In every bf16 path the first patch embedding (the 4x4 convolution that reads the images, and its norm) stays in
float32: rounding the input pixels themselves to bf16's 8-bit mantissa is what moved post-processed heatmap peaks
by more than 1 px on 5-10 % of the Seneca pairs (measured with the shipped weights; with that layer in float32 the
share within 1 px was 99.2 % on the same pairs for ``bf16``, 97.5 % for ``bf16_cl``, whose residual stream and
norms are bf16 too). ``compile`` keeps autocast's float32 residual stream and norms: on this project's 2-core machine
it ran as fast as ``torch.compile`` of ``bf16_cl`` (56.8 vs 56.0 ms, interleaved runs) with ``bf16``'s numerics.
The correlation and the NCC statistics run in float32 in every path (see :mod:`model.heads`). :func:`auto_path`
is the choice by capability alone: ``bf16`` on CPUs with AMX / AVX-512-bf16 (and on CUDA) — it keeps the shipped
weights' post-processed peak within 1 px of float32 on >= 99 % of pairs (``make bench``'s accuracy guard) and starts
at once — else ``fp32``. Where the capability does not settle it (AVX2, AVX-512 without bf16, ARM), the ``osfpi``
localizer's ``auto`` times the candidates for that CPU at start-up (:mod:`model.path_select`). ``compile`` (the
fastest on AMX, same guard, but tens of seconds of compilation at start) and ``bf16_cl`` are chosen explicitly
(``[localizer.options] path``).
"""

from __future__ import annotations

import copy
import functools
import logging
import shutil
from typing import Callable

import torch
from torch import nn

from model.base import FPIOutput
from model.cpu_caps import CpuCaps, detect
from model.errors import ConfigError
from model.heads import keep_fft_out_of_compiled_graphs

log = logging.getLogger(__name__)

PATHS = ("fp32", "bf16", "bf16_cl", "compile", "fp32_cl", "fp32_compile")
#: each path's compute dtype (what its numerical tolerance against ``fp32`` is made of)
PATH_DTYPE = {"fp32": torch.float32, "bf16": torch.bfloat16, "bf16_cl": torch.bfloat16, "compile": torch.bfloat16,
              "fp32_cl": torch.float32, "fp32_compile": torch.float32}
COMPILED_PATHS = ("compile", "fp32_compile")
Runner = Callable[[torch.Tensor, torch.Tensor], FPIOutput]


def bf16_supported() -> bool:
    """True on CPUs with fast bf16 matrix products that torch uses (AMX, AVX-512-bf16, ARM bf16; :mod:`model.cpu_caps`)."""
    return this_cpu().fast_bf16


@functools.cache
def this_cpu() -> CpuCaps:
    """This machine's CPU capabilities (read once)."""
    return detect()


def compiler_available() -> bool:
    """Whether ``torch.compile``'s CPU backend can build kernels here (it calls a C++ compiler)."""
    return any(shutil.which(c) for c in ("g++", "c++", "clang++"))


def capability_path(caps: CpuCaps) -> str:
    """The path a CPU's capabilities alone pick: ``bf16`` on x86 with fast bf16 (AMX, AVX-512-bf16), else ``fp32``
    (on ARM bf16 the guard has not been measured on hardware: the probe of :mod:`model.path_select` decides)."""
    return "bf16" if caps.fast_bf16 and caps.kind in ("amx", "avx512_bf16") else "fp32"


def auto_path(device: torch.device | str = "cpu") -> str:
    """The default path for ``device`` by capability: ``bf16`` on CUDA and on CPUs with AMX/AVX-512-bf16, else ``fp32``."""
    dev = torch.device(device)
    if dev.type == "cuda":
        return "bf16"
    return capability_path(this_cpu())


def _float_out(out: FPIOutput) -> FPIOutput:
    return FPIOutput(out.cls.float(), None if out.offset is None else out.offset.float())


class _Float32(nn.Module):
    """Runs ``inner`` in float32 (autocast off, floating inputs cast up) and casts floating outputs to
    ``out_dtype`` (None: leave them float32) — a float32 island inside a bf16 network."""

    def __init__(self, inner: nn.Module, out_dtype: torch.dtype | None = None):
        super().__init__()
        self.inner = inner.float()
        self.out_dtype = out_dtype

    def _cast(self, x):
        if torch.is_tensor(x) and x.is_floating_point():
            return x.to(self.out_dtype) if self.out_dtype is not None else x
        if isinstance(x, tuple):
            return tuple(self._cast(v) for v in x)
        return x

    def forward(self, x: torch.Tensor, *args, **kwargs):
        with torch.autocast(x.device.type, enabled=False):
            return self._cast(self.inner(x.float(), *args, **kwargs))


def _input_layer_fp32(net: nn.Module, out_dtype: torch.dtype | None) -> nn.Module:
    """``net`` with its backbone's first patch embedding in float32 (see the module docstring); networks without
    a ``backbone.patch_embeds`` list (the two-stream baselines) are returned unchanged."""
    embeds = getattr(getattr(net, "backbone", None), "patch_embeds", None)
    if isinstance(embeds, nn.ModuleList) and len(embeds) and not isinstance(embeds[0], _Float32):
        embeds[0] = _Float32(embeds[0], out_dtype)
    return net


def make_runner(net: nn.Module, path: str = "auto", device: torch.device | str | None = None) -> Runner:
    """A ``(uav, sat) -> FPIOutput`` function running ``net`` (not modified: paths that change dtype or layout
    work on a copy) on ``path`` (one of :data:`PATHS` or ``"auto"``)."""
    dev = torch.device(device or next(net.parameters()).device)
    if path == "auto":
        path = auto_path(dev)
    if path not in PATHS:
        raise ConfigError(f"unknown inference path {path!r}; known: auto, {', '.join(PATHS)}")
    if path in ("bf16", "bf16_cl", "compile") and dev.type == "cpu" and not bf16_supported():
        log.warning("inference path %s on a CPU without fast bf16: expect it to be slower than fp32", path)
    if path in COMPILED_PATHS and dev.type == "cpu" and not compiler_available():
        raise ConfigError(f"inference path {path!r} needs a C++ compiler (g++/clang++) on PATH")
    net = net.eval()
    if path == "fp32":
        base = net.to(dev)

        @torch.inference_mode()
        def run_fp32(uav: torch.Tensor, sat: torch.Tensor) -> FPIOutput:
            return _float_out(base(uav.to(dev), sat.to(dev)))
        return run_fp32
    if path == "bf16":
        base = _input_layer_fp32(copy.deepcopy(net).to(dev), None)

        @torch.inference_mode()
        def run_autocast(uav: torch.Tensor, sat: torch.Tensor) -> FPIOutput:
            with torch.autocast(dev.type, dtype=torch.bfloat16):
                return _float_out(base(uav.to(dev), sat.to(dev)))
        return run_autocast
    if path in COMPILED_PATHS:
        return _compiled(net, dev, bf16=path == "compile")
    if path == "fp32_cl":
        cl = copy.deepcopy(net).to(dev).to(memory_format=torch.channels_last)

        @torch.inference_mode()
        def run_fp32_cl(uav: torch.Tensor, sat: torch.Tensor) -> FPIOutput:
            return _float_out(cl(uav.to(dev).contiguous(memory_format=torch.channels_last),
                                 sat.to(dev).contiguous(memory_format=torch.channels_last)))
        return run_fp32_cl
    fast = copy.deepcopy(net).to(dev).to(torch.bfloat16).to(memory_format=torch.channels_last)
    fast = _input_layer_fp32(fast, torch.bfloat16)

    def run_bf16(uav: torch.Tensor, sat: torch.Tensor) -> FPIOutput:
        with torch.no_grad():
            u = uav.to(dev).contiguous(memory_format=torch.channels_last)  # float32: the input layer is float32
            s = sat.to(dev).contiguous(memory_format=torch.channels_last)
            return _float_out(fast(u, s))
    return run_bf16


def _compiled(net: nn.Module, dev: torch.device, bf16: bool) -> Runner:
    """``torch.compile`` (Inductor, frozen weights) on a copy of ``net``: of the ``bf16`` autocast path (``compile``),
    or of the float32 network (``fp32_compile``)."""
    import torch._inductor.config as inductor_config

    inductor_config.freezing = True  # weights become constants: cast (bf16) and prepacked once
    keep_fft_out_of_compiled_graphs()
    base = copy.deepcopy(net).to(dev)
    if bf16:
        base = _input_layer_fp32(base, None)

    def forward(uav: torch.Tensor, sat: torch.Tensor) -> FPIOutput:
        with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=bf16):
            return base(uav, sat)
    compiled = torch.compile(forward, dynamic=False)

    def run_compiled(uav: torch.Tensor, sat: torch.Tensor) -> FPIOutput:
        with torch.no_grad():
            return _float_out(compiled(uav.to(dev), sat.to(dev)))
    return run_compiled
