"""Fast inference paths and exports reproduce the float32 network (tiny OS-FPI, random weights)."""

from __future__ import annotations

import pytest
import torch

from model import create_model, postprocess
from model.errors import ConfigError
from model.export import ExportError, export, run_exported
from model.fastpath import PATHS, auto_path, bf16_supported, compiler_available, make_runner

pytestmark = pytest.mark.timeout(120)

TINY = dict(embed_dims=(16, 32, 40), num_heads=(1, 2, 2), depths=(1, 1, 1), uav_size=48, sat_size=192)


@pytest.fixture(scope="module")
def tiny():
    torch.manual_seed(0)
    return create_model("osfpi", **TINY).eval()


def _inputs(seed=1):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(1, 3, 48, 48, generator=g), torch.rand(1, 3, 192, 192, generator=g)


def test_fp32_runner_is_the_network(tiny):
    uav, sat = _inputs()
    with torch.no_grad():
        ref = tiny(uav, sat)
    out = make_runner(tiny, "fp32")(uav, sat)
    assert torch.equal(out.cls, ref.cls) and torch.equal(out.offset, ref.offset)


@pytest.mark.parametrize("path", ["bf16", "bf16_cl", pytest.param("compile", marks=pytest.mark.skipif(
    not compiler_available(), reason="torch.compile needs a C++ compiler"))])
def test_bf16_runners_stay_close_and_leave_the_network_alone(tiny, path):
    uav, sat = _inputs()
    before = {k: v.clone() for k, v in tiny.state_dict().items()}
    ref = make_runner(tiny, "fp32")(uav, sat)
    out = make_runner(tiny, path)(uav, sat)
    assert out.cls.dtype == torch.float32 and out.cls.shape == ref.cls.shape
    # bf16 has an 8-bit mantissa: logits agree to a few per cent of their spread, not bit for bit
    spread = float(ref.cls.std())
    assert float((out.cls - ref.cls).abs().mean()) < 0.1 * spread
    assert all(torch.equal(v, tiny.state_dict()[k]) for k, v in before.items())
    assert next(tiny.parameters()).dtype == torch.float32


@pytest.mark.skipif(not compiler_available(), reason="torch.compile needs a C++ compiler")
def test_compile_path_has_the_autocast_numerics(tiny):
    """``compile`` is the ``bf16`` autocast network compiled: its logits sit much closer to ``bf16``'s than to the
    bf16-residual ``bf16_cl``'s, and the FFT correlation stays outside the compiled graph (a graph break)."""
    import torch._dynamo.utils as dynamo_utils

    uav, sat = _inputs(2)
    dynamo_utils.counters.clear()
    comp = make_runner(tiny, "compile")(uav, sat)
    breaks = " ".join(dynamo_utils.counters["graph_break"])
    assert "_fft_correlate" in breaks
    amp, cl = make_runner(tiny, "bf16")(uav, sat), make_runner(tiny, "bf16_cl")(uav, sat)
    to_amp = float((comp.cls - amp.cls).abs().mean())
    assert to_amp < 0.5 * float((cl.cls - amp.cls).abs().mean())


def test_unknown_path_is_refused(tiny):
    with pytest.raises(ConfigError, match="warp9"):
        make_runner(tiny, "warp9")


def test_auto_path_follows_the_cpu():
    assert auto_path("cpu") == ("bf16" if bf16_supported() else "fp32")
    assert set(PATHS) >= {"fp32", "bf16", "bf16_cl", "compile"}


@pytest.mark.parametrize("fmt", ["torchscript", "onnx"])
def test_export_reproduces_the_network(tiny, tmp_path, fmt):
    if fmt == "onnx":
        pytest.importorskip("onnxscript")
        pytest.importorskip("onnxruntime")
    path = export(tiny, fmt, tmp_path / f"tiny.{fmt}")
    uav, sat = _inputs(seed=7)  # other inputs than the ones export() checked
    with torch.no_grad():
        ref = tiny(uav, sat)
    got = run_exported(path, fmt, uav, sat)
    assert torch.allclose(got[0], ref.cls, atol=1e-3, rtol=1e-3)
    assert torch.allclose(got[1], ref.offset, atol=1e-3, rtol=1e-3)
    assert torch.equal(postprocess(got[0], got[1]).peak_rc, postprocess(ref.cls, ref.offset).peak_rc)


def test_export_refuses_unknown_formats(tiny, tmp_path):
    with pytest.raises(ExportError, match="tflite"):
        export(tiny, "tflite", tmp_path / "x")


def test_cli_exports_the_shipped_weights(tmp_path, capsys):
    from model.cli import main

    assert main(["export", "--format", "torchscript", "--out", str(tmp_path / "osfpi.ts")]) == 0
    assert "checked against PyTorch" in capsys.readouterr().out
    assert (tmp_path / "osfpi.ts").stat().st_size > 100_000
    assert main(["export", "--format", "torchscript", "--out", str(tmp_path / "x.ts"),
                 "--weights", str(tmp_path / "missing.pt")]) == 2
    assert "missing.pt" in capsys.readouterr().err
