"""The shipped model's speed: ``python -m model.bench --shipped`` (and ``make bench``'s ``shipped`` section).

:func:`shipped_model` times the weights the ``osfpi`` localizer loads by default (``model/weights/osfpi.pt``, the
``osfpi_s`` variant) as the localizer runs them: the network built from the file
(:func:`model.checkpoint.load_network`), batch 1 at the variant's own input sizes (UAV 96, satellite 384 px), each
frame one forward pass on an inference path plus :func:`model.postprocess` (the Hanning-filtered peak and the offset
refinement). The paths timed are the
caller's (``model.bench``: the ones that make sense for the CPU, :func:`model.bench.default_paths`) and whatever
``auto`` picks here (:func:`model.path_select.choose_path`, a fresh probe in an empty cache folder, compile candidates
off as in the localizer's default), interleaved in rounds so that a drift of the machine's speed moves every path
alike. Each path's output on the probe input is checked against ``fp32``'s with ``auto``'s own guard
(:func:`model.path_select.guard_failure`).

Unlike ``model.bench``'s ``inference`` rows (the published 15.85 GMac ``osfpi`` with random weights), these are the
numbers issue 19's speed target is about: the model that ships.
"""

from __future__ import annotations

import logging
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from model.checkpoint import load_network
from model.complexity import measure
from model.fastpath import COMPILED_PATHS, compiler_available, make_runner
from model.path_select import choose_path, guard_failure, probe_inputs, weights_digest
from model.postprocess import postprocess

log = logging.getLogger(__name__)

#: the weights the ``osfpi`` localizer loads by default (inside the installed ``model`` package)
SHIPPED_WEIGHTS = Path(__file__).resolve().parent / "weights" / "osfpi.pt"


def _interleaved_ms(frames: dict[str, Callable[[], object]], runs: int, rounds: int) -> dict[str, list[float]]:
    """``runs`` timed calls of every frame function (ms), ``rounds`` rounds each calling every path in turn."""
    per_round = max(1, -(-runs // rounds))
    out: dict[str, list[float]] = {p: [] for p in frames}
    for _ in range(rounds):
        for path, frame in frames.items():
            frame()  # one untimed call: the previous path's caches are not this one's
            for _ in range(per_round):
                t0 = time.perf_counter()
                frame()
                out[path].append((time.perf_counter() - t0) * 1e3)
    return out


def shipped_model(paths: list[str], runs: int = 30, rounds: int = 5, weights: str | Path | None = None,
                  probe_s: float | None = None) -> dict[str, Any]:
    """Median and p95 ms per frame (forward + post-processing, batch 1) of the shipped weights on ``paths`` and on
    ``auto``'s pick; ``probe_s``: ``auto``'s probe budget (None: the localizer's default, ``$NAVSVC_PROBE_S`` or 4 s).
    Returns the weights' record (architecture, training step, GMac, input sizes), ``auto``'s choice and one row per
    path (``median_ms``, ``p95_ms``, ``runs``, ``first_call_s``, ``speedup_vs_fp32``, ``guard``: ``"ok"`` or why the
    path's output is not ``fp32``'s; a compiled path without a C++ compiler: ``skipped``)."""
    file = Path(weights) if weights is not None else SHIPPED_WEIGHTS
    net, meta = load_network(file)
    uav_px, sat_px = int(net.uav_size), int(net.sat_size)
    with tempfile.TemporaryDirectory(prefix="navsvc-bench-shipped-") as tmp:
        choice = choose_path(net, weights_id=weights_digest(file), uav_px=uav_px, sat_px=sat_px, cache=Path(tmp),
                             budget_s=probe_s)
    timed = list(dict.fromkeys([*paths, choice.path]))
    uav, sat = probe_inputs(uav_px, sat_px)
    no_compiler = not compiler_available()
    rows: dict[str, dict[str, Any]] = {p: {"skipped": "no C++ compiler"} for p in timed
                                       if p in COMPILED_PATHS and no_compiler}
    frames: dict[str, Callable[[], object]] = {}
    outputs: dict[str, Any] = {}
    for path in [p for p in timed if p not in rows]:
        t0 = time.perf_counter()
        run = make_runner(net, path)
        outputs[path] = out = run(uav, sat)  # the warm-up (and, for a compiled path, the compilation)
        postprocess(out.cls, out.offset)
        rows[path] = {"first_call_s": round(time.perf_counter() - t0, 2)}

        def frame(run=run) -> object:
            out = run(uav, sat)
            return postprocess(out.cls, out.offset).rc

        frames[path] = frame
    log.info("shipped model %s (%s): timing %s, %d runs each", file.name, meta["arch"], ", ".join(frames), runs)
    for path, ts in _interleaved_ms(frames, runs, rounds).items():
        rows[path].update({"median_ms": round(float(np.median(ts)), 2),
                           "p95_ms": round(float(np.percentile(ts, 95)), 2), "runs": len(ts)})
        if "fp32" in outputs:
            rows[path]["guard"] = guard_failure(path, outputs[path], outputs["fp32"]) or "ok"
    base = rows.get("fp32", {}).get("median_ms")
    for row in rows.values():
        if base and "median_ms" in row:
            row["speedup_vs_fp32"] = round(base / row["median_ms"], 2)
    return {"weights": file.name, "weights_digest": weights_digest(file), "arch": meta["arch"],
            "step": meta.get("step"), "samples": meta.get("samples"), "gmac": round(measure(net).macs / 1e9, 3),
            "uav_px": uav_px, "sat_px": sat_px, "batch": 1, "threads": torch.get_num_threads(),
            "auto": choice.as_dict(), "paths": rows}
