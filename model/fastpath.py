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

In every bf16 path the first patch embedding (the 4x4 convolution that reads the images, and its norm) stays in
float32: rounding the input pixels themselves to bf16's 8-bit mantissa is what moved post-processed heatmap peaks
by more than 1 px on 5-10 % of the Seneca pairs (measured with the shipped weights; with that layer in float32 the
share within 1 px was 99.2 % on the same pairs for ``bf16``, 97.5 % for ``bf16_cl``, whose residual stream and
norms are bf16 too). ``compile`` keeps autocast's float32 residual stream and norms: on this project's 2-core machine
it ran as fast as ``torch.compile`` of ``bf16_cl`` (56.8 vs 56.0 ms, interleaved runs) with ``bf16``'s numerics.
The correlation and the NCC statistics run in float32 in every path (see :mod:`model.heads`). :func:`auto_path`
picks ``bf16`` on CPUs with fast bf16 (and on CUDA) — it keeps the shipped weights' post-processed peak within 1 px
of float32 on >= 99 % of pairs (``make bench``'s accuracy guard) and starts at once — else ``fp32``. ``compile``
(the fastest, same guard, but tens of seconds of compilation at start) and ``bf16_cl`` are chosen explicitly
(``[localizer.options] path``).
"""

from __future__ import annotations

import copy
import logging
import shutil
from typing import Callable

import torch
from torch import nn

from model.base import FPIOutput
from model.errors import ConfigError
from model.heads import keep_fft_out_of_compiled_graphs

log = logging.getLogger(__name__)

PATHS = ("fp32", "bf16", "bf16_cl", "compile")
Runner = Callable[[torch.Tensor, torch.Tensor], FPIOutput]


def bf16_supported() -> bool:
    """True on CPUs whose torch build reports fast bf16 matmul (AMX or AVX-512-bf16)."""
    try:
        cap = torch.backends.cpu.get_cpu_capability()
    except AttributeError:
        return False
    if "AMX" in cap or "AVX512_BF16" in cap:
        return True
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            flags = f.read()
    except OSError:
        return False
    return cap == "AVX512" and ("avx512_bf16" in flags or "amx_bf16" in flags)


def compiler_available() -> bool:
    """Whether ``torch.compile``'s CPU backend can build kernels here (it calls a C++ compiler)."""
    return any(shutil.which(c) for c in ("g++", "c++", "clang++"))


def auto_path(device: torch.device | str = "cpu") -> str:
    """The default path for ``device``: ``bf16`` where bf16 is fast (CPU with AMX/AVX-512-bf16, or CUDA)."""
    dev = torch.device(device)
    if dev.type == "cuda":
        return "bf16"
    return "bf16" if bf16_supported() else "fp32"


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
    if path == "compile" and dev.type == "cpu" and not compiler_available():
        raise ConfigError("inference path 'compile' needs a C++ compiler (g++/clang++) on PATH")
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
    if path == "compile":
        return _compiled_autocast(net, dev)
    fast = copy.deepcopy(net).to(dev).to(torch.bfloat16).to(memory_format=torch.channels_last)
    fast = _input_layer_fp32(fast, torch.bfloat16)

    def run_bf16(uav: torch.Tensor, sat: torch.Tensor) -> FPIOutput:
        with torch.no_grad():
            u = uav.to(dev).contiguous(memory_format=torch.channels_last)  # float32: the input layer is float32
            s = sat.to(dev).contiguous(memory_format=torch.channels_last)
            return _float_out(fast(u, s))
    return run_bf16


def _compiled_autocast(net: nn.Module, dev: torch.device) -> Runner:
    """``torch.compile`` (Inductor, frozen weights) of the ``bf16`` autocast path on a copy of ``net``."""
    import torch._inductor.config as inductor_config

    inductor_config.freezing = True  # weights become constants: cast to bf16 and prepacked once
    keep_fft_out_of_compiled_graphs()
    base = _input_layer_fp32(copy.deepcopy(net).to(dev), None)

    def forward(uav: torch.Tensor, sat: torch.Tensor) -> FPIOutput:
        with torch.autocast(dev.type, dtype=torch.bfloat16):
            return base(uav, sat)
    compiled = torch.compile(forward, dynamic=False)

    def run_compiled(uav: torch.Tensor, sat: torch.Tensor) -> FPIOutput:
        with torch.no_grad():
            return _float_out(compiled(uav.to(dev), sat.to(dev)))
    return run_compiled
