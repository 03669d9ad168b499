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
    their median and every path's ratio is taken against it. A stub runner stands in for the network: the bookkeeping
    is under test, not the network (whose 18 forward passes made this 25 s on a loaded 2-core machine)."""
    import torch

    import model.bench as bench
    from model.base import FPIOutput

    calls: list[str] = []
    rates = iter([1.0, 0.5, 2.0, 3.0, 1.5, 9.0])  # fp32, bf16 alternating per round: bf16 probes 0.5, 3.0, 9.0

    def fake_probe(dtype, n=2048, reps=8):
        calls.append(str(dtype))
        return next(rates)

    real_time_ms = bench._time_ms

    def timed(fn, runs, warmup=3):
        calls.append("paths")
        return real_time_ms(fn, runs, warmup)

    def stub_runner(net, path):
        def run(uav, sat):
            cls = torch.zeros(1, 1, 16, 16)
            cls[0, 0, 5, 7] = 1.0
            return FPIOutput(cls, torch.zeros(1, 2, 16, 16))
        return run

    monkeypatch.setattr(bench, "create_model", lambda name: torch.nn.Identity())
    monkeypatch.setattr(bench, "make_runner", stub_runner)
    monkeypatch.setattr(bench, "matmul_tflops", fake_probe)
    monkeypatch.setattr(bench, "_time_ms", timed)
    res = bench.inference(["fp32"], runs=3, macs=int(1.5e9), rounds=3, bf16_probe=True)
    rf = res.pop("roofline")
    assert calls == ["paths", "torch.float32", "torch.bfloat16"] * 3
    assert rf["bf16_tflops"] == 3.0 and rf["bf16_tflops_range"] == [0.5, 9.0] and rf["fp32_tflops"] == 1.5
    assert rf["osfpi_bf16_roofline_ms"] == rf["osfpi_roofline_ms"] == 1.0  # 2 * 1.5 GMAC at 3 TFLOP/s
    row = res["fp32"]
    assert row["runs"] == 3 and row["x_roofline"] == round(row["median_ms"] / 1.0, 2)
    # without fast bf16: no bf16 probe (emulated, tens of seconds a product), the roofline at the fp32 rate
    calls.clear()
    rates = iter([1.0, 3.0, 2.0])
    rf = bench.inference(["fp32"], runs=3, macs=int(1.5e9), rounds=3, bf16_probe=False)["roofline"]
    assert calls == ["paths", "torch.float32"] * 3 and "bf16_tflops" not in rf
    assert (rf["roofline_dtype"], rf["fp32_tflops"], rf["osfpi_roofline_ms"]) == ("fp32", 2.0, 1.5)


def test_profile_lists_the_costliest_operators_with_their_shapes():
    ms = profile_path("fp32", frames=1, top=60)  # which operators lead varies with the machine's state
    rows = ms["top_ops"]
    assert len(rows) == 60
    assert rows == sorted(rows, key=lambda r: -r["ms_per_frame"])
    assert all(r["calls_per_frame"] > 0 for r in rows)
    linear = [r for r in rows if r["op"] == "aten::addmm"]
    assert linear and all(r["input_shapes"].count("x") >= 2 for r in linear)
    assert all(0 <= r["tflops"] < 50 for r in linear)  # a FLOP rate, not a unit slip


def test_op_rows_count_linear_flops_for_both_onednn_argument_layouts():
    from types import SimpleNamespace

    from model.bench import _op_row

    def ev(key, shapes, flops=0):
        return SimpleNamespace(key=key, input_shapes=shapes, count=2, self_cpu_time_total=1000.0, flops=flops)

    plain = _op_row(ev("mkldnn::_linear_pointwise", [[1000, 640], [320, 640], [320], [], []]), frames=1)
    binary = _op_row(ev("mkldnn::_linear_pointwise", [[1000, 640], [1000, 320], [320, 640], [320], []]), frames=1)
    assert plain["tflops"] == binary["tflops"] == 0.819  # 2 calls x 2*1000*640*320 FLOP in 1 ms
    assert plain["input_shapes"] == "1000x640 320x640 320" and plain["calls_per_frame"] == 2
    assert "tflops" not in _op_row(ev("aten::linear", [[1000, 640], [320, 640]]), frames=1)  # its addmm counts
    assert _op_row(ev("aten::addmm", [[32], [100, 64], [64, 32]], flops=10**9), frames=1)["tflops"] == 1.0


def test_shipped_model_times_the_weights_file_on_each_path_and_auto(tmp_path):
    """``--shipped`` on a tiny weights file in the shipped format: the architecture, step and input sizes come from
    the file, every asked path and ``auto``'s pick get a row, each checked against fp32 with auto's guard."""
    import torch

    from model import create_model
    from model.bench_shipped import shipped_model

    tiny = dict(embed_dims=(16, 32, 40), num_heads=(1, 2, 2), depths=(1, 1, 1), uav_size=48, sat_size=192)
    net = create_model("osfpi", **tiny)
    weights = tmp_path / "tiny.pt"
    torch.save({"arch": "osfpi", "model_kwargs": tiny, "step": 7, "samples": 56,
                "state_dict": {k: v.half() if v.is_floating_point() else v for k, v in net.state_dict().items()}},
               weights)
    res = shipped_model(["fp32", "fp32_cl"], runs=2, rounds=2, weights=weights, probe_s=0)  # auto: no probe
    assert (res["arch"], res["step"], res["uav_px"], res["sat_px"], res["batch"]) == ("osfpi", 7, 48, 192, 1)
    assert res["weights"] == "tiny.pt" and 0 < res["gmac"] < 1 and res["auto"]["source"] == "capability"
    rows = res["paths"]
    assert {"fp32", "fp32_cl", res["auto"]["path"]} == set(rows)
    for row in rows.values():
        assert row["runs"] == 2 and 0 < row["median_ms"] <= row["p95_ms"] and row["first_call_s"] >= 0
        assert row["guard"] == "ok" and row["speedup_vs_fp32"] > 0
    assert rows["fp32"]["speedup_vs_fp32"] == 1.0


def test_weights_goes_with_shipped(capsys):
    with pytest.raises(SystemExit):
        main(["--weights", "x.pt"])
    assert "--shipped" in capsys.readouterr().err
