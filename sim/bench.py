"""``make bench``: every speed and memory target of the project, measured on this machine in one run.

Sections (each in its own subprocess, so timings do not share warm caches and each peak RSS is its own):
1. model: ``python -m model.bench`` — matmul roofline (fp32, bf16), OS-FPI at 96/384 batch 1 per inference path
   (median/p95 ms, ratio to the bf16 roofline, speed-up over fp32 eager), training samples/s at batch 8;
   shipped: ``python -m model.bench --shipped`` — the shipped weights (``osfpi_s``, ``model/weights/osfpi.pt``) at
   96/384 batch 1, forward + post-processing (median/p95 ms) per path and on what ``auto`` picks, against issue 19's
   target (:mod:`model.bench_shipped`);
2. maps: ``python -m maps.bench`` — 384 px crops of a 400 m window from a 20000^2 and a 2000^2 COG;
3. daemon: ``navsvc replay`` of the embedded Seneca flight per localizer (frames/s, capture-to-message latency
   p50/p95 from report.json, peak RSS of the replay process — daemon, emulator and localizer together);
4. guard: the fast path's post-processed peak against float32 on UL14-layout sets generated from the embedded data
   (the Seneca photos, and views rendered from the Seneca map with the hard shift profile).

The machine record names the CPU's model, kind and decision-relevant flags (:mod:`model.cpu_caps`) and the load
average at the start and the end; the model and guard sections run the inference paths that make sense for that CPU
(the bf16 family where bf16 is fast, the float32 family elsewhere) and what ``auto`` picks there.

Writes ``bench.json`` and, with ``--page docs/performance.md`` (what ``make bench`` passes; ``--readme`` is the old
name), this machine's section of the page's block between the ``<!-- BENCH-RESULTS -->`` markers, keeping the other
machines' sections (:mod:`sim.bench_page`); ``--render JSON`` fills it from an earlier run's JSON without measuring. ``--quick`` shortens every section (for trying the command, not for numbers).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from model.cpu_caps import CpuCaps

from sim.bench_page import MARK_BEGIN, MARK_END, page_block, write_page  # noqa: F401  (re-exported)

REPO = Path(__file__).resolve().parents[1]
SENECA = REPO / "data" / "seneca"
SECTIONS = ("model", "shipped", "maps", "daemon", "guard")


def _run(cmd: list[str], timeout_s: float = 1800) -> str:
    """Run ``cmd`` in the repository; returns its stdout (raises with its stderr tail when it fails)."""
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=timeout_s, check=False)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"{' '.join(cmd)} ran past {timeout_s} s") from None
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed (rc {proc.returncode}): {proc.stderr[-3000:]}")
    return proc.stdout


def _peak_rss_cmd(cmd: list[str]) -> list[str]:
    """``cmd`` wrapped so that it prints its own peak RSS (VmHWM) to stderr's last line on exit."""
    code = ("import runpy, sys, atexit\n"
            "def _hwm():\n"
            "    for l in open('/proc/self/status'):\n"
            "        if l.startswith('VmHWM:'):\n"
            "            sys.stderr.write('\\nVMHWM_KB ' + l.split()[1] + '\\n')\n"
            "atexit.register(_hwm)\n"
            "sys.argv = sys.argv[1:]\n"
            "runpy.run_module(sys.argv[0], run_name='__main__', alter_sys=True)\n")
    return [sys.executable, "-c", code] + cmd


def _run_rss(module_argv: list[str], timeout_s: float = 1800) -> tuple[str, float, float]:
    t0 = time.perf_counter()
    proc = subprocess.run(_peak_rss_cmd(module_argv), capture_output=True, text=True, cwd=REPO, timeout=timeout_s,
                          check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(module_argv)} failed (rc {proc.returncode}): {proc.stderr[-3000:]}")
    rss = [ln for ln in proc.stderr.splitlines() if ln.startswith("VMHWM_KB ")]
    return proc.stdout, wall, (float(rss[-1].split()[1]) / 1024.0 if rss else float("nan"))


def bench_model(quick: bool) -> dict[str, Any]:
    argv = [sys.executable, "-m", "model.bench", "--threads", "2", "--runs", "5" if quick else "30"]
    if quick:
        argv += ["--paths", _quick_paths(), "--no-train"]
    out = _run(argv)
    return json.loads(out)


def bench_shipped(quick: bool) -> dict[str, Any]:
    argv = [sys.executable, "-m", "model.bench", "--shipped", "--threads", "2", "--runs", "5" if quick else "30"]
    if quick:
        argv += ["--paths", _quick_paths()]
    return json.loads(_run(argv))


def _quick_paths() -> str:
    """``--quick``: fp32 and the one fast path of the CPU's family."""
    return "fp32,bf16_cl" if cpu_caps().fast_bf16 else "fp32,fp32_cl"


def bench_maps(quick: bool) -> dict[str, Any]:
    argv = [sys.executable, "-m", "maps.bench", "--crops", "20" if quick else "60"]
    if quick:
        argv += ["--sizes", "2000", "6000"]
    out = _run(argv)
    return json.loads(out)


def bench_daemon(localizers: list[str], workdir: Path, quick: bool) -> dict[str, Any]:
    res: dict[str, Any] = {}
    seq = SENECA
    if quick:  # the first 30 photos
        seq = workdir / "seneca_quick"
        (seq / "photos").mkdir(parents=True, exist_ok=True)
        lines = (SENECA / "flight.csv").read_text(encoding="utf-8").splitlines()
        (seq / "flight.csv").write_text("\n".join(lines[:31]) + "\n", encoding="utf-8")
        (seq / "camera.json").write_text((SENECA / "camera.json").read_text(encoding="utf-8"), encoding="utf-8")
        for ln in lines[1:31]:
            name = ln.split(",")[0]
            target = seq / "photos" / name
            if not target.exists():
                target.symlink_to(SENECA / "photos" / name)
    for loc in localizers:
        report_dir = workdir / f"replay-{loc}"
        _, wall, rss = _run_rss(["navsvc.cli", "replay", str(seq), "--map", str(SENECA / "ortho_0p30m.tif"),
                                 "--localizer", loc, "--report", str(report_dir)])
        rep = json.loads((report_dir / "report.json").read_text(encoding="utf-8"))
        row = {"frames": rep["frames"], "fixes": rep["fixes"], "fps": round(rep["fps"], 2),
               "wall_s": round(wall, 1), "peak_rss_mb": round(rss, 1),
               "median_error_m": rep.get("error_m", {}).get("median")}
        lat = rep.get("latency_ms")
        if isinstance(lat, dict):
            row["latency_p50_ms"], row["latency_p95_ms"] = lat.get("p50"), lat.get("p95")
        res[loc] = row
    return res


def guard_paths(caps: CpuCaps) -> list[str]:
    """``auto`` (what the daemon runs) first, then the other paths ``auto`` could pick on ``caps`` and, where bf16 is
    fast, the bf16 paths chosen explicitly."""
    from model.path_select import candidate_paths

    extra = ["bf16_cl", "compile"] if caps.fast_bf16 else []
    return ["auto"] + [p for p in candidate_paths(caps) if p not in ("fp32", "bf16")] + extra


def bench_guard(workdir: Path, quick: bool, positions: int | None = None) -> dict[str, Any]:
    n = str(positions or (8 if quick else 40))
    sets = {
        "seneca_photos": ["--photos", str(SENECA / "photos"), "--gps", str(SENECA / "flight.csv")],
        "seneca_rendered_hard": ["--profile", "hard"],
    }
    res: dict[str, Any] = {}
    for name, extra in sets.items():
        root = workdir / f"ul14-{name}"
        _run([sys.executable, "-m", "navsvc.cli", "dataset", "ul14", "--map", str(SENECA / "ortho_0p30m.tif"),
              "--out", str(root), "--positions", n, "--seed", "3", "--overwrite"] + extra)
        code = ("import json, sys, torch\n"
                "torch.set_num_threads(2)\n"
                "from navsvc.evaluation.guard import check_fast_paths\n"
                f"rs = check_fast_paths({str(root)!r}, {guard_paths(cpu_caps())!r})\n"
                "print(json.dumps([r.as_dict() for r in rs]))\n")
        out = _run([sys.executable, "-c", code])
        for i, row in enumerate(json.loads(out.strip().splitlines()[-1])):
            row["default"] = i == 0
            res[f"{name}/{row['fast_path']}"] = row
    return res


def machine() -> dict[str, Any]:
    model_name = ""
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                model_name = ln.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gb = None
    try:
        for ln in Path("/proc/meminfo").read_text().splitlines():
            if ln.startswith("MemTotal:"):
                mem_gb = round(int(ln.split()[1]) / 2**20, 1)
    except OSError:
        pass
    return {"cpu": model_name, "cores": os.cpu_count(), "memory_gb": mem_gb, "python": platform.python_version(),
            "system": platform.platform(), "cpu_caps": cpu_caps().as_dict(), "loadavg": _loadavg()}


def _loadavg() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return ""


def cpu_caps() -> CpuCaps:
    from model.fastpath import this_cpu

    return this_cpu()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim.bench", description=__doc__.splitlines()[0])
    p.add_argument("--out", default="bench.json")
    p.add_argument("--page", "--readme", dest="page",
                   help="fill this page's BENCH-RESULTS block (make bench: docs/performance.md)")
    p.add_argument("--quick", action="store_true", help="short runs, to try the command (numbers not for quoting)")
    p.add_argument("--sections", default=",".join(SECTIONS), help=f"comma-separated, of {', '.join(SECTIONS)}")
    p.add_argument("--localizers", default="ncc,osfpi", help="daemon section: localizers to replay")
    p.add_argument("--merge", help="start from this bench.json and replace only the sections run now")
    p.add_argument("--guard-positions", type=int, help="guard section: positions per set (x 12 scales; default 40)")
    p.add_argument("--render", metavar="JSON", help="no measuring: fill --page from this earlier run's JSON")
    args = p.parse_args(argv)
    if args.render:
        if not args.page:
            p.error("--render needs --page")
        print(write_page(Path(args.page), json.loads(Path(args.render).read_text(encoding="utf-8"))))
        return 0
    sections = [s for s in args.sections.split(",") if s]
    t0 = time.perf_counter()
    now = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    res: dict[str, Any] = {"machine": machine(), "date": now, "quick": bool(args.quick)}
    old_wall = 0.0
    if args.merge:  # keep the other sections of an earlier run (same machine), with their measurement times
        old = json.loads(Path(args.merge).read_text(encoding="utf-8"))
        dates = old.get("section_dates") or {k: old["date"] for k in SECTIONS if k in old}
        old_wall = float(old.get("wall_s", 0.0))
        res = {**old, **res, "section_dates": {**dates, **{s: now for s in sections}}}
    with tempfile.TemporaryDirectory(prefix="navsvc-bench-") as tmp:
        work = Path(tmp)
        for name in sections:
            t = time.perf_counter()
            sys.stderr.write(f"bench: {name} ...\n")
            if name == "model":
                res["model"] = bench_model(args.quick)
            elif name == "shipped":
                res["shipped"] = bench_shipped(args.quick)
            elif name == "maps":
                res["maps"] = bench_maps(args.quick)
            elif name == "daemon":
                res["daemon"] = bench_daemon([x for x in args.localizers.split(",") if x], work, args.quick)
            elif name == "guard":
                res["guard"] = bench_guard(work, args.quick, args.guard_positions)
            else:
                p.error(f"unknown section {name!r}")
            sys.stderr.write(f"bench: {name} done in {time.perf_counter() - t:.0f} s\n")
    res["wall_s"] = old_wall + time.perf_counter() - t0
    res["loadavg_end"] = _loadavg()
    Path(args.out).write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
    print(write_page(Path(args.page), res) if args.page else page_block(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
