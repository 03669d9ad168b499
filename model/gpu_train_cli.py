"""``python -m model.gpu_train_cli``: one time-boxed training run on a lent CUDA machine, its results in ``--out``.

Reads an export folder of ``python -m model.data.npz_maps`` (``train/*.npz``, ``val/<one>.npz``), trains
:class:`model.gpu_train.GpuTrainer` for ``--minutes`` (or ``--steps``) with a hard stop ``--budget-s`` after start,
exports fp16 weights (split into ``NAME.partN`` files of at most ``--max-file-mib`` when larger, since the device
tool returns files of at most 16 MiB) and copies ``val.csv``, ``metrics.csv``, ``config.json`` beside a
``summary.json``. Imports neither rasterio, pyproj nor pymavlink. ``scripts/train_gpu.sh`` wraps it.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import hashlib
import json
import logging
import math
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Sequence

import torch

from model.data.raster import NPZ_SUFFIX, read_npz_raster
from model.errors import ConfigError, DataError, ModelError
from model.gpu_train import GpuTrainer
from model.train import TrainConfig, export_weights

log = logging.getLogger(__name__)

RUN_FILES = ("val.csv", "metrics.csv", "config.json", "stretches.csv")

def publish(src: Path, out_dir: Path, max_file_bytes: int) -> list[Path]:
    """Copy ``src`` into ``out_dir``, as ``NAME.part0``, ``NAME.part1``, ... of at most ``max_file_bytes`` each
    when it is larger (``cat NAME.part* > NAME`` joins them; at most 10 parts)."""
    size = src.stat().st_size
    if size <= max_file_bytes:
        return [Path(shutil.copy2(src, out_dir / src.name))]
    n_parts = -(-size // max_file_bytes)
    if n_parts > 10:
        raise ConfigError(f"{src.name} ({size} bytes) needs {n_parts} parts of {max_file_bytes} bytes, over 10")
    parts = []
    with open(src, "rb") as f:
        for i in range(n_parts):
            part = out_dir / f"{src.name}.part{i}"
            part.write_bytes(f.read(max_file_bytes))
            parts.append(part)
    return parts


def _npz_files(folder: Path) -> list[Path]:
    return sorted(folder.glob(f"*{NPZ_SUFFIX}"))


def _best_and_last_rds(val_csv: Path) -> tuple[float | None, float | None]:
    if not val_csv.is_file():
        return None, None
    with open(val_csv, newline="") as f:
        rds = [float(r["rds"]) for r in csv.DictReader(f)]
    return (max(rds), rds[-1]) if rds else (None, None)


def build_config(data_dir: Path, run_dir: Path, args: argparse.Namespace) -> TrainConfig:
    """The run's ``TrainConfig`` from an ``npz_maps`` export folder (``train/``, ``val/``) and the CLI options."""
    train, val = _npz_files(data_dir / "train"), _npz_files(data_dir / "val")
    if not train:
        raise DataError(f"no training rasters in {data_dir / 'train'}: run scripts/prepare_gpu_data.sh first")
    if len(val) > 1:
        raise DataError(f"{data_dir / 'val'} holds {len(val)} rasters, expected at most one")
    m_per_px = args.m_per_px or read_npz_raster(train[0]).m_per_px
    cfg = TrainConfig(arch=args.arch, maps=tuple(map(str, train)), val_map=str(val[0]) if val else None,
                      out_dir=str(run_dir), m_per_px=m_per_px, batch_size=args.batch,
                      lr=args.lr or 3e-4 * math.sqrt(args.batch / 16), warmup_steps=args.warmup_steps,
                      steps=args.steps or 10_000, minutes=None if args.steps else args.minutes, seed=args.seed,
                      val_pairs=args.val_pairs, val_every=args.val_every, log_every=args.log_every,
                      checkpoint_minutes=1e9)
    if args.config_json:
        try:
            extra = json.loads(args.config_json)
        except ValueError as exc:
            raise ConfigError(f"--config-json is not JSON ({exc}): {args.config_json!r}") from None
        unknown = sorted(set(extra) - {f.name for f in dataclasses.fields(TrainConfig)})
        if unknown:
            raise ConfigError(f"--config-json: unknown TrainConfig field(s) {unknown}")
        cfg = dataclasses.replace(cfg, **extra)
    return cfg


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m model.gpu_train_cli", description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, help="export folder of python -m model.data.npz_maps")
    ap.add_argument("--out", required=True, help="results: weights, csvs, config, summary.json")
    ap.add_argument("--run-dir", default="build/gpu_run", help="trainer run folder (holds the full checkpoint)")
    ap.add_argument("--arch", default="osfpi")
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, help="backbone lr (default 3e-4 * sqrt(batch / 16))")
    ap.add_argument("--minutes", type=float, default=7.0, help="training wall time (cosine over it)")
    ap.add_argument("--steps", type=int, help="train this many steps instead of --minutes")
    ap.add_argument("--budget-s", type=float, default=530.0, help="hard stop this long after start")
    ap.add_argument("--workers", type=int, help="pair-rendering processes (default: cores - 2)")
    ap.add_argument("--m-per-px", type=float, help="raster resolution (default: the export's)")
    ap.add_argument("--warmup-steps", type=int, default=100)
    ap.add_argument("--val-pairs", type=int, default=128)
    ap.add_argument("--val-every", type=int, default=400)
    ap.add_argument("--log-every", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-file-mib", type=float, default=15.0, help="split larger weight files into parts")
    ap.add_argument("--config-json", help='extra TrainConfig fields as JSON, e.g. \'{"uav_px": 48}\'')
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    t_start = time.monotonic()
    args = _parse(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    run_dir = Path(args.run_dir)
    try:
        if args.device.startswith("cuda") and not torch.cuda.is_available():
            raise ConfigError(f"device {args.device!r} asked but torch {torch.__version__} sees no CUDA device")
        cfg = build_config(Path(args.data), run_dir, args)
        for name in RUN_FILES + ("last.pt",):  # a fresh run: the trainer appends to existing csvs
            (run_dir / name).unlink(missing_ok=True)
        trainer = GpuTrainer(cfg, device=args.device, workers=args.workers, stop_at_s=t_start + args.budget_s)
        init_s = time.monotonic() - t_start
        last = trainer.run()
        weights = export_weights(last, run_dir / f"{cfg.arch}_gpu.pt")
        for stale in out.glob(f"{weights.name}*"):
            stale.unlink()
        files = publish(weights, out, int(args.max_file_mib * 2 ** 20))
    except (ModelError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        for name in RUN_FILES:
            if (run_dir / name).is_file():
                shutil.copy2(run_dir / name, out / name)
    best, final = _best_and_last_rds(out / "val.csv")
    dev = trainer.device
    summary = {"arch": cfg.arch, "params": sum(p.numel() for p in trainer.model.parameters()),
               "device": torch.cuda.get_device_name(dev) if dev.type == "cuda" else f"cpu ({os.cpu_count()} cores)",
               "steps": trainer.step, "samples": trainer.samples, "batch_size": cfg.batch_size,
               "workers": trainer.workers, "init_s": round(init_s, 1), "train_s": round(trainer.elapsed_s, 1),
               "samples_per_s": round(trainer.samples / max(trainer.elapsed_s, 1e-9), 1),
               "wall_s": round(time.monotonic() - t_start, 1), "final_val_rds": final, "best_val_rds": best,
               "m_per_px": cfg.m_per_px, "precision": trainer.precision,
               "gpu_peak_gib": round(torch.cuda.max_memory_allocated(dev) / 2 ** 30, 2) if dev.type == "cuda" else None,
               "weights": weights.name, "weights_files": [f.name for f in files],
               "weights_bytes": weights.stat().st_size,
               "weights_sha256": hashlib.sha256(weights.read_bytes()).hexdigest(), "torch": torch.__version__}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
