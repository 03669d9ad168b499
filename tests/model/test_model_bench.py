"""``python -m model.bench --profile PATH``: where a path's time per frame goes, by operator group."""

from __future__ import annotations

import pytest

from model.bench import main, profile_path

pytestmark = pytest.mark.timeout(120)


def test_profile_groups_cover_the_frame():
    ms = profile_path("fp32", frames=1)
    wall = ms.pop("wall_ms_profiled")
    groups = {k: v for k, v in ms.items()}
    for name in ("linear layers (compiled: GELU fused in)", "convolutions", "attention (SDPA)", "FFT transforms"):
        assert groups[name] > 0, name
    # self times of the main thread's operators add up to about the frame (OpenMP workers run inside them)
    assert 0.5 * wall <= sum(groups.values()) <= 1.2 * wall


def test_profile_cli_refuses_an_unknown_path(capsys):
    with pytest.raises(SystemExit):
        main(["--profile", "warp9"])
    assert "warp9" in capsys.readouterr().err


def test_inference_measures_the_roofline_between_the_timed_rounds(monkeypatch):
    """The matmul probes run once per round, after the paths (so machine drift moves both alike); the roofline is
    their median and every path's ratio is taken against it."""
    import model.bench as bench

    calls: list[str] = []
    rates = iter([1.0, 0.5, 2.0, 3.0, 1.5, 9.0])  # fp32, bf16 alternating per round: bf16 probes 0.5, 3.0, 9.0

    def fake_probe(dtype, n=2048, reps=8):
        calls.append(str(dtype))
        return next(rates)

    monkeypatch.setattr(bench, "matmul_tflops", fake_probe)
    res = bench.inference(["fp32"], runs=3, macs=int(1.5e9), rounds=3)
    rf = res.pop("roofline")
    assert calls == ["torch.float32", "torch.bfloat16"] * 3
    assert rf["bf16_tflops"] == 3.0 and rf["bf16_tflops_range"] == [0.5, 9.0] and rf["fp32_tflops"] == 1.5
    assert rf["osfpi_bf16_roofline_ms"] == 1.0  # 2 * 1.5 GMAC at 3 TFLOP/s
    row = res["fp32"]
    assert row["runs"] == 3 and row["x_roofline"] == round(row["median_ms"] / 1.0, 2)


def test_profile_lists_the_costliest_operators_with_their_shapes():
    ms = profile_path("fp32", frames=1, top=4)
    rows = ms["top_ops"]
    assert len(rows) == 4
    assert rows == sorted(rows, key=lambda r: -r["ms_per_frame"])
    assert all(r["input_shapes"] and r["calls_per_frame"] > 0 for r in rows)
    linear = [r for r in rows if r["op"] == "aten::addmm"]
    assert linear and all(0 < r["tflops"] < 50 for r in linear)  # a FLOP rate, not a unit slip
