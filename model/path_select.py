"""The ``auto`` inference path for the CPU at hand: by capability, else by a short measured probe (cached).

:func:`choose_path` decides in this order:

1. CUDA, or a CPU whose capability settles it (AMX / AVX-512-bf16: ``bf16``, which passes ``make bench``'s accuracy
   guard and starts at once): no probe.
2. Otherwise the candidates of :func:`candidate_paths` for the CPU's kind (AVX2 / AVX-512 without bf16 / other x86:
   ``fp32``, ``fp32_cl`` and, when allowed, ``fp32_compile``; ARM with bf16: ``fp32``, ``bf16``, ``fp32_cl``; ARM
   without: ``fp32``, ``fp32_cl``) are timed on the real network at the real input sizes, interleaved in rounds,
   within ``budget_s`` seconds of timing (each candidate's first call — its warm-up, and the compilation of a
   compiled path, bounded separately by ``compile_budget_s`` — is not counted in it). Every candidate first passes
   the guard of :func:`guard_failure` on the probe input against ``fp32``'s output, or is rejected. The pick is the
   fastest that passed, if its median beats ``fp32``'s by :data:`MIN_GAIN`; else ``fp32`` (so ``auto`` is never
   slower than fp32 eager by more than the probe's own noise).
3. The decision is cached in ``$NAVSVC_CACHE_DIR`` (default ``~/.cache/navsvc``) ``/paths/KEY.json``, KEY from the
   CPU (:meth:`model.cpu_caps.CpuCaps.key`), torch's version and thread count, the weights' digest, the input sizes
   and the candidates: a later start on the same machine with the same weights reads it and runs no probe.

The timer (``timer``) and the runner factory (``factory``) are seams for tests (fake timings, no sleeps).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import statistics
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import torch
from torch import nn
from torch.nn import functional as F

from model.base import FPIOutput
from model.cpu_caps import CpuCaps
from model.fastpath import PATH_DTYPE, Runner, capability_path, compiler_available, make_runner, this_cpu
from model.postprocess import postprocess

log = logging.getLogger(__name__)

#: a candidate must beat ``fp32``'s median by this fraction to be picked (the probe's noise on a shared machine)
MIN_GAIN = 0.05
#: timing rounds at most (every candidate is timed once in the first round, whatever the budget)
MAX_ROUNDS = 6
CACHE_VERSION = 1

Timer = Callable[[str, Runner, torch.Tensor, torch.Tensor], float]
Factory = Callable[[nn.Module, str, torch.device], Runner]


def default_budget_s() -> float:
    """The probe's timing budget when the caller gives none: ``$NAVSVC_PROBE_S`` (0 disables the probe: the
    capability's pick, e.g. for a test suite), else 4 s."""
    env = os.environ.get("NAVSVC_PROBE_S", "").strip()
    try:
        return max(0.0, float(env)) if env else 4.0
    except ValueError:
        log.warning("NAVSVC_PROBE_S=%r is not a number of seconds: using 4", env)
        return 4.0


def cache_dir() -> Path:
    """``$NAVSVC_CACHE_DIR`` or ``~/.cache/navsvc``."""
    env = os.environ.get("NAVSVC_CACHE_DIR")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "navsvc"


def weights_digest(path: str | os.PathLike[str]) -> str:
    """sha256 (16 hex digits) of a weights file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def candidate_paths(caps: CpuCaps, *, allow_compile: bool = False) -> tuple[str, ...]:
    """The paths ``auto`` may pick on ``caps``; one path means the capability decides (no probe)."""
    settled = capability_path(caps)
    if settled != "fp32":
        return (settled,)
    if caps.kind == "arm_bf16":
        return ("fp32", "bf16", "fp32_cl")
    out = ("fp32", "fp32_cl")
    return out + ("fp32_compile",) if allow_compile and compiler_available() else out


@dataclass(frozen=True)
class PathChoice:
    """What ``auto`` resolved to and why. ``timings_ms``: probe medians per timed candidate; ``rejected``: candidate
    -> reason; ``source``: ``capability``, ``probe`` or ``cache``."""

    path: str
    source: str
    reason: str
    cpu: str
    candidates: tuple[str, ...]
    timings_ms: dict[str, float] = field(default_factory=dict)
    rejected: dict[str, str] = field(default_factory=dict)
    probe_s: float = 0.0
    key: str = ""

    def as_dict(self) -> dict[str, object]:
        d = asdict(self)
        d["candidates"] = list(self.candidates)
        return d


def probe_inputs(uav_px: int, sat_px: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """A smooth random satellite image (a real peak to find, unlike white noise) and its centre quarter, resized to
    ``uav_px``, as the UAV view."""
    gen = torch.Generator().manual_seed(seed)
    sat = F.interpolate(torch.rand(1, 3, max(4, sat_px // 16), max(4, sat_px // 16), generator=gen), size=sat_px,
                        mode="bilinear", align_corners=False).clamp(0, 1)
    q = sat_px // 4
    uav = F.interpolate(sat[..., q:-q or None, q:-q or None], size=uav_px, mode="bilinear", align_corners=False)
    return uav.contiguous(), sat


def logit_tolerance(path: str, spread: float) -> float:
    """Mean |logit - fp32 logit| that ``path`` may show, for logits of standard deviation ``spread``: in bf16, 4
    roundings of its 8-bit mantissa (eps 2^-7), which dominate everything else; in float32, where a path differs from
    eager only in kernel choice and summation order, 64 eps (reordered sums of K terms drift by ~sqrt(K) eps per
    layer, K up to 512 here; still ~1000x below bf16's)."""
    dtype = PATH_DTYPE.get(path, torch.float32)
    return (4 if dtype == torch.bfloat16 else 64) * torch.finfo(dtype).eps * spread


def guard_failure(path: str, out: FPIOutput, ref: FPIOutput, tol_px: float = 1.0) -> str | None:
    """Why ``out`` (from ``path``) is not ``ref`` (``fp32``) to the path's own precision, or None: the mean logit
    deviation within :func:`logit_tolerance`, and the post-processed peak within ``tol_px`` (the guard of
    :mod:`navsvc.evaluation.guard`, on one input)."""
    if out.cls.shape != ref.cls.shape:
        return f"output shape {tuple(out.cls.shape)} != {tuple(ref.cls.shape)}"
    err = float((out.cls.float() - ref.cls.float()).abs().mean())
    tol = logit_tolerance(path, float(ref.cls.float().std()))
    if not err <= tol:
        return f"mean logit deviation {err:.3g} > {tol:.3g}"
    a = postprocess(ref.cls.float(), None if ref.offset is None else ref.offset.float()).peak_rc[0]
    b = postprocess(out.cls.float(), None if out.offset is None else out.offset.float()).peak_rc[0]
    move = float((a.float() - b.float()).abs().max())
    return f"peak moved {move:.0f} px" if move > tol_px else None


def _wall_ms(path: str, run: Runner, uav: torch.Tensor, sat: torch.Tensor) -> float:
    t0 = time.perf_counter()
    run(uav, sat)
    return (time.perf_counter() - t0) * 1e3


def probe(net: nn.Module, candidates: tuple[str, ...], uav_px: int, sat_px: int, *,
          device: torch.device | str = "cpu", budget_s: float = 4.0, compile_budget_s: float = 60.0,
          timer: Timer = _wall_ms, factory: Factory = make_runner) -> tuple[str, dict[str, float], dict[str, str], str]:
    """Time ``candidates`` (``fp32`` first: the reference) on ``net``; returns (pick, medians ms, rejected, reason)."""
    dev = torch.device(device)
    uav, sat = probe_inputs(uav_px, sat_px)
    uav, sat = uav.to(dev), sat.to(dev)
    order = ("fp32",) + tuple(c for c in candidates if c != "fp32")
    runners: dict[str, Runner] = {}
    rejected: dict[str, str] = {}
    ref: FPIOutput | None = None
    for path in order:
        t0 = time.perf_counter()
        try:
            run = factory(net, path, dev)
            out = run(uav, sat)  # warm-up (and compilation), not timed
        except Exception as exc:  # noqa: BLE001 - a candidate that cannot run is rejected, not fatal
            rejected[path] = f"failed: {type(exc).__name__}: {exc}"[:200]
            continue
        first_s = time.perf_counter() - t0
        if path in ("compile", "fp32_compile") and first_s > compile_budget_s:
            rejected[path] = f"compiled in {first_s:.0f} s > {compile_budget_s:.0f} s"
            continue
        if ref is None:
            ref = out
        else:
            why = guard_failure(path, out, ref)
            if why:
                rejected[path] = f"guard: {why}"
                continue
        runners[path] = run
    if "fp32" not in runners:
        raise RuntimeError(f"probe: the fp32 reference does not run: {rejected.get('fp32')}")
    samples: dict[str, list[float]] = {p: [] for p in runners}
    deadline = time.perf_counter() + budget_s
    for rnd in range(MAX_ROUNDS):  # the first round runs in full; later ones stop at the deadline
        for path, run in runners.items():
            if rnd and time.perf_counter() > deadline:
                break
            samples[path].append(timer(path, run, uav, sat))
        if time.perf_counter() > deadline:
            break
    medians = {p: round(statistics.median(v), 3) for p, v in samples.items() if v}
    for p in runners:
        if p not in medians:
            rejected[p] = "not timed within the budget"
    base = medians["fp32"]
    best = min(medians, key=medians.__getitem__)
    if best != "fp32" and medians[best] <= base * (1 - MIN_GAIN):
        return best, medians, rejected, f"{best} {medians[best]:.1f} ms vs fp32 {base:.1f} ms"
    return "fp32", medians, rejected, (f"no candidate {100 * MIN_GAIN:.0f} % faster than fp32 {base:.1f} ms"
                                       if len(medians) > 1 else "only fp32 was timed")


def _key(caps: CpuCaps, weights_id: str, uav_px: int, sat_px: int, candidates: tuple[str, ...], dev: str) -> str:
    text = json.dumps([CACHE_VERSION, caps.key(), torch.__version__, torch.get_num_threads(), weights_id, uav_px,
                       sat_px, list(candidates), dev])
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _read_cached(file: Path) -> PathChoice | None:
    try:
        d = json.loads(file.read_text(encoding="utf-8"))
        d["candidates"] = tuple(d["candidates"])
        return PathChoice(**{**d, "source": "cache"})
    except (OSError, ValueError, TypeError, KeyError) as exc:
        if file.exists():
            log.warning("path cache %s unreadable (%s): probing again", file, exc)
        return None


def choose_path(net: nn.Module, *, weights_id: str, uav_px: int, sat_px: int, device: torch.device | str = "cpu",
                caps: CpuCaps | None = None, allow_compile: bool = False, budget_s: float | None = None,
                compile_budget_s: float = 60.0, cache: Path | None = None, timer: Timer = _wall_ms,
                factory: Factory = make_runner) -> PathChoice:
    """The ``auto`` path for ``net`` (weights ``weights_id``) at ``uav_px``/``sat_px`` on ``device`` (see the module
    docstring). ``budget_s`` <= 0 disables the probe (the capability's pick; None: :func:`default_budget_s`);
    ``cache`` None: :func:`cache_dir`."""
    dev = torch.device(device)
    budget_s = default_budget_s() if budget_s is None else budget_s
    caps = caps or this_cpu()
    if dev.type == "cuda":
        return PathChoice("bf16", "capability", "CUDA", caps.model, ("bf16",))
    cands = candidate_paths(caps, allow_compile=allow_compile)
    if len(cands) == 1 or budget_s <= 0:
        why = f"{caps.kind} CPU" if len(cands) == 1 else "probe disabled (budget 0 s)"
        choice = PathChoice(capability_path(caps), "capability", why, caps.describe(), cands)
        log.info("inference path auto -> %s (%s; %s)", choice.path, choice.reason, caps.describe())
        return choice
    key = _key(caps, weights_id, uav_px, sat_px, cands, dev.type)
    file = (cache or cache_dir()) / "paths" / f"{key}.json"
    cached = _read_cached(file)
    if cached is not None:
        log.info("inference path auto -> %s (cached probe %s: %s; %s)", cached.path, file, cached.reason,
                 ", ".join(f"{p} {ms:.1f} ms" for p, ms in cached.timings_ms.items()))
        return cached
    t0 = time.perf_counter()
    pick, medians, rejected, reason = probe(net, cands, uav_px, sat_px, device=dev, budget_s=budget_s,
                                            compile_budget_s=compile_budget_s, timer=timer, factory=factory)
    choice = PathChoice(pick, "probe", reason, caps.describe(), cands, medians, rejected,
                        round(time.perf_counter() - t0, 2), key)
    log.info("inference path auto -> %s (probe %.1f s at %d/%d px on %s: %s; timed %s%s)", pick, choice.probe_s,
             uav_px, sat_px, caps.describe(), reason, ", ".join(f"{p} {ms:.1f} ms" for p, ms in medians.items()),
             "".join(f"; {p} rejected: {r}" for p, r in rejected.items()))
    try:
        file.parent.mkdir(parents=True, exist_ok=True)
        tmp = file.with_suffix(".tmp")
        tmp.write_text(json.dumps(choice.as_dict(), indent=2) + "\n", encoding="utf-8")
        tmp.replace(file)
    except OSError as exc:
        log.warning("path cache %s not written (%s): the next start probes again", file, exc)
    return choice
