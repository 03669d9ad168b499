"""Export a trained network for other runtimes (companion computers without this Python stack's build of torch).

Formats:
- ``torchscript``: ``torch.jit.trace`` of the float32 network at its input sizes, frozen; load with
  ``torch.jit.load`` (any libtorch / PyTorch of the same or a newer minor version, e.g. the Jetson wheels).
- ``onnx``: ONNX (opset 18) through ``torch.onnx.export`` (needs the ``onnx`` and ``onnxscript`` packages:
  ``pip install 'navsvc[export]'``); run with ONNX Runtime, TensorRT (Jetson) or OpenVINO.

Both take ``uav`` ``(1, 3, uav_size, uav_size)`` and ``sat`` ``(1, 3, sat_size, sat_size)`` float32 in [0, 1] and
return ``cls`` logits ``(1, 1, S, S)`` and ``offset`` ``(1, 2, S, S)`` (when the network has an offset head). The
correlation is exported as the direct grouped convolution (:func:`model.heads.direct_correlation`; the FFT form has
no portable operator), which computes the same values. :func:`export` checks the exported model against the
PyTorch network on random inputs and raises when they differ.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from torch import nn

from model.errors import ModelError
from model.heads import direct_correlation

FORMATS = ("torchscript", "onnx")


class ExportError(ModelError):
    """An export that failed or whose result does not reproduce the network."""


class _Plain(nn.Module):
    """The network with a tuple output (tracers and ONNX want tensors, not a NamedTuple)."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, uav: torch.Tensor, sat: torch.Tensor):
        out = self.net(uav, sat)
        return (out.cls,) if out.offset is None else (out.cls, out.offset)


def _inputs(net: nn.Module, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    u, s = int(net.uav_size), int(net.sat_size)
    return torch.rand(1, 3, u, u, generator=g), torch.rand(1, 3, s, s, generator=g)


def export(net: nn.Module, fmt: str, out: str | os.PathLike[str], atol: float = 1e-3) -> Path:
    """Write ``net`` (float32) in ``fmt`` to ``out`` and verify it; returns the path."""
    if fmt not in FORMATS:
        raise ExportError(f"unknown export format {fmt!r}; known: {', '.join(FORMATS)}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    plain = _Plain(net.float().eval()).eval()
    uav, sat = _inputs(net)
    with torch.no_grad(), direct_correlation():
        ref = plain(uav, sat)
        if fmt == "torchscript":
            traced = torch.jit.freeze(torch.jit.trace(plain, (uav, sat), check_trace=False))
            traced.save(str(out))
        else:
            try:
                import onnx  # noqa: F401
                import onnxscript  # noqa: F401
            except ImportError as exc:
                raise ExportError(f"ONNX export needs the onnx and onnxscript packages "
                                  f"(pip install 'navsvc[export]'): {exc}") from None
            names = ["cls"] + (["offset"] if len(ref) == 2 else [])
            try:
                torch.onnx.export(plain, (uav, sat), str(out), input_names=["uav", "sat"], output_names=names,
                                  opset_version=18, dynamo=True, external_data=False)
            except Exception as exc:  # noqa: BLE001  (exporter errors come in many types)
                raise ExportError(f"ONNX export failed: {exc}".splitlines()[0][:500]) from exc
    got = run_exported(out, fmt, uav, sat)
    for name, a, b in zip(("cls", "offset"), ref, got):
        err = float((a - b).abs().max())
        if not err <= atol * max(1.0, float(a.abs().max())):
            raise ExportError(f"{out}: exported {name} differs from the network by {err:.3g}")
    return out


def run_exported(path: str | os.PathLike[str], fmt: str, uav: torch.Tensor, sat: torch.Tensor
                 ) -> tuple[torch.Tensor, ...]:
    """Run an exported file on ``uav``/``sat`` (ONNX through ONNX Runtime when it is installed)."""
    if fmt == "torchscript":
        with torch.no_grad():
            return tuple(torch.jit.load(str(path))(uav, sat))
    try:
        import onnxruntime as ort
    except ImportError as exc:
        raise ExportError(f"checking an ONNX file needs onnxruntime (pip install 'navsvc[export]'): {exc}") from None
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    outs = sess.run(None, {"uav": uav.numpy(), "sat": sat.numpy()})
    return tuple(torch.from_numpy(o) for o in outs)
