"""Fast inference paths and exports reproduce the float32 network (tiny OS-FPI, random weights)."""

from __future__ import annotations

import pytest
import torch

from model import create_model, postprocess
from model.errors import ConfigError
from model.export import ExportError, export, run_exported
from model.fastpath import PATHS, auto_path, bf16_supported, capability_path, compiler_available, make_runner, this_cpu
from model.path_select import logit_tolerance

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


#: why ``compile`` is skipped where it is: it is the ``bf16`` autocast path compiled, a path for CPUs with fast bf16
COMPILE_SKIP = ("torch.compile needs a C++ compiler (g++/clang++)" if not compiler_available() else
                "no fast bf16 on this CPU (AMX / AVX-512-bf16): 'compile' is the bf16 autocast network compiled, which "
                "auto never picks here and whose Inductor build takes minutes on a loaded 2-core machine; the path "
                "this CPU uses is checked by the [auto] case")
HAS_COMPILE_PATH = compiler_available() and bf16_supported()


def _tolerance(path: str, spread: float) -> float:
    """Mean |logit - float32 logit| a path may show: a few roundings of its compute dtype (bf16: eps 2^-7, i.e.
    2^-8 relative rounding; float32 reorderings: eps 1.2e-7) times the logits' spread (model.path_select)."""
    return logit_tolerance(auto_path("cpu") if path == "auto" else path, spread)


@pytest.mark.parametrize("path", ["bf16", "bf16_cl", "fp32_cl", "auto", pytest.param("compile", marks=pytest.mark.skipif(
    not HAS_COMPILE_PATH, reason=COMPILE_SKIP))])
def test_runners_stay_close_and_leave_the_network_alone(tiny, path):
    """Every path reproduces float32 to its own precision (the tiny network makes bf16 cheap even where bf16 is
    emulated) and works on a copy of the network."""
    uav, sat = _inputs()
    before = {k: v.clone() for k, v in tiny.state_dict().items()}
    ref = make_runner(tiny, "fp32")(uav, sat)
    out = make_runner(tiny, path)(uav, sat)
    assert out.cls.dtype == torch.float32 and out.cls.shape == ref.cls.shape
    err = float((out.cls - ref.cls).abs().mean())
    assert err <= _tolerance(path, float(ref.cls.std())), (path, err, float(ref.cls.std()))
    assert all(torch.equal(v, tiny.state_dict()[k]) for k, v in before.items())
    assert next(tiny.parameters()).dtype == torch.float32


@pytest.mark.skipif(not HAS_COMPILE_PATH, reason=COMPILE_SKIP)
def test_compile_path_has_the_autocast_numerics(tiny):
    """``compile`` is the ``bf16`` autocast network compiled: it deviates from float32 by a bf16-sized amount (a
    float32 graph would sit ~1e-7 relative from it), no more than autocast itself does on this CPU, and its distance to
    autocast stays within autocast's own error budget (two bf16 roundings of the same float32 function, fused
    differently); the FFT correlation stays outside the compiled graph (a graph break)."""
    import torch._dynamo.utils as dynamo_utils

    uav, sat = _inputs(2)
    dynamo_utils.counters.clear()
    comp = make_runner(tiny, "compile")(uav, sat)
    breaks = " ".join(dynamo_utils.counters["graph_break"])
    assert "_fft_correlate" in breaks
    ref, amp = make_runner(tiny, "fp32")(uav, sat), make_runner(tiny, "bf16")(uav, sat)

    def dist(a, b) -> float:
        return float((a.cls - b.cls).abs().mean())

    amp_err, comp_err, to_amp = dist(amp, ref), dist(comp, ref), dist(comp, amp)
    numbers = dict(amp_to_fp32=amp_err, compile_to_fp32=comp_err, compile_to_amp=to_amp)
    assert amp_err > 0, numbers
    assert 0.25 * amp_err < comp_err <= 2 * amp_err, numbers
    assert to_amp <= 2 * amp_err, numbers


def test_unknown_path_is_refused(tiny):
    with pytest.raises(ConfigError, match="warp9"):
        make_runner(tiny, "warp9")


def test_auto_path_follows_the_cpu():
    """By capability alone: bf16 on x86 with fast bf16, else fp32 (the localizer's probe may then pick another)."""
    x86_bf16 = bf16_supported() and this_cpu().kind in ("amx", "avx512_bf16")
    assert auto_path("cpu") == capability_path(this_cpu()) == ("bf16" if x86_bf16 else "fp32")
    assert set(PATHS) >= {"fp32", "bf16", "bf16_cl", "compile", "fp32_cl", "fp32_compile"}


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
