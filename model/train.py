"""Training: the authors' recipe on rendered pairs, with checkpoints, resume, a metrics CSV and a learning curve.

Recipe (defaults): AdamW, lr 3e-4 for the backbone and 1.5x for neck and heads, weight decay 5e-4, linear warm-up
then cosine decay to 5e-6, batch 16, inputs 96/384, bf16 autocast on CPUs that have AMX/AVX-512-bf16, AMP on
CUDA. A run folder holds ``config.json``, ``metrics.csv`` (one row per log interval), ``val.csv`` (RDS and MA@K on
a fixed held-out pair set: the learning curve) and ``last.pt`` (full state, written every ``checkpoint_minutes``
and on SIGTERM). ``resume=True`` continues from ``last.pt``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import math
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from model.data.pairs import PairSampler, pairs_to_tensors
from model.data.raster import load_ground_raster
from model.errors import ConfigError
from model.fastpath import bf16_supported
from model.losses import fpi_loss
from model.metrics import ma_at_k, rds
from model.postprocess import postprocess
from model.registry import create_model

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainConfig:
    arch: str = "osfpi"
    maps: tuple[str, ...] = ()
    val_map: str | None = None
    out_dir: str = "runs/train"
    m_per_px: float = 0.5
    uav_px: int = 96
    sat_px: int = 384
    batch_size: int = 16
    lr: float = 3e-4
    head_lr_mult: float = 1.5
    weight_decay: float = 5e-4
    min_lr: float = 5e-6
    warmup_steps: int = 100
    steps: int = 10_000
    minutes: float | None = None  # stop (and schedule the cosine) by wall time instead of steps
    mild_fraction: float = 0.0  # curriculum: the first fraction of steps uses the "mild" profile
    profile: str = "hard"
    val_profile: str | None = None  # shift profile of the held-out pairs (default: ``profile``)
    init_weights: str | None = None  # start from these exported weights (fine-tuning) instead of the init
    seed: int = 0
    val_pairs: int = 64
    val_every: int = 200
    log_every: int = 20
    checkpoint_minutes: float = 10.0
    threads: int | None = None
    model_kwargs: dict = field(default_factory=dict)

    @classmethod
    def from_json(cls, path: str | Path) -> "TrainConfig":
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"{path}: unknown training option(s) {', '.join(unknown)}")
        if "maps" in data:
            data["maps"] = tuple(data["maps"])
        return cls(**data)


def _expand_maps(paths: tuple[str, ...]) -> list[Path]:
    out: list[Path] = []
    for p in map(Path, paths):
        out.extend(sorted(p.glob("*.tif")) if p.is_dir() else [p])
    if not out:
        raise ConfigError("no training maps given (maps = files or folders of .tif)")
    return out


class Trainer:
    def __init__(self, cfg: TrainConfig, device: str | None = None):
        self.cfg = cfg
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)
        self.out = Path(cfg.out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        rasters = [load_ground_raster(p, cfg.m_per_px) for p in _expand_maps(cfg.maps)]
        log.info("training maps: %s", ", ".join(f"{r.name} {r.shape}" for r in rasters))
        sizes = dict(uav_px=cfg.uav_px, sat_px=cfg.sat_px)
        self.samplers = {name: PairSampler(rasters, profile=name, **sizes) for name in {cfg.profile, "mild"}}
        kwargs = dict(cfg.model_kwargs)
        if (cfg.uav_px, cfg.sat_px) != (96, 384):
            kwargs.update(uav_size=cfg.uav_px, sat_size=cfg.sat_px)
        self.model = create_model(cfg.arch, **kwargs).to(self.device)
        if cfg.init_weights:
            self._load_init(cfg.init_weights)
        self.val = None
        if cfg.val_map:
            vr = load_ground_raster(cfg.val_map, cfg.m_per_px)
            vs = PairSampler([vr], profile=cfg.val_profile or cfg.profile, **sizes)
            vrng = np.random.default_rng(12345)
            self.val = [vs.sample(vrng) for _ in range(cfg.val_pairs)]
        backbone = list(self.model.backbone.parameters())
        ids = {id(p) for p in backbone}
        rest = [p for p in self.model.parameters() if id(p) not in ids]
        self.opt = torch.optim.AdamW([{"params": backbone, "lr": cfg.lr},
                                      {"params": rest, "lr": cfg.lr * cfg.head_lr_mult}],
                                     lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.base_lrs = [cfg.lr, cfg.lr * cfg.head_lr_mult]
        self.step = 0
        self.samples = 0
        self.elapsed_s = 0.0
        self.use_bf16 = self.device.type == "cpu" and bf16_supported()
        self.use_amp = self.device.type == "cuda"
        self.scaler = torch.amp.GradScaler("cuda") if self.use_amp else None
        self._stop = False

    def _load_init(self, path: str) -> None:
        from model.checkpoint import read_state_dict

        sd = read_state_dict(path)
        try:
            self.model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in sd.items()})
        except RuntimeError as exc:
            raise ConfigError(f"init_weights {path} do not fit arch {self.cfg.arch!r}: {exc}") from None
        log.info("initialised from %s (%d tensors)", path, len(sd))

    # -- schedule --------------------------------------------------------------------------------------------------
    def progress(self) -> float:
        c = self.cfg
        if c.minutes:
            return min(1.0, self.elapsed_s / (c.minutes * 60))
        return min(1.0, self.step / max(1, c.steps))

    def lr_factor(self) -> float:
        c = self.cfg
        if self.step < c.warmup_steps:
            return (self.step + 1) / c.warmup_steps
        p = self.progress()
        return (c.min_lr / c.lr) + (1 - c.min_lr / c.lr) * 0.5 * (1 + math.cos(math.pi * p))

    def done(self) -> bool:
        return self._stop or self.progress() >= 1.0

    # -- state -----------------------------------------------------------------------------------------------------
    def state(self) -> dict:
        return {"model": self.model.state_dict(), "opt": self.opt.state_dict(), "step": self.step,
                "samples": self.samples, "elapsed_s": self.elapsed_s, "rng": self.rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(), "config": dataclasses.asdict(self.cfg)}

    def save(self, name: str = "last.pt") -> Path:
        path = self.out / name
        tmp = path.with_suffix(".tmp")
        torch.save(self.state(), tmp)
        os.replace(tmp, path)
        return path

    def load(self, path: Path) -> None:
        st = torch.load(path, map_location=self.device, weights_only=True)  # tensors and plain values only
        self.model.load_state_dict(st["model"])
        self.opt.load_state_dict(st["opt"])
        self.step, self.samples, self.elapsed_s = st["step"], st["samples"], st["elapsed_s"]
        self.rng.bit_generator.state = st["rng"]
        torch.set_rng_state(st["torch_rng"])
        log.info("resumed from %s at step %d (%d samples)", path, self.step, self.samples)

    # -- one step --------------------------------------------------------------------------------------------------
    def train_step(self) -> dict:
        c = self.cfg
        prof = "mild" if self.progress() < c.mild_fraction else c.profile
        uav, sat, gt = self.samplers[prof].batch(c.batch_size, self.rng)
        uav, sat, gt = uav.to(self.device), sat.to(self.device), gt.to(self.device)
        f = self.lr_factor()
        for g, base in zip(self.opt.param_groups, self.base_lrs):
            g["lr"] = base * f
        self.model.train()
        with torch.autocast(self.device.type, dtype=torch.bfloat16 if self.use_bf16 else torch.float16,
                            enabled=self.use_bf16 or self.use_amp):
            out = self.model(uav, sat)
        terms = fpi_loss(type(out)(out.cls.float(), None if out.offset is None else out.offset.float()), gt)
        self.opt.zero_grad(set_to_none=True)
        if self.scaler is not None:
            self.scaler.scale(terms.total).backward()
            self.scaler.step(self.opt)
            self.scaler.update()
        else:
            terms.total.backward()
            self.opt.step()
        self.step += 1
        self.samples += c.batch_size
        return {"loss": float(terms.total.detach()), "cls": float(terms.cls.detach()),
                "offset": float(terms.offset.detach()),
                "lr": self.opt.param_groups[0]["lr"], "profile": prof}

    @torch.no_grad()
    def validate(self, batch: int = 16) -> dict:
        """RDS and MA@K on the fixed held-out pairs (with the offset refinement)."""
        if not self.val:
            return {}
        self.model.eval()
        preds, gts, dists = [], [], []
        for i in range(0, len(self.val), batch):
            chunk = self.val[i:i + batch]
            uav, sat, gt = pairs_to_tensors(chunk)
            with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.use_bf16):
                out = self.model(uav.to(self.device), sat.to(self.device))
            pred = postprocess(out.cls.float(), None if out.offset is None else out.offset.float()).rc.cpu().numpy()
            n = sat.shape[-1]
            g = gt.numpy() * (n - 1)
            preds.append(pred)
            gts.append(g)
            m_per_px = np.array([p.sat_side_m / n for p in chunk])
            dists.append(np.hypot(*(pred - g).T) * m_per_px)
        p, g, d = np.concatenate(preds), np.concatenate(gts), np.concatenate(dists)
        n = self.val[0].sat.shape[0]
        res = {"rds": float(100 * rds(p, g, (n, n)).mean()), "median_m": float(np.median(d))}
        res.update({f"ma{int(k)}": float(v) for k, v in ma_at_k(d).items()})
        return res

    # -- loop ------------------------------------------------------------------------------------------------------
    def run(self, resume: bool = False) -> Path:
        c = self.cfg
        (self.out / "config.json").write_text(json.dumps(dataclasses.asdict(c), indent=2) + "\n")
        if resume and (self.out / "last.pt").is_file():
            self.load(self.out / "last.pt")
        prev = signal.signal(signal.SIGTERM, self._on_sigterm) if _main_thread() else None
        mfile = open(self.out / "metrics.csv", "a", newline="")
        vfile = open(self.out / "val.csv", "a", newline="")
        mw, vw = csv.writer(mfile), csv.writer(vfile)
        if mfile.tell() == 0:
            mw.writerow(["step", "samples", "elapsed_s", "loss", "cls", "offset", "lr", "samples_per_s", "profile"])
        if vfile.tell() == 0:
            vw.writerow(["step", "samples", "elapsed_s", "rds", "median_m", "ma3", "ma5", "ma10", "ma20", "ma30",
                         "ma40", "ma50"])
        if self.step == 0 and self.val:
            self._log_val(vw, vfile)
        last_ckpt = time.monotonic()
        window_t, window_n = time.monotonic(), 0
        try:
            while not self.done():
                t0 = time.monotonic()
                row = self.train_step()
                self.elapsed_s += time.monotonic() - t0
                window_n += c.batch_size
                if self.step % c.log_every == 0:
                    sps = window_n / max(1e-9, time.monotonic() - window_t)
                    window_t, window_n = time.monotonic(), 0
                    mw.writerow([self.step, self.samples, round(self.elapsed_s, 1), round(row["loss"], 5),
                                 round(row["cls"], 5), round(row["offset"], 5), f"{row['lr']:.3g}", round(sps, 2),
                                 row["profile"]])
                    mfile.flush()
                    eta = (1 - self.progress()) * self.elapsed_s / max(self.progress(), 1e-9)
                    sys.stderr.write(f"\rstep {self.step} loss {row['loss']:.4f} {sps:.1f} samples/s "
                                     f"{100 * self.progress():.0f}% ETA {eta / 60:.0f} min   ")
                    sys.stderr.flush()
                if self.val and self.step % c.val_every == 0:
                    self._log_val(vw, vfile)
                if time.monotonic() - last_ckpt > c.checkpoint_minutes * 60:
                    self.save()
                    last_ckpt = time.monotonic()
            if self.val and self.step % c.val_every != 0:
                self._log_val(vw, vfile)
        finally:
            path = self.save()
            mfile.close()
            vfile.close()
            if prev is not None:
                signal.signal(signal.SIGTERM, prev)
            sys.stderr.write("\n")
        return path

    def _log_val(self, vw, vfile) -> None:
        v = self.validate()
        vw.writerow([self.step, self.samples, round(self.elapsed_s, 1)] +
                    [round(v[k], 4) for k in ("rds", "median_m", "ma3", "ma5", "ma10", "ma20", "ma30", "ma40",
                                              "ma50")])
        vfile.flush()
        log.info("step %d: val RDS %.1f, median %.1f m", self.step, v["rds"], v["median_m"])

    def _on_sigterm(self, *_args) -> None:
        log.warning("SIGTERM: checkpointing and stopping")
        self._stop = True


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def export_weights(checkpoint: str | Path, out: str | Path) -> Path:
    """Write the model weights of a training checkpoint as fp16 (``torch.load(weights_only=True)`` loadable),
    with the architecture name and training summary beside them."""
    st = torch.load(checkpoint, map_location="cpu", weights_only=True)
    weights = {k: (v.half() if v.is_floating_point() else v) for k, v in st["model"].items()}
    payload = {"arch": st["config"]["arch"], "model_kwargs": st["config"].get("model_kwargs", {}),
               "state_dict": weights, "step": st["step"], "samples": st["samples"], "elapsed_s": st["elapsed_s"]}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(payload, out)
    return out
