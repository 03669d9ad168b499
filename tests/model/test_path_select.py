"""The ``auto`` inference path: CPU capability from flags, the probe's pick (fake timings through the timer seam, no
sleeps), the accuracy guard on every candidate, and the per machine+weights cache (tiny OS-FPI, random weights)."""

from __future__ import annotations

import json

import pytest
import torch

from model import create_model
from model.base import FPIOutput
from model.cpu_caps import from_flags, parse_cpuinfo
from model.fastpath import capability_path, make_runner
from model.path_select import MIN_GAIN, candidate_paths, choose_path, guard_failure, probe_inputs

pytestmark = pytest.mark.timeout(120)

TINY = dict(embed_dims=(16, 32, 40), num_heads=(1, 2, 2), depths=(1, 1, 1), uav_size=48, sat_size=192)
#: flags lines as /proc/cpuinfo prints them (trimmed to the tail that matters, plus some noise)
XEON_AMX = "fpu sse2 avx avx2 fma avx512f avx512bw avx512_vnni avx512_bf16 amx_bf16 amx_tile amx_int8"
EPYC_ZEN3 = ("fpu de pse tsc msr sse sse2 ht syscall nx fxsr_opt pdpe1gb lm pni ssse3 fma cx16 sse4_1 sse4_2 avx f16c "
             "avx2 bmi2 sha_ni vaes vpclmulqdq")
SKYLAKE_SP = "fpu sse2 avx avx2 fma avx512f avx512dq avx512cd avx512bw avx512vl"
NEOVERSE_V1 = "fp asimd evtstrm aes pmull sha1 sha2 crc32 atomics fphp asimdhp cpuid asimdrdm sve i8mm bf16"
CORTEX_A76 = "fp asimd evtstrm aes pmull sha1 sha2 crc32 atomics fphp asimdhp cpuid asimdrdm lrcpc dcpop asimddp"


@pytest.mark.parametrize("flags, arch, torch_cap, kind, fast", [
    (XEON_AMX, "x86_64", "AVX512", "amx", True),
    (XEON_AMX, "x86_64", "AVX2", "amx", False),  # torch told to dispatch AVX2 kernels: bf16 is not fast there
    ("avx2 fma avx512f avx512_bf16", "x86_64", "AVX512", "avx512_bf16", True),
    (SKYLAKE_SP, "x86_64", "AVX512", "avx512", False),
    (EPYC_ZEN3, "x86_64", "AVX2", "avx2", False),
    ("fpu sse2 sse4_2", "x86_64", "DEFAULT", "x86", False),
    (NEOVERSE_V1, "aarch64", "SVE256", "arm_bf16", True),
    (CORTEX_A76, "aarch64", "DEFAULT", "arm", False),
])
def test_capability_from_a_flags_string(flags, arch, torch_cap, kind, fast):
    caps = from_flags(flags, arch=arch, torch_capability=torch_cap)
    assert (caps.kind, caps.fast_bf16) == (kind, fast)
    assert capability_path(caps) == ("bf16" if fast and kind in ("amx", "avx512_bf16") else "fp32")


def test_parse_cpuinfo_reads_x86_and_arm_texts():
    x86 = f"processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC\nflags\t\t: {EPYC_ZEN3}\n\n" \
          f"processor\t: 1\nmodel name\t: AMD EPYC\nflags\t\t: {EPYC_ZEN3}\n"
    caps = parse_cpuinfo(x86, torch_capability="AVX2")
    assert (caps.arch, caps.model, caps.kind) == ("x86_64", "AMD EPYC", "avx2")
    assert caps.features == ("avx2", "fma")
    pi5 = (f"processor\t: 0\nBogoMIPS\t: 108.00\nFeatures\t: {CORTEX_A76}\nCPU implementer\t: 0x41\n"
           f"CPU part\t: 0xd0b\n\nModel\t\t: Raspberry Pi 5 Model B Rev 1.0\n")
    caps = parse_cpuinfo(pi5)
    assert (caps.arch, caps.kind, caps.model) == ("aarch64", "arm", "Raspberry Pi 5 Model B Rev 1.0")
    assert parse_cpuinfo("").kind == "x86"  # nothing readable: no fast path assumed


def test_candidates_follow_the_kind():
    assert candidate_paths(from_flags(XEON_AMX, torch_capability="AVX512")) == ("bf16",)  # capability decides
    assert candidate_paths(from_flags(EPYC_ZEN3, torch_capability="AVX2")) == ("fp32", "fp32_cl")
    assert candidate_paths(from_flags(NEOVERSE_V1, arch="aarch64")) == ("fp32", "bf16", "fp32_cl")
    assert candidate_paths(from_flags(CORTEX_A76, arch="aarch64")) == ("fp32", "fp32_cl")


@pytest.fixture(scope="module")
def tiny():
    torch.manual_seed(0)
    return create_model("osfpi", **TINY).eval()


def fake_timer(ms: dict[str, float], calls: list[str] | None = None):
    """A timer that reports ``ms[path]`` for every run and runs nothing (so the probe's rounds cost no work)."""
    def timer(path, run, uav, sat):
        if calls is not None:
            calls.append(path)
        return ms[path]
    return timer


AVX2 = from_flags(EPYC_ZEN3, model="Test EPYC", torch_capability="AVX2")
ARM_BF16 = from_flags(NEOVERSE_V1, arch="aarch64", model="Test Neoverse", torch_capability="SVE256")


def test_probe_picks_the_fastest_candidate(tiny, tmp_path):
    c = choose_path(tiny, weights_id="w1", uav_px=48, sat_px=192, caps=AVX2, budget_s=0.05, cache=tmp_path,
                    timer=fake_timer({"fp32": 100.0, "fp32_cl": 60.0}))
    assert (c.path, c.source) == ("fp32_cl", "probe")
    assert c.timings_ms == {"fp32": 100.0, "fp32_cl": 60.0} and not c.rejected


def test_probe_keeps_fp32_unless_a_candidate_clearly_wins(tiny, tmp_path):
    near = 100.0 * (1 - MIN_GAIN / 2)  # faster, but within the probe's noise margin
    c = choose_path(tiny, weights_id="w1", uav_px=48, sat_px=192, caps=AVX2, budget_s=0.05, cache=tmp_path,
                    timer=fake_timer({"fp32": 100.0, "fp32_cl": near}))
    assert c.path == "fp32" and "faster than fp32" in c.reason


def test_the_fastest_candidate_is_skipped_when_it_fails_the_guard(tiny, tmp_path):
    """On an ARM-bf16 machine's candidate list, a broken ``fp32_cl`` (the fastest by the fake timings) is rejected by
    the real guard; ``bf16`` (the tiny network's bf16 autocast, emulated here but cheap) passes it and is picked."""
    def factory(net, path, dev):
        run = make_runner(net, path, dev)
        if path != "fp32_cl":
            return run

        def shifted(uav, sat):  # the heatmap rolled by 9 px: the peak moves
            out = run(uav, sat)
            return FPIOutput(torch.roll(out.cls, 9, dims=-1), out.offset)
        return shifted

    calls: list[str] = []
    c = choose_path(tiny, weights_id="w1", uav_px=48, sat_px=192, caps=ARM_BF16, budget_s=0.05, cache=tmp_path,
                    timer=fake_timer({"fp32": 100.0, "bf16": 70.0, "fp32_cl": 20.0}, calls), factory=factory)
    assert c.path == "bf16" and c.candidates == ("fp32", "bf16", "fp32_cl")
    assert c.rejected["fp32_cl"].startswith("guard:") and "fp32_cl" not in calls
    assert set(c.timings_ms) == {"fp32", "bf16"}


def test_guard_tolerance_follows_the_path_precision(tiny):
    uav, sat = probe_inputs(48, 192)
    ref = make_runner(tiny, "fp32")(uav, sat)
    noisy = FPIOutput(ref.cls + 1e-3 * float(ref.cls.std()), ref.offset)  # bf16-sized: 1/8 of its eps
    assert guard_failure("bf16", noisy, ref) is None
    assert "mean logit deviation" in guard_failure("fp32_cl", noisy, ref)  # too much for a float32 path


def test_the_choice_is_cached_per_machine_and_weights(tiny, tmp_path):
    calls: list[str] = []
    timer = fake_timer({"fp32": 100.0, "fp32_cl": 60.0}, calls)
    kw = dict(uav_px=48, sat_px=192, budget_s=0.05, cache=tmp_path, timer=timer)
    first = choose_path(tiny, weights_id="w1", caps=AVX2, **kw)
    n = len(calls)
    again = choose_path(tiny, weights_id="w1", caps=AVX2, **kw)
    assert again.source == "cache" and again.path == first.path and again.key == first.key
    assert len(calls) == n  # no probe
    stored = json.loads((tmp_path / "paths" / f"{first.key}.json").read_text())
    assert stored["path"] == "fp32_cl" and stored["cpu"].startswith("Test EPYC")
    other_weights = choose_path(tiny, weights_id="w2", caps=AVX2, **kw)
    other_cpu = choose_path(tiny, weights_id="w1", caps=from_flags(EPYC_ZEN3, model="Other EPYC",
                                                                   torch_capability="AVX2"), **kw)
    assert other_weights.source == other_cpu.source == "probe"
    assert len({first.key, other_weights.key, other_cpu.key}) == 3
    (tmp_path / "paths" / f"{first.key}.json").write_text("{not json")  # a damaged cache file: probed again
    assert choose_path(tiny, weights_id="w1", caps=AVX2, **kw).source == "probe"


def test_no_probe_where_the_capability_decides_or_the_budget_is_zero(tiny, tmp_path):
    def never(*a):
        raise AssertionError("the probe must not run")
    amx = choose_path(tiny, weights_id="w1", uav_px=48, sat_px=192, budget_s=5, cache=tmp_path, timer=never,
                      caps=from_flags(XEON_AMX, torch_capability="AVX512"))
    off = choose_path(tiny, weights_id="w1", uav_px=48, sat_px=192, budget_s=0, cache=tmp_path, timer=never,
                      caps=AVX2)
    assert (amx.path, amx.source) == ("bf16", "capability")
    assert (off.path, off.source) == ("fp32", "capability")
    assert not (tmp_path / "paths").exists()


def test_localizer_auto_probes_once_per_weights(tmp_path, monkeypatch):
    """The osfpi localizer's ``auto`` on this machine: the capability's pick where it decides (AMX / AVX-512-bf16),
    else a probe (real timings, a tiny network, the smallest budget: one round) whose answer the next start reads."""
    from navsvc.localizers.osfpi import OsfpiLocalizer
    from tests.navsvc.eval_fixtures import write_tiny_weights

    monkeypatch.setenv("NAVSVC_CACHE_DIR", str(tmp_path / "cache"))
    weights = write_tiny_weights(tmp_path / "tiny.pt")
    first = OsfpiLocalizer(weights=str(weights), scale_match=False, probe_s=0.01)
    again = OsfpiLocalizer(weights=str(weights), scale_match=False, probe_s=0.01)
    c = first.path_choice
    assert c is not None and first.path == c.path == again.path
    if len(c.candidates) == 1:
        assert c.source == again.path_choice.source == "capability"
    else:
        assert (c.source, again.path_choice.source) == ("probe", "cache")
        assert set(c.timings_ms) | set(c.rejected) == set(c.candidates)
