"""Inference fast paths for the FPI networks on CPU (and CUDA): one callable per path, the same outputs.

A path wraps a network in eval mode and returns a function ``(uav, sat) -> FPIOutput`` taking float32 tensors in
[0, 1] (``(B, 3, Hu, Wu)``, ``(B, 3, Hs, Ws)``) and returning float32 outputs, so callers do not care which one runs:

| path | what it does |
|---|---|
| ``fp32`` | the network as trained, float32, eager (the baseline) |
| ``bf16`` | bf16 autocast around the float32 network (matmuls and convolutions in bf16, weights cast per call) |
| ``bf16_cl`` | the weights themselves in bf16 and channels-last activations: no per-call casts, oneDNN's fast layouts |
| ``compile`` | ``bf16_cl`` compiled by ``torch.compile`` (Inductor) with weight freezing: fused elementwise ops and |
|  | prepacked oneDNN weights. The first call compiles (tens of seconds; Inductor's on-disk cache shortens later |
|  | starts); it needs a C++ compiler |

The correlation and the NCC statistics run in float32 in every path (see :mod:`model.heads`). :func:`auto_path`
picks the fastest path the machine supports without a compiler at start-up (``bf16_cl`` on CPUs with fast bf16,
else ``fp32``); ``compile`` is chosen explicitly (it pays off for a long-running daemon).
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
    """The default path for ``device``: ``bf16_cl`` where bf16 is fast (CPU with AMX/AVX-512-bf16, or CUDA)."""
    dev = torch.device(device)
    if dev.type == "cuda":
        return "bf16_cl"
    return "bf16_cl" if bf16_supported() else "fp32"


def _float_out(out: FPIOutput) -> FPIOutput:
    return FPIOutput(out.cls.float(), None if out.offset is None else out.offset.float())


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
        base = net.to(dev)

        @torch.inference_mode()
        def run_autocast(uav: torch.Tensor, sat: torch.Tensor) -> FPIOutput:
            with torch.autocast(dev.type, dtype=torch.bfloat16):
                return _float_out(base(uav.to(dev), sat.to(dev)))
        return run_autocast
    fast = copy.deepcopy(net).to(dev).to(torch.bfloat16).to(memory_format=torch.channels_last)
    fn: Callable = fast
    if path == "compile":
        import torch._inductor.config as inductor_config

        inductor_config.freezing = True
        fn = torch.compile(fast, dynamic=False)

    def run_bf16(uav: torch.Tensor, sat: torch.Tensor) -> FPIOutput:
        with torch.no_grad():
            u = uav.to(dev, torch.bfloat16).contiguous(memory_format=torch.channels_last)
            s = sat.to(dev, torch.bfloat16).contiguous(memory_format=torch.channels_last)
            return _float_out(fn(u, s))
    return run_bf16
