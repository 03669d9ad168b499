"""``make bench``'s page block: one section per machine, each row naming its CPU, other machines' sections kept."""

from __future__ import annotations

from sim.bench_page import MARK_BEGIN, MARK_END, machine_id, write_page


def _run(cpu: str, kind: str, ms: float) -> dict:
    caps = {"cpu": cpu, "kind": kind, "features": ["avx2", "fma"], "torch_capability": "AVX2"}
    return {"machine": {"cpu": cpu, "cores": 2, "memory_gb": 8.0, "system": "Linux", "cpu_caps": caps,
                        "loadavg": "1.00 0.50 0.20"},
            "date": "2026-12-17 10:00 UTC", "wall_s": 60.0, "loadavg_end": "1.10 0.60 0.30",
            "model": {"threads": 2, "cpu": caps,
                      "auto": {"path": "fp32_cl", "source": "probe", "reason": "fp32_cl faster", "probe_s": 3.0,
                               "timings_ms": {"fp32": 2 * ms, "fp32_cl": ms}, "rejected": {}},
                      "roofline": {"fp32_tflops": 0.1, "bf16_tflops": 0.05, "osfpi_gmac": 15.8,
                                   "osfpi_bf16_roofline_ms": 600.0},
                      "inference": {"fp32": {"median_ms": 2 * ms, "p95_ms": 2 * ms, "x_roofline": 1.0,
                                             "speedup_vs_fp32": 1.0, "first_call_s": 1.0},
                                    "fp32_cl": {"median_ms": ms, "p95_ms": ms, "x_roofline": 0.5,
                                                "speedup_vs_fp32": 2.0, "first_call_s": 1.0}}}}


def test_each_machine_keeps_its_section(tmp_path):
    page = tmp_path / "performance.md"
    legacy = "Machine: Old Xeon, 2 cores; measured long ago.\n\n| `fp32` | 182.2 |\n"
    page.write_text(f"# Performance\n\n{MARK_BEGIN}\n\n{legacy}{MARK_END}\n\nAfter.\n")
    epyc, xeon = _run("AMD EPYC", "avx2", 400.0), _run("Intel(R) Xeon(R) Processor", "amx", 90.0)
    write_page(page, epyc)
    text = page.read_text()
    assert "Old Xeon" in text and "| AMD EPYC (avx2) | `fp32_cl` (auto) | 400.0 |" in text  # legacy kept
    assert "load average at start 1.00 0.50 0.20, at end 1.10 0.60 0.30" in text
    write_page(page, xeon)
    write_page(page, _run("AMD EPYC", "avx2", 300.0))  # a rerun replaces only its own section
    text = page.read_text()
    assert text.count(f"<!-- BENCH-MACHINE {machine_id(epyc)} -->") == 1 and "| 300.0 |" in text
    assert "| 400.0 |" not in text and "| Intel Xeon (amx) | `fp32_cl` (auto) | 90.0 |" in text
    assert text.startswith("# Performance") and text.endswith(f"{MARK_END}\n\nAfter.\n")
    old_xeon = {**xeon, "machine": {**xeon["machine"], "cpu": "Old Xeon"}}
    write_page(page, old_xeon)  # a run on the CPU the legacy content names replaces it
    assert "measured long ago" not in page.read_text()


def _shipped(auto_ms: float) -> dict:
    return {"weights": "osfpi.pt", "arch": "osfpi_s", "step": 1855, "gmac": 1.54, "uav_px": 96, "sat_px": 384,
            "batch": 1, "threads": 2, "auto": {"path": "fp32_cl", "source": "probe", "reason": "fp32_cl faster"},
            "paths": {"fp32": {"median_ms": 2 * auto_ms, "p95_ms": 2.5 * auto_ms, "first_call_s": 0.4, "runs": 30,
                               "speedup_vs_fp32": 1.0, "guard": "ok"},
                      "fp32_cl": {"median_ms": auto_ms, "p95_ms": 1.5 * auto_ms, "first_call_s": 0.5, "runs": 30,
                                  "speedup_vs_fp32": 2.0, "guard": "ok"},
                      "fp32_compile": {"skipped": "no C++ compiler"}}}


def test_the_shipped_model_table_and_its_target(tmp_path):
    page = tmp_path / "performance.md"
    page.write_text(f"{MARK_BEGIN}\n{MARK_END}\n")
    write_page(page, _run("AMD EPYC", "avx2", 400.0))  # a bench.json from before the shipped section
    assert "Shipped model" not in page.read_text()
    write_page(page, {**_run("AMD EPYC", "avx2", 400.0), "shipped": _shipped(150.0)})
    text = page.read_text()
    assert "| CPU | shipped model (osfpi_s, weights step 1855) | median ms |" in text
    assert "| AMD EPYC (avx2) | `fp32_cl` (auto) | 150.0 | 225.0 | 0.5 | 2.00 | ok |" in text
    assert "| AMD EPYC (avx2) | `fp32_compile` | no C++ compiler |" in text
    assert "<= 120 ms per frame: **not met** (`auto`'s `fp32_cl` 150.0 ms median)" in text
    write_page(page, {**_run("Intel(R) Xeon(R) Processor", "amx", 90.0), "shipped": _shipped(35.0)})
    assert "Target on Intel Xeon (amx): <= 40 ms per frame: met" in page.read_text()
