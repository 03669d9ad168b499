"""A training campaign over many stretches: where a run lives, what it resumes from, and what gets committed.

Work happens in stretches (a session of a few hours on a 2-core CPU; the next one may be on another machine). A
campaign run has two homes:

- the **run directory**, outside the work tree at a fixed path (``$NAVSVC_RUN_ROOT``, default
  ``~/.cache/navsvc/runs``, then the config's ``out_dir`` name), holding ``last.pt`` (full state: weights, optimizer,
  counters, RNG), written every few minutes and on SIGTERM; a later stretch on the same machine finds it;
- the **committed snapshot** (the config's ``snapshot`` folder, inside the repo): ``snapshot.pt`` (fp16 weights +
  step/sample counters + the config, no optimizer state; also a valid weights file for
  :func:`model.checkpoint.load_network`), ``val.csv`` (the learning curve), ``stretches.csv`` (one row per stretch:
  the machine, precision and throughput) and ``config.json``. It is what a new machine resumes from.

``--resume auto`` picks whichever of the two has seen more training pairs (the run directory on a tie, since it
also holds the optimizer state). Resuming from a snapshot re-warms the fresh optimizer over a short warm-up.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import os
import platform
import shutil
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Mapping

import torch

from model.errors import CheckpointError, ConfigError

log = logging.getLogger(__name__)

SNAPSHOT_FORMAT = "navsvc-campaign-snapshot/1"
SNAPSHOT_FILE = "snapshot.pt"
CURVE_FILES = ("val.csv", "stretches.csv")
STRETCH_FIELDS = ("stretch", "started_utc", "ended_utc", "machine", "cpu_capability", "precision", "threads",
                  "device", "start_step", "end_step", "start_samples", "end_samples", "train_s", "samples_per_s",
                  "resumed_from")


def run_root() -> Path:
    """Folder that holds campaign run directories: ``$NAVSVC_RUN_ROOT`` or ``~/.cache/navsvc/runs``."""
    env = os.environ.get("NAVSVC_RUN_ROOT")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "navsvc" / "runs"


def resolve_out_dir(out_dir: str) -> Path:
    """A run folder path: ``@name`` means ``run_root() / name`` (outside the work tree); ``~`` is expanded."""
    if out_dir.startswith("@"):
        name = out_dir[1:]
        if not name or "/" in name or name in (".", ".."):
            raise ConfigError(f"campaign run name must be a plain folder name, got out_dir={out_dir!r}")
        return run_root() / name
    return Path(out_dir).expanduser()


def machine_description() -> str:
    """The CPU model (or CUDA device) and logical CPU count, e.g. ``AMD EPYC, 2 CPUs``."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    desc = f"{model}, {os.cpu_count()} CPUs"
    if torch.cuda.is_available():
        desc += f", {torch.cuda.get_device_name(0)}"
    return desc


# -- snapshot ------------------------------------------------------------------------------------------------------
def _half(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: (v.detach().cpu().half() if v.is_floating_point() else v.detach().cpu()) for k, v in state.items()}


def write_snapshot(folder: str | Path, state: Mapping[str, Any], run_dir: str | Path | None = None) -> Path:
    """Write the compact snapshot of a trainer ``state`` (as :meth:`model.train.Trainer.state` returns) into
    ``folder``, with the learning-curve files copied from ``run_dir``. Returns the snapshot file."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    cfg = dict(state["config"])
    payload = {"format": SNAPSHOT_FORMAT, "arch": cfg["arch"], "model_kwargs": cfg.get("model_kwargs") or {},
               "state_dict": _half(state["model"]), "aux": _half(state.get("aux") or {}),
               "step": int(state["step"]), "samples": int(state["samples"]),
               "elapsed_s": float(state["elapsed_s"]), "config": cfg}
    path = folder / SNAPSHOT_FILE
    tmp = path.with_suffix(".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    (folder / "config.json").write_text(json.dumps(cfg, indent=2) + "\n", encoding="utf-8")
    if run_dir is not None:
        for name in CURVE_FILES:
            src = Path(run_dir) / name
            if src.is_file() and src.resolve() != (folder / name).resolve():
                shutil.copyfile(src, folder / name)
    log.info("snapshot: %s (step %d, %d samples)", path, payload["step"], payload["samples"])
    return path


def read_snapshot(path: str | Path) -> dict[str, Any]:
    """Read a snapshot file (``torch.load(weights_only=True)``: tensors and plain values only)."""
    p = Path(path)
    if p.is_dir():
        p = p / SNAPSHOT_FILE
    if not p.is_file():
        raise CheckpointError(f"campaign snapshot not found: {p}")
    try:
        payload = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001  (zip / pickle errors of every kind)
        raise CheckpointError(f"{p}: cannot read the snapshot: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != SNAPSHOT_FORMAT:
        raise CheckpointError(f"{p}: not a campaign snapshot (format {payload.get('format') if isinstance(payload, dict) else type(payload).__name__!r})")
    return payload


def _samples_of(path: Path) -> int | None:
    try:
        st = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001
        log.warning("cannot read %s (%s); not resuming from it", path, exc)
        return None
    return int(st.get("samples", -1)) if isinstance(st, dict) else None


@dataclass(frozen=True)
class ResumePoint:
    """What ``--resume auto`` continues from: ``kind`` is ``run`` (``last.pt``), ``snapshot`` or ``none``."""

    kind: str
    path: Path | None
    samples: int


def choose_resume(run_dir: Path, snapshot_dir: Path | None) -> ResumePoint:
    """The newer (more samples seen) of the run directory's ``last.pt`` and the committed snapshot."""
    cands: list[ResumePoint] = []
    last = run_dir / "last.pt"
    if last.is_file():
        n = _samples_of(last)
        if n is not None:
            cands.append(ResumePoint("run", last, n))
    if snapshot_dir is not None and (snapshot_dir / SNAPSHOT_FILE).is_file():
        n = _samples_of(snapshot_dir / SNAPSHOT_FILE)
        if n is not None:
            cands.append(ResumePoint("snapshot", snapshot_dir / SNAPSHOT_FILE, n))
    if not cands:
        return ResumePoint("none", None, 0)
    best = max(cands, key=lambda c: (c.samples, c.kind == "run"))
    log.info("resume auto: %s (%s, %d samples) among %s", best.kind, best.path, best.samples,
             ", ".join(f"{c.kind}={c.samples}" for c in cands))
    return best


def seed_run_dir(run_dir: Path, snapshot_dir: Path) -> None:
    """Copy the snapshot's curve files into a run directory that lacks them (a new machine), so the learning
    curve continues across machines."""
    run_dir.mkdir(parents=True, exist_ok=True)
    for name in CURVE_FILES:
        src, dst = snapshot_dir / name, run_dir / name
        if src.is_file() and (not dst.is_file() or dst.stat().st_size == 0):
            shutil.copyfile(src, dst)


# -- stretches -----------------------------------------------------------------------------------------------------
def read_stretches(path: Path) -> list[dict[str, str]]:
    """Rows of a CSV file with a header (``stretches.csv``, ``val.csv``) as dicts; [] when absent."""
    if not path.is_file():
        return []
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def write_stretches(path: Path, rows: list[dict[str, Any]]) -> None:
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(STRETCH_FIELDS), extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(r)
    os.replace(tmp, path)


def utc_now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def config_dict(cfg: Any) -> dict[str, Any]:
    """A config dataclass as a JSON-ready dict."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))
