"""Model benchmark: the machine's matmul roofline, OS-FPI inference per fast path, training throughput.

``python -m model.bench [--threads 2] [--runs 30] [--paths fp32,bf16,bf16_cl,compile] [--json OUT]`` prints one
JSON object (``--profile PATH`` instead prints where that path's time per frame goes, by operator group;
``--shipped [--weights FILE]`` instead times only the shipped model, :mod:`model.bench_shipped`):
- ``cpu``: the CPU's model, kind and decision-relevant flags (:mod:`model.cpu_caps`); the paths timed by default are
  the ones that make sense for it (:func:`default_paths`);
- ``auto``: what the ``auto`` path resolves to here (:func:`model.path_select.choose_path`, a fresh probe: no cache);
- ``roofline``: measured fp32 and (where bf16 is fast) bf16 matmul throughput (TFLOP/s; 2048^3 products, best of
  several) on ``--threads`` threads, and the time OS-FPI's arithmetic would take at the faster rate (2 FLOP per MAC, every
  matrix product counted: conv/linear layers, attention, correlation);
- ``inference``: per path, ms per frame at batch 1 (median and p95 of ``--runs`` timed runs after warm-up, the paths
  interleaved in rounds), the ratio to the bf16 roofline time and the speed-up over ``fp32``; and whether the path's post-processed peak matches
  ``fp32``'s within 1 px on random inputs (random weights: a numerical check, not an accuracy claim);
- ``training``: samples/s of one optimisation step at batch 8 (fp32, and bf16 autocast), at 96/384.

The network is the published ``osfpi`` with random weights (timing does not depend on the values); the shipped
``osfpi_s`` weights, the model the daemon runs, are timed by ``--shipped``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from model.bench_shipped import shipped_model
from model.complexity import measure
from model.cpu_caps import CpuCaps
from model.fastpath import COMPILED_PATHS, PATHS, bf16_supported, compiler_available, make_runner, this_cpu
from model.losses import fpi_loss
from model.postprocess import postprocess
from model.registry import create_model


def matmul_tflops(dtype: torch.dtype, n: int = 2048, reps: int = 8) -> float:
    """Best-of-3 throughput of ``reps`` n x n x n matrix products in ``dtype``."""
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    for _ in range(2):
        a @ b
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(reps):
            a @ b
        best = min(best, (time.perf_counter() - t0) / reps)
    return 2 * n ** 3 / best / 1e12


def _time_ms(fn, runs: int, warmup: int = 3) -> list[float]:
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1e3)
    return out


def inference(paths: list[str], runs: int, macs: int, seed: int = 0, rounds: int = 5,
              bf16_probe: bool | None = None) -> dict[str, Any]:
    """Each path's ms per frame, and the roofline they are compared with. The paths are timed interleaved —
    ``rounds`` rounds, each running every path ``runs / rounds`` times in turn and then the fp32 and bf16 matmul
    probes — so a drift of the machine's speed during the run (tens of per cent on this project's shared 2-core
    machine) moves every path and the roofline alike, and the ratios stay comparable. The roofline is the median
    of the rounds' probes; ``2 * macs`` FLOP at that bf16 rate is the roofline time. Without fast bf16
    (``bf16_probe`` False; None: :func:`bf16_supported`) there is no bf16 probe — an emulated 2048^3 bf16 product
    takes tens of seconds on an AVX2 CPU — and the roofline is the fp32 rate."""
    bf16_probe = bf16_supported() if bf16_probe is None else bf16_probe
    torch.manual_seed(seed)
    net = create_model("osfpi").eval()
    gen = torch.Generator().manual_seed(seed)
    inputs = [(torch.rand(1, 3, 96, 96, generator=gen), torch.rand(1, 3, 384, 384, generator=gen)) for _ in range(8)]
    uav, sat = inputs[0]
    res: dict[str, Any] = {}
    runners: dict[str, Any] = {}
    first_s: dict[str, float] = {}
    for path in paths:
        if path in COMPILED_PATHS and not compiler_available():
            res[path] = {"skipped": "no C++ compiler"}
            continue
        t0 = time.perf_counter()
        runners[path] = make_runner(net, path)
        runners[path](uav, sat)  # compiles, for "compile"
        first_s[path] = time.perf_counter() - t0
        for _ in range(3):
            runners[path](uav, sat)
    per_round = max(1, -(-runs // rounds))
    times: dict[str, list[float]] = {p: [] for p in runners}
    probes: dict[str, list[float]] = {"fp32": [], "bf16": []} if bf16_probe else {"fp32": []}
    for _ in range(rounds):
        for path, run in runners.items():
            times[path] += _time_ms(lambda: run(uav, sat), per_round, warmup=1)
        probes["fp32"].append(matmul_tflops(torch.float32, reps=2))
        if bf16_probe:
            probes["bf16"].append(matmul_tflops(torch.bfloat16, reps=4))
    dtype = "bf16" if bf16_probe else "fp32"
    rate = float(np.median(probes[dtype]))
    roofline_ms = 2 * macs / (rate * 1e12) * 1e3
    res["roofline"] = {
        "fp32_tflops": round(float(np.median(probes["fp32"])), 3), "roofline_dtype": dtype,
        "osfpi_gmac": round(macs / 1e9, 3), "osfpi_roofline_ms": round(roofline_ms, 2)}
    if bf16_probe:
        res["roofline"].update({"bf16_tflops": round(rate, 3), "osfpi_bf16_roofline_ms": round(roofline_ms, 2),
                                "bf16_tflops_range": [round(min(probes["bf16"]), 3), round(max(probes["bf16"]), 3)]})
    ref_peaks = None
    for path, run in runners.items():
        ts = times[path]
        peaks = np.array([postprocess(*run(u, s)).rc[0].numpy() for u, s in inputs])
        if path == "fp32":
            ref_peaks = peaks
        row = {"median_ms": round(float(np.median(ts)), 2), "p95_ms": round(float(np.percentile(ts, 95)), 2),
               "runs": len(ts), "first_call_s": round(first_s[path], 2),
               "x_roofline": round(float(np.median(ts)) / roofline_ms, 2)}
        if ref_peaks is not None:
            dev = np.abs(peaks - ref_peaks).max(axis=1)
            row["peak_within_1px_of_fp32"] = f"{int((dev <= 1).sum())}/{len(dev)}"
        res[path] = row
    if "fp32" in res:
        base = res["fp32"]["median_ms"]
        for row in res.values():
            if "median_ms" in row:
                row["speedup_vs_fp32"] = round(base / row["median_ms"], 2)
    return res


def training(batch: int = 8, steps: int = 3, seed: int = 0) -> dict[str, Any]:
    torch.manual_seed(seed)
    net = create_model("osfpi").train()
    opt = torch.optim.AdamW(net.parameters(), lr=1e-4)
    uav, sat = torch.rand(batch, 3, 96, 96), torch.rand(batch, 3, 384, 384)
    gt = torch.rand(batch, 2) * 0.8 + 0.1
    out: dict[str, Any] = {"batch": batch}
    modes = [("fp32", False)] + ([("bf16", True)] if bf16_supported() else [])
    for name, bf16 in modes:
        def step() -> None:
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                o = net(uav, sat)
            loss = fpi_loss(type(o)(o.cls.float(), o.offset.float()), gt).total
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        ts = _time_ms(step, steps, warmup=1)
        out[f"{name}_samples_per_s"] = round(batch / (float(np.median(ts)) / 1e3), 2)
    return out


_OP_GROUPS = (("linear layers (compiled: GELU fused in)", ("linear", "addmm", "aten::mm", "bmm")),
              ("GELU (eager paths)", ("aten::gelu",)), ("convolutions", ("convolution",)),
              ("attention (SDPA)", ("scaled_dot_product",)), ("FFT transforms", ("_fft_",)),
              ("Inductor kernels", ("graph_", "cpp_fused")))


def profile_path(path: str, frames: int = 5, seed: int = 0, top: int = 0) -> dict[str, Any]:
    """Self CPU time per frame (ms) of ``path`` on the published ``osfpi`` (random weights, 96/384, batch 1) by
    operator group (torch.profiler; Inductor's kernels are named only with ``cpp.enable_kernel_profile``, which this
    sets, so the total runs a little slower than unprofiled). ``top`` > 0 adds ``"top_ops"``: the ``top`` operators
    with the most self time, per input shapes, with their calls and ms per frame and, for matrix products and
    convolutions, the TFLOP/s they ran at."""
    from torch.profiler import ProfilerActivity, profile

    if path == "compile":
        import torch._inductor.config as inductor_config

        inductor_config.cpp.enable_kernel_profile = True
    torch.manual_seed(seed)
    run = make_runner(create_model("osfpi").eval(), path)
    uav, sat = torch.rand(1, 3, 96, 96), torch.rand(1, 3, 384, 384)
    for _ in range(4):
        run(uav, sat)
    with profile(activities=[ProfilerActivity.CPU], record_shapes=top > 0, with_flops=top > 0) as prof:
        t0 = time.perf_counter()
        for _ in range(frames):
            run(uav, sat)
        wall_ms = (time.perf_counter() - t0) * 1e3 / frames
    groups = {name: 0.0 for name, _ in _OP_GROUPS}
    groups["other"] = 0.0
    for ev in prof.key_averages():
        if "Compiled" in ev.key or "Torch-Compiled Region" in ev.key:
            continue  # wrappers: their self time is the kernels' when kernel profiling is off
        ms = ev.self_cpu_time_total / 1e3 / frames
        name = next((g for g, keys in _OP_GROUPS if any(k in ev.key for k in keys)), "other")
        groups[name] += ms
    out: dict[str, Any] = {k: round(v, 2) for k, v in groups.items()}
    out["wall_ms_profiled"] = round(wall_ms, 2)
    if top > 0:
        rows = [ev for ev in prof.key_averages(group_by_input_shape=True)
                if "Compiled" not in ev.key and ev.self_cpu_time_total > 0]
        rows.sort(key=lambda ev: -ev.self_cpu_time_total)
        out["top_ops"] = [_op_row(ev, frames) for ev in rows[:top]]
    return out


def _op_row(ev: Any, frames: int) -> dict[str, Any]:
    """One profiler row: op, input shapes (``"9792x64 512x64"``), calls and ms per frame, TFLOP/s where known
    (the profiler's FLOP count, or ``2 M K N`` of a linear's ``(M, K)`` input and ``(N, K)`` weight)."""
    shapes = [list(x) for x in ev.input_shapes if x]
    flops = float(ev.flops or 0)
    # only the oneDNN linear kernels: aten::linear's self time leaves out its addmm child (counted there)
    if not flops and ev.key.startswith("mkldnn::_linear") and len(shapes) >= 2 and len(shapes[0]) == 2:
        m, k = shapes[0]
        # (X, W, b), or with a fused residual add (X, other, W, b): the (N, K) weight is third when it is 2-D
        weight = shapes[2] if len(shapes) > 2 and len(shapes[2]) == 2 else shapes[1]
        if len(weight) == 2 and weight[1] == k:
            flops = 2.0 * m * k * weight[0] * ev.count
    row: dict[str, Any] = {"op": ev.key, "input_shapes": " ".join("x".join(map(str, x)) for x in shapes[:3]),
                           "calls_per_frame": round(ev.count / frames, 2),
                           "ms_per_frame": round(ev.self_cpu_time_total / 1e3 / frames, 3)}
    if flops:
        row["tflops"] = round(flops / (ev.self_cpu_time_total * 1e-6) / 1e12, 3)
    return row


def default_paths(caps: CpuCaps) -> list[str]:
    """The paths worth timing on ``caps``: the bf16 family where bf16 is fast, else the float32 family (bf16 would be
    emulated: many times slower, and never picked)."""
    if caps.fast_bf16:
        return ["fp32", "bf16", "bf16_cl", "compile"] + (["fp32_cl"] if caps.is_arm else [])
    return ["fp32", "fp32_cl", "fp32_compile"]


def auto_choice(seed: int = 0) -> dict[str, Any]:
    """What ``auto`` resolves to on this machine for the published ``osfpi`` at 96/384: a fresh probe (an empty
    cache folder, so nothing earlier decides it), compile candidates off as in the daemon's default."""
    import tempfile

    from model.path_select import choose_path

    torch.manual_seed(seed)
    net = create_model("osfpi").eval()
    with tempfile.TemporaryDirectory(prefix="navsvc-bench-paths-") as tmp:
        choice = choose_path(net, weights_id="bench-random", uav_px=96, sat_px=384, cache=Path(tmp))
    return choice.as_dict()


def run_all(threads: int, runs: int, paths: list[str], train: bool = True) -> dict[str, Any]:
    torch.set_num_threads(threads)
    caps = this_cpu()
    auto = auto_choice()
    cx = measure(create_model("osfpi"))
    inf = inference(paths, runs, cx.macs)  # every matrix product, attention and correlation in the MACs
    roofline = inf.pop("roofline")
    roofline["osfpi_layer_gmac"] = round(cx.layer_macs / 1e9, 3)
    out: dict[str, Any] = {
        "threads": threads, "torch": torch.__version__, "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cpu": caps.as_dict(), "auto": auto, "roofline": roofline, "inference": inf,
    }
    if train:
        out["training"] = training()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m model.bench", description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--runs", type=int, default=30)
    p.add_argument("--paths", help=f"comma-separated, of {', '.join(PATHS)} (default: the ones that make sense for "
                                   f"this CPU: {','.join(default_paths(this_cpu()))})")
    p.add_argument("--no-train", action="store_true", help="skip the training-throughput measurement")
    p.add_argument("--json", help="also write the result here")
    p.add_argument("--profile", metavar="PATH", help="instead: where one path's time per frame goes, by operator group")
    p.add_argument("--top", type=int, default=0, help="with --profile: also list the N costliest operators by shape")
    p.add_argument("--shipped", action="store_true",
                   help="instead: the shipped weights (osfpi_s), forward + post-processing per path and auto's pick")
    p.add_argument("--weights", help="with --shipped: another weights file (default: model/weights/osfpi.pt)")
    args = p.parse_args(argv)
    if args.top < 0 or (args.top and not args.profile):
        p.error("--top takes a number >= 0 and goes with --profile")
    if args.weights and not args.shipped:
        p.error("--weights goes with --shipped")
    if args.profile:
        if args.profile not in PATHS:
            p.error(f"unknown path {args.profile!r}; known: {', '.join(PATHS)}")
        torch.set_num_threads(args.threads)
        result = profile_path(args.profile, top=args.top)
        print(json.dumps({"path": args.profile, "threads": args.threads, "ms_per_frame": result}, indent=2))
        return 0
    paths = [x for x in args.paths.split(",") if x] if args.paths else default_paths(this_cpu())
    bad = [x for x in paths if x not in PATHS]
    if bad:
        p.error(f"unknown path(s) {', '.join(bad)}; known: {', '.join(PATHS)}")
    if args.shipped:
        torch.set_num_threads(args.threads)
        res = shipped_model(paths, args.runs, weights=args.weights)
    else:
        res = run_all(args.threads, args.runs, paths, train=not args.no_train)
    text = json.dumps(res, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
