"""Fast inference paths and exports reproduce the float32 network (tiny OS-FPI, random weights)."""

from __future__ import annotations

import pytest
import torch

from model import create_model, postprocess
from model.errors import ConfigError
from model.export import ExportError, export, run_exported
from model.fastpath import PATHS, auto_path, bf16_supported, make_runner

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


@pytest.mark.parametrize("path", ["bf16", "bf16_cl"])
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
