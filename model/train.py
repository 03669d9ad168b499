"""Training: the authors' recipe on rendered pairs, with checkpoints, resume, a metrics CSV and a learning curve.

Recipe (defaults): AdamW, lr 3e-4 for the backbone and 1.5x for neck and heads, weight decay 5e-4, linear warm-up
then cosine decay to 5e-6, batch 16, inputs 96/384, bf16 autocast on CPUs that have AMX/AVX-512-bf16, AMP on
CUDA. A run folder holds ``config.json``, ``metrics.csv`` (one row per log interval), ``val.csv`` (RDS and MA@K on
a fixed held-out pair set: the learning curve) and ``last.pt`` (full state, written every ``checkpoint_minutes``
and on SIGTERM). ``resume=True`` continues from ``last.pt``; ``resume="auto"`` from the newer of ``last.pt`` and the committed
campaign snapshot (:mod:`model.campaign`). ``precision`` ``auto`` picks bf16 autocast where the CPU has fast bf16
(AMX / AVX-512-bf16) and float32 elsewhere (on an AVX2-only CPU bf16 runs slower than float32); every stretch's
machine, precision and throughput go to ``stretches.csv``. ``teacher_weight > 0`` adds the distillation of XFeat's
dense descriptors into the backbone (:mod:`model.distill`).
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import signal
import time
from pathlib import Path

import numpy as np
import torch

from model import campaign
from model.data.pairs import PairSampler, pairs_to_tensors
from model.data.raster import load_ground_raster
from model.errors import ConfigError
from model.train_config import TrainConfig, expand_maps
from model.fastpath import bf16_supported
from model.losses import fpi_loss
from model.metrics import ma_at_k, rds
from model.postprocess import postprocess
from model.registry import create_model

log = logging.getLogger(__name__)


class Trainer:
    def __init__(self, cfg: TrainConfig, device: str | None = None):
        cfg.validate()
        self.cfg = cfg
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)
        self.out = campaign.resolve_out_dir(cfg.out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        rasters = [load_ground_raster(p, cfg.m_per_px) for p in expand_maps(cfg.maps)]
        log.info("training maps: %s", ", ".join(f"{r.name} {r.shape}" for r in rasters))
        sizes = dict(uav_px=cfg.uav_px, sat_px=cfg.sat_px, matched_scale=cfg.matched_scale)
        profiles = {cfg.profile, "mild"} if cfg.mild_fraction > 0 else {cfg.profile}
        self.samplers = {name: PairSampler(rasters, profile=name, **sizes) for name in profiles}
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
        self.teacher = self.aux = None
        if cfg.teacher_weight > 0:
            self._build_teacher()
        backbone = list(self.model.backbone.parameters())
        ids = {id(p) for p in backbone}
        rest = [p for p in self.model.parameters() if id(p) not in ids]
        if self.aux is not None:
            rest += list(self.aux.parameters())
        self.opt = torch.optim.AdamW([{"params": backbone, "lr": cfg.lr},
                                      {"params": rest, "lr": cfg.lr * cfg.head_lr_mult}],
                                     lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.base_lrs = [cfg.lr, cfg.lr * cfg.head_lr_mult]
        self.step = 0
        self.samples = 0
        self.elapsed_s = 0.0
        self.rewarm_from: int | None = None
        self.resumed_from = "scratch"
        cuda = self.device.type == "cuda"
        if cuda:  # bf16 autocast where the GPU has it (no loss scaling needed), else fp16 with a GradScaler
            self.use_bf16 = cfg.precision != "fp32" and torch.cuda.is_bf16_supported()
            self.use_amp = cfg.precision != "fp32"
        else:
            self.use_bf16 = cfg.precision == "bf16" or (cfg.precision == "auto" and bf16_supported())
            self.use_amp = False
        self.precision = ("amp-bf16" if self.use_bf16 else "amp-fp16" if self.use_amp else "fp32") if cuda else \
            ("bf16" if self.use_bf16 else "fp32")
        self.scaler = torch.amp.GradScaler("cuda") if self.use_amp and not self.use_bf16 else None
        self._stop = False
        self._last_val: dict | None = None
        self._stretch_start_s = 0.0

    def _build_teacher(self) -> None:
        from model.distill import DistillHead
        from model.teacher import XFeatTeacher

        dims = list(self.model.backbone.embed_dims)
        stages = list(self.cfg.teacher_stages)
        self.teacher = XFeatTeacher().to(self.device)
        self.aux = DistillHead([dims[s] for s in stages], [4 * 2 ** s for s in stages]).to(self.device)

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
        p = self.elapsed_s / (c.minutes * 60) if c.minutes else self.step / max(1, c.steps)
        if c.max_steps:
            p = max(p, self.step / c.max_steps)
        return min(1.0, p)

    def lr_factor(self) -> float:
        c = self.cfg
        if self.step < c.warmup_steps:
            return (self.step + 1) / c.warmup_steps
        p = self.progress()
        f = (c.min_lr / c.lr) + (1 - c.min_lr / c.lr) * 0.5 * (1 + math.cos(math.pi * p))
        if self.rewarm_from is not None and self.step < self.rewarm_from + c.rewarm_steps:
            f *= (self.step - self.rewarm_from + 1) / max(1, c.rewarm_steps)
        return f

    def done(self) -> bool:
        if self.cfg.stop_minutes and self.elapsed_s - self._stretch_start_s >= self.cfg.stop_minutes * 60:
            return True
        return self._stop or self.progress() >= 1.0

    # -- state -----------------------------------------------------------------------------------------------------
    def state(self) -> dict:
        return {"model": self.model.state_dict(), "opt": self.opt.state_dict(), "step": self.step,
                "samples": self.samples, "elapsed_s": self.elapsed_s, "rng": self.rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(), "config": campaign.config_dict(self.cfg),
                "aux": {} if self.aux is None else self.aux.state_dict()}

    def save(self, name: str = "last.pt") -> Path:
        path = self.out / name
        tmp = path.with_suffix(".tmp")
        torch.save(self.state(), tmp)
        os.replace(tmp, path)
        self._record_stretch()
        return path

    def write_snapshot(self) -> Path | None:
        """Write the compact campaign snapshot (fp16 weights, counters, config, curve) to ``cfg.snapshot``."""
        if not self.cfg.snapshot:
            return None
        return campaign.write_snapshot(self.cfg.snapshot, self.state(), run_dir=self.out)

    def load(self, path: Path) -> None:
        st = torch.load(path, map_location=self.device, weights_only=True)  # tensors and plain values only
        self.model.load_state_dict(st["model"])
        self._load_aux(st.get("aux") or {})
        self.opt.load_state_dict(st["opt"])
        self.step, self.samples, self.elapsed_s = st["step"], st["samples"], st["elapsed_s"]
        self.rng.bit_generator.state = st["rng"]
        torch.set_rng_state(st["torch_rng"])
        self.resumed_from = "run"
        log.info("resumed from %s at step %d (%d samples)", path, self.step, self.samples)

    def load_snapshot(self, path: str | Path) -> None:
        """Continue from a committed snapshot: weights and counters; the optimizer starts fresh and re-warms."""
        snap = campaign.read_snapshot(path)
        if snap["arch"] != self.cfg.arch:
            raise ConfigError(f"snapshot {path} is arch {snap['arch']!r}, the config says {self.cfg.arch!r}")
        try:
            self.model.load_state_dict({k: v.float() if v.is_floating_point() else v
                                        for k, v in snap["state_dict"].items()})
        except RuntimeError as exc:
            raise ConfigError(f"snapshot {path} does not fit the config's model: {exc}") from None
        self._load_aux(snap.get("aux") or {})
        self.step, self.samples, self.elapsed_s = snap["step"], snap["samples"], snap["elapsed_s"]
        self.rng = np.random.default_rng([self.cfg.seed, self.step])  # a fresh stream, not a replay of pairs
        self.rewarm_from = self.step
        self.resumed_from = "snapshot"
        log.info("resumed from snapshot %s at step %d (%d samples); optimizer re-warms over %d steps", path,
                 self.step, self.samples, self.cfg.rewarm_steps)

    def _load_aux(self, state: dict) -> None:
        if self.aux is not None and state:
            try:
                self.aux.load_state_dict({k: v.float() for k, v in state.items()})
            except RuntimeError:
                log.warning("teacher projections in the checkpoint do not fit; starting them fresh")

    def resume_auto(self) -> campaign.ResumePoint:
        """Continue from the newer of the run folder's ``last.pt`` and the committed snapshot (if any)."""
        snap = Path(self.cfg.snapshot) if self.cfg.snapshot else None
        point = campaign.choose_resume(self.out, snap)
        if point.kind == "run":
            self.load(point.path)
        elif point.kind == "snapshot":
            campaign.seed_run_dir(self.out, snap)
            self.load_snapshot(point.path)
        return point

    # -- one step --------------------------------------------------------------------------------------------------
    def train_step(self) -> dict:
        c = self.cfg
        prof = "mild" if self.progress() < c.mild_fraction else c.profile
        uav, sat, gt = self.next_batch(prof)
        uav, sat, gt = uav.to(self.device), sat.to(self.device), gt.to(self.device)
        f = self.lr_factor()
        for g, base in zip(self.opt.param_groups, self.base_lrs):
            g["lr"] = base * f
        self.model.train()
        with torch.autocast(self.device.type, dtype=torch.bfloat16 if self.use_bf16 else torch.float16,
                            enabled=self.use_bf16 or self.use_amp):
            if self.aux is not None:
                out, feats_uav, feats_sat = self.model.forward_with_features(uav, sat)
            else:
                out = self.model(uav, sat)
        terms = fpi_loss(type(out)(out.cls.float(), None if out.offset is None else out.offset.float()), gt)
        total, teach = terms.total, None
        if self.aux is not None:
            from model.distill import distill_loss

            teach = distill_loss(self.aux, self.teacher, c.teacher_stages, [(uav, feats_uav), (sat, feats_sat)])
            total = total + c.teacher_weight * teach
        self.opt.zero_grad(set_to_none=True)
        if self.scaler is not None:
            self.scaler.scale(total).backward()
            self.scaler.step(self.opt)
            self.scaler.update()
        else:
            total.backward()
            self.opt.step()
        self.step += 1
        self.samples += c.batch_size
        return {"loss": float(terms.total.detach()), "cls": float(terms.cls.detach()),
                "offset": float(terms.offset.detach()),
                "teacher": float("nan") if teach is None else float(teach.detach()),
                "lr": self.opt.param_groups[0]["lr"], "profile": prof}

    def next_batch(self, profile: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The next training batch (CPU tensors: uav ``(B, 3, u, u)``, sat ``(B, 3, s, s)`` in [0, 1], gt_rc
        ``(B, 2)``) rendered with shift profile ``profile``; a subclass may feed it from worker processes."""
        return self.samplers[profile].batch(self.cfg.batch_size, self.rng)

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
    def run(self, resume: bool | str = False) -> Path:
        """Train until the schedule ends, ``stop_minutes`` pass or SIGTERM; checkpoint (and snapshot) at the end.

        ``resume``: ``False`` (start fresh), ``True`` / ``"last"`` (continue from ``last.pt`` if present) or
        ``"auto"`` (the newer of ``last.pt`` and the committed snapshot)."""
        c = self.cfg
        if resume == "auto":
            self.resume_auto()
        elif resume and (self.out / "last.pt").is_file():
            self.load(self.out / "last.pt")
        (self.out / "config.json").write_text(json.dumps(campaign.config_dict(c), indent=2) + "\n")
        self._begin_stretch()
        prev = signal.signal(signal.SIGTERM, self._on_sigterm) if _main_thread() else None
        mfile = open(self.out / "metrics.csv", "a", newline="")
        vfile = open(self.out / "val.csv", "a", newline="")
        mw, vw = csv.writer(mfile), csv.writer(vfile)
        if mfile.tell() == 0:
            mw.writerow(["step", "samples", "elapsed_s", "loss", "cls", "offset", "lr", "samples_per_s", "profile",
                         "teacher"])
        if vfile.tell() == 0:
            vw.writerow(["step", "samples", "elapsed_s", "rds", "median_m", "ma3", "ma5", "ma10", "ma20", "ma30",
                         "ma40", "ma50"])
        if self.val and not self._has_val_row(self.step):  # a new curve (or a new campaign) starts with a point
            self._log_val(vw, vfile)
        from maps.progress import Progress  # here, not at import: the GPU path imports no maps module (lazy maps)

        last_ckpt = time.monotonic()
        window_t, window_n = time.monotonic(), 0
        bar = Progress(f"train {c.arch}", None if c.minutes else min(c.steps, c.max_steps or c.steps), "steps",
                       start=self.step, start_fraction=self.progress())
        detail = ""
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
                                 row["profile"], round(row["teacher"], 5)])
                    mfile.flush()
                    detail = self._progress_detail(row, sps)
                bar.update(self.step, detail, fraction=self.progress())
                if self.val and self.step % c.val_every == 0:
                    self._log_val(vw, vfile)
                if time.monotonic() - last_ckpt > c.checkpoint_minutes * 60:
                    self.save()
                    last_ckpt = time.monotonic()
            if self.val and self.step % c.val_every != 0:
                self._log_val(vw, vfile)
            bar.finish(detail, fraction=self.progress())
        finally:
            mfile.close()
            vfile.close()
            path = self.save()
            self.write_snapshot()
            if prev is not None:
                signal.signal(signal.SIGTERM, prev)
            bar.close()
        return path

    def _has_val_row(self, step: int) -> bool:
        rows = campaign.read_stretches(self.out / "val.csv")  # any CSV with a header
        return any(r.get("step") == str(step) for r in rows)

    def _progress_detail(self, row: dict, sps: float) -> str:
        """Loss, samples/s and the last validation of the progress line (:class:`maps.progress.Progress`)."""
        val = f", val RDS {self._last_val['rds']:.1f}" if self._last_val else ""
        return f"loss {row['loss']:.4f}, {sps:.1f} samples/s{val}"

    # -- stretches ---------------------------------------------------------------------------------------------------
    def _begin_stretch(self) -> None:
        path = self.out / "stretches.csv"
        self._stretches = campaign.read_stretches(path)
        self._stretch_start_s = self.elapsed_s
        threads = torch.get_num_threads()
        self._stretch = {"stretch": len(self._stretches) + 1, "started_utc": campaign.utc_now(),
                         "machine": campaign.machine_description(),
                         "cpu_capability": torch.backends.cpu.get_cpu_capability(), "precision": self.precision,
                         "threads": threads, "device": self.device.type, "start_step": self.step,
                         "start_samples": self.samples, "resumed_from": self.resumed_from}
        log.info("stretch %d on %s: %s, %d threads, from step %d (%d samples)", self._stretch["stretch"],
                 self._stretch["machine"], self.precision, threads, self.step, self.samples)

    def _record_stretch(self) -> None:
        if not hasattr(self, "_stretch"):
            return
        train_s = self.elapsed_s - self._stretch_start_s
        done = self.samples - self._stretch["start_samples"]
        self._stretch.update(ended_utc=campaign.utc_now(), end_step=self.step, end_samples=self.samples,
                             train_s=round(train_s, 1), samples_per_s=round(done / train_s, 3) if train_s > 0 else 0)
        campaign.write_stretches(self.out / "stretches.csv", [*self._stretches, self._stretch])

    def _log_val(self, vw, vfile) -> None:
        v = self.validate()
        vw.writerow([self.step, self.samples, round(self.elapsed_s, 1)] +
                    [round(v[k], 4) for k in ("rds", "median_m", "ma3", "ma5", "ma10", "ma20", "ma30", "ma40",
                                              "ma50")])
        vfile.flush()
        self._last_val = v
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
