"""The training configuration: a frozen dataclass read from JSON and validated (fields of ``navsvc train``)."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from model.errors import ConfigError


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
    max_steps: int | None = None  # also stop at this step, whichever of it and the schedule ends first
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
    matched_scale: bool = False  # windows at the view's ground resolution (side = footprint * sat_px / uav_px)
    precision: str = "auto"  # CPU autocast: auto (bf16 where the CPU has fast bf16, else fp32), fp32, bf16
    teacher_weight: float = 0.0  # weight of the XFeat distillation loss (0: off)
    teacher_stages: tuple[int, ...] = (0, 1)  # backbone stages distilled (0: stride 4, 1: stride 8)
    snapshot: str | None = None  # committed campaign snapshot folder (what ``--resume auto`` falls back to)
    rewarm_steps: int = 50  # warm-up after resuming from a snapshot (fresh optimizer state)
    stop_minutes: float | None = None  # stop this process after this much training time (the schedule goes on)

    @classmethod
    def from_json(cls, path: str | Path) -> "TrainConfig":
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"{path}: unknown training option(s) {', '.join(unknown)}")
        for key in ("maps", "teacher_stages"):
            if key in data:
                data[key] = tuple(data[key])
        cfg = cls(**data)
        cfg.validate()
        return cfg

    def validate(self) -> None:
        if not (isinstance(self.steps, int) and self.steps >= 1):
            raise ConfigError(f"steps must be an integer >= 1, got {self.steps!r}")
        if self.minutes is not None and not self.minutes > 0:
            raise ConfigError(f"minutes must be > 0, got {self.minutes!r}")
        if self.max_steps is not None and not (isinstance(self.max_steps, int) and self.max_steps >= 1):
            raise ConfigError(f"max_steps must be an integer >= 1, got {self.max_steps!r}")
        if self.precision not in ("auto", "fp32", "bf16"):
            raise ConfigError(f"precision must be auto, fp32 or bf16, got {self.precision!r}")
        if not (isinstance(self.teacher_weight, (int, float)) and math.isfinite(self.teacher_weight)
                and self.teacher_weight >= 0):
            raise ConfigError(f"teacher_weight must be a number >= 0, got {self.teacher_weight!r}")
        if any(s not in (0, 1) for s in self.teacher_stages):
            raise ConfigError(f"teacher_stages must be among 0 and 1, got {list(self.teacher_stages)}")
        if self.stop_minutes is not None and not self.stop_minutes > 0:
            raise ConfigError(f"stop_minutes must be > 0, got {self.stop_minutes!r}")


def with_schedule(cfg: TrainConfig, steps: int | None, minutes: float | None) -> TrainConfig:
    """The command line's ``--steps`` / ``--minutes`` replace the config's schedule: ``--steps`` alone trains that
    many steps (a ``minutes`` of the config is dropped), ``--minutes`` alone that long, both: whichever ends first
    (the cosine runs over it). Neither: the config's own."""
    if steps is None and minutes is None:
        return cfg
    if minutes is None:
        return dataclasses.replace(cfg, steps=steps, minutes=None, max_steps=None)
    return dataclasses.replace(cfg, steps=steps if steps is not None else cfg.steps, minutes=minutes,
                               max_steps=steps)


def schedule_text(cfg: TrainConfig) -> str:
    """What ends the run, in words: ``4 steps``, ``80 min``, ``5 min or 40 steps, whichever ends first``."""
    cap = cfg.max_steps
    if cfg.minutes is None:
        if cap is not None and cap < cfg.steps:
            return f"{cap} steps (of a {cfg.steps}-step schedule)"
        return f"{cfg.steps} steps"
    text = f"{cfg.minutes:g} min of training time"
    return f"{text} or {cap} steps, whichever ends first" if cap is not None else text


def expand_maps(paths: tuple[str, ...]) -> list[Path]:
    out: list[Path] = []
    for p in map(Path, paths):
        out.extend(sorted([*p.glob("*.tif"), *p.glob("*.npz")]) if p.is_dir() else [p])
    if not out:
        raise ConfigError("no training maps given (maps = files or folders of .tif / .npz)")
    return out
