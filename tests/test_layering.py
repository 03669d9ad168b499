"""The packages' import arrows (DESIGN.md): maps and model never import navsvc, sim or MAVLink; navsvc never
imports sim. And the light start: ``navsvc --help``, ``navsvc run --print-config`` and an ``ncc`` daemon never import
torch, and ``navsvc --help`` (or a subcommand's) imports none of the heavy libraries (NumPy, OpenCV, rasterio, ...)."""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FORBIDDEN = {
    "maps": {"navsvc", "sim", "model", "pymavlink", "torch"},
    "model": {"navsvc", "sim", "pymavlink"},
    "navsvc": {"sim"},
    "sim": set(),
}


def imported_roots(path: Path) -> set[str]:
    roots = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            roots |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_import_direction(package):
    bad = {}
    for path in (REPO / package).rglob("*.py"):
        hit = imported_roots(path) & FORBIDDEN[package]
        if hit:
            bad[str(path.relative_to(REPO))] = sorted(hit)
    assert not bad, f"forbidden imports: {bad}"


def test_no_code_reads_the_shared_folder():
    for package in FORBIDDEN:
        for path in (REPO / package).rglob("*.py"):
            text = path.read_text(encoding="utf-8")
            assert "../shared" not in text and "/shared/data" not in text, path


# A light start: the CLI, the localizer registry and an ncc/sift daemon never import torch (nor model's networks);
# osfpi and xfeat are listed by name and load torch when one is created. Each check runs in a fresh interpreter.
LIGHT_DAEMON = r"""
import shutil, sys, tempfile, threading, time
from pathlib import Path

import navsvc.cli, navsvc.daemon, navsvc.localizers, navsvc.service
from navsvc.config import load_config
from navsvc.localizers import available_localizers, create_localizer
from sim.autopilot import AutopilotEmulator
from sim.sequence import FolderCsvSequence

navsvc.cli.build_parser()  # every navsvc.commands entry point registers its subcommand
lazy = {"osfpi"} | ({"xfeat"} if Path("navsvc/localizers/xfeat.py").is_file() else set())
assert {"ncc", "sift"} | lazy <= set(available_localizers()), available_localizers()
create_localizer("sift").close()
items = list(FolderCsvSequence(Path("data/seneca")))[:2]
with tempfile.TemporaryDirectory() as tmp, AutopilotEmulator("udpin:127.0.0.1:0") as emu:
    for it in items:
        shutil.copy(it.image_path, Path(tmp) / it.image_path.name)
    stop = threading.Event()

    def stream():  # a hovering vehicle over the first photo, GNSS available for the initialisation
        t0, first = time.monotonic(), items[0]
        while not stop.is_set():
            emu.send_state(1_000_000 + int((time.monotonic() - t0) * 1e6), first.yaw_deg, first.alt_agl_m,
                           first.alt_msl_m, (first.truth_lat_deg, first.truth_lon_deg))
            time.sleep(0.05)

    streamer = threading.Thread(target=stream, daemon=True)
    streamer.start()
    cfg = load_config("examples/sitl-arducopter.toml", overrides=[  # localizer ncc
        f"link.address='udpout:127.0.0.1:{emu.port}'", f"camera.source='folder:{tmp}'",
        "camera.max_frame_age_s=30.0", "logging.level='warning'"])
    stats = navsvc.service.run_service(cfg)
    stop.set()
    streamer.join(2)
assert cfg.localizer.name == "ncc" and stats.frames == 2 and stats.errors == 0, stats
assert emu.companion_heartbeats >= 1
heavy = sorted(m for m in sys.modules if m.split(".")[0] == "torch")
assert not heavy, heavy[:5]
print("light")
"""

CLI_RUN = r"""
import runpy, sys
sys.argv = ["navsvc"] + sys.argv[1:]
try:
    runpy.run_module("navsvc.cli", run_name="__main__")
except SystemExit as exc:
    assert exc.code in (0, None), exc.code
assert "torch" not in sys.modules, sorted(m for m in sys.modules if m.startswith("torch"))[:5]
"""


# ``navsvc --help`` and every subcommand's ``--help`` build their parsers from light modules: the heavy libraries
# (and the simulator, the daemon, the networks that use them) load only when a command runs. Asserted on
# sys.modules, not on time.
HEAVY = ("torch", "cv2", "rasterio", "matplotlib", "numpy", "pyproj", "pymavlink")
HELP_LIGHT = r"""
import sys
from navsvc.cli import main
try:
    main(sys.argv[1:] + ["--help"])
except SystemExit as exc:
    assert exc.code in (0, None), exc.code
loaded = sorted({m.split(".")[0] for m in sys.modules} & set(%r))
assert not loaded, loaded
print("light")
""" % (HEAVY,)


def _python(code: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *args], cwd=REPO, capture_output=True, text=True, timeout=110)


@pytest.mark.timeout(120)
def test_an_ncc_daemon_starts_without_torch():
    res = _python(LIGHT_DAEMON)
    assert res.returncode == 0 and "light" in res.stdout, res.stdout + res.stderr


@pytest.mark.timeout(120)
@pytest.mark.parametrize("args", [["--help"], ["run", "--help"], ["run", "--print-config"],
                                  ["run", "--config", "examples/sitl-arducopter.toml", "--print-config"]])
def test_the_cli_starts_without_torch(args):
    res = _python(CLI_RUN, *args)
    assert res.returncode == 0, res.stdout + res.stderr
    assert ("usage: navsvc" in res.stdout) if "--help" in args else ("[localizer]" in res.stdout), res.stdout


@pytest.mark.timeout(120)
def test_the_console_script_imports_no_torch_for_help():
    script = shutil.which("navsvc", path=str(Path(sys.executable).parent)) or shutil.which("navsvc")
    if script is None:
        pytest.skip("the navsvc console script is not installed (pip install -e .)")
    env = {**os.environ, "PYTHONPROFILEIMPORTTIME": "1"}  # every import is listed on stderr
    res = subprocess.run([script, "--help"], cwd=REPO, capture_output=True, text=True, timeout=110, env=env)
    assert res.returncode == 0 and "replay" in res.stdout, res.stdout + res.stderr
    imported = {line.rsplit("|", 1)[-1].strip() for line in res.stderr.splitlines() if line.startswith("import time")}
    assert "navsvc.cli" in imported and "torch" not in imported


@pytest.mark.timeout(120)
@pytest.mark.parametrize("args", [[], ["replay"], ["eval"], ["dataset", "ul14"], ["map", "build"], ["model", "export"],
                                  ["train"]], ids=lambda a: " ".join(a) or "navsvc")
def test_help_imports_no_heavy_library(args):
    res = _python(HELP_LIGHT, *args)
    assert res.returncode == 0 and "light" in res.stdout and "usage: navsvc" in res.stdout, res.stdout + res.stderr
