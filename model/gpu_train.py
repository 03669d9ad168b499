"""Training on a lent CUDA machine: :class:`model.train.Trainer` fed by a pool of pair-rendering worker processes.

One CPU thread renders about 80-150 pairs/s, far below what one H100 trains on, so :class:`GpuTrainer` draws its
batches from a ``torch.utils.data.DataLoader`` whose workers (forked, so the in-memory rasters are shared) each
run the trainer's :class:`model.data.pairs.PairSampler` with their own seeded ``numpy`` Generator and hand over
uint8 batches (4x less to copy than float); the main process pins them, moves them to the device and scales them
to [0, 1] there. The worker streams are not part of a checkpoint (a resumed run draws fresh pairs).

This path imports neither rasterio, pyproj nor pymavlink: the maps are ``.npz`` ground rasters written by
``python -m model.data.npz_maps``. The command line is :mod:`model.gpu_train_cli`, wrapped by
``scripts/train_gpu.sh`` (see ``docs/gpu-training.md``).
"""

from __future__ import annotations

import logging
import os
import sys
import time
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np
import torch
from torch.utils.data import DataLoader, IterableDataset, get_worker_info

from model.data.pairs import PairSampler
from model.errors import ConfigError, DataError
from model.train import Trainer, TrainConfig

log = logging.getLogger(__name__)

Batch = tuple[torch.Tensor, torch.Tensor, torch.Tensor]


class PairStream(IterableDataset):
    """Endless uint8 batches ``(uav (B,3,u,u), sat (B,3,s,s), gt_rc (B,2) float)`` from ``sampler``; worker ``i``
    draws with ``default_rng([seed, stream, i])``."""

    def __init__(self, sampler: PairSampler, batch_size: int, seed: int, stream: int = 0):
        super().__init__()
        self.sampler, self.batch_size, self.seed, self.stream = sampler, int(batch_size), int(seed), int(stream)

    def __iter__(self) -> Iterator[Batch]:
        info = get_worker_info()
        rng = np.random.default_rng([self.seed, self.stream, info.id if info is not None else 0])
        while True:
            pairs = [self.sampler.sample(rng) for _ in range(self.batch_size)]
            uav = torch.from_numpy(np.stack([p.uav for p in pairs])).permute(0, 3, 1, 2).contiguous()
            sat = torch.from_numpy(np.stack([p.sat for p in pairs])).permute(0, 3, 1, 2).contiguous()
            yield uav, sat, torch.from_numpy(np.stack([p.gt_rc for p in pairs]).astype(np.float32))


def default_workers() -> int:
    """Rendering workers: all cores but two (the training loop and the pin-memory thread), at least one."""
    return max(1, (os.cpu_count() or 1) - 2)


class GpuTrainer(Trainer):
    """``Trainer`` whose batches come from ``workers`` rendering processes (0: rendered in this process), each
    keeping ``prefetch_batches`` ready; should the pool fail (a worker dies, or no batch comes within
    ``batch_timeout_s``) the run goes on rendering in this process (slowly, logged, ``workers`` becomes 0). Training
    stops after the step during which ``time.monotonic()`` passes ``stop_at_s`` (a hard wall-clock guard
    on top of ``cfg.minutes``)."""

    def __init__(self, cfg: TrainConfig, device: str | None = None, workers: int | None = None,
                 prefetch_batches: int = 2, stop_at_s: float | None = None, batch_timeout_s: float = 60.0):
        super().__init__(cfg, device=device)
        self.workers = default_workers() if workers is None else int(workers)
        if self.workers < 0 or prefetch_batches < 1:
            raise ConfigError(f"workers must be >= 0 and prefetch_batches >= 1, got {workers!r}, "
                              f"{prefetch_batches!r}")
        self.prefetch_batches = int(prefetch_batches)
        self.stop_at_s = stop_at_s
        self.batch_timeout_s = float(batch_timeout_s)
        self._streams: dict[str, Iterator[Batch]] = {}
        if self.device.type == "cuda":
            torch.backends.cudnn.benchmark = True  # fixed input shapes

    def _open(self, profile: str) -> Iterator[Batch]:
        stream = PairStream(self.samplers[profile], self.cfg.batch_size, self.cfg.seed,
                            stream=sorted(self.samplers).index(profile))
        extra = {}
        if self.workers:
            # OpenCV's thread pool does not survive fork (a worker touching it deadlocks): run cv2 serially from
            # here on, in this process and so in the workers (the DataLoader gives them one torch thread each).
            cv2.setNumThreads(1)
            extra = dict(prefetch_factor=self.prefetch_batches, persistent_workers=True, timeout=self.batch_timeout_s,
                         multiprocessing_context="fork" if sys.platform.startswith("linux") else None)
        loader = DataLoader(stream, batch_size=None, num_workers=self.workers,
                            pin_memory=self.device.type == "cuda", **extra)
        log.info("pair stream %r: %d workers, batch %d", profile, self.workers, self.cfg.batch_size)
        return iter(loader)

    def next_batch(self, profile: str) -> Batch:
        """``Trainer.next_batch`` from the workers, as float tensors in [0, 1] already on the training device
        (``.to(device)`` in ``train_step`` is then a no-op); the other profile's workers are stopped (curriculum
        switch)."""
        if self.stop_at_s is not None and time.monotonic() >= self.stop_at_s:
            if not self._stop:
                log.warning("wall-clock guard reached at step %d: stopping after this step", self.step)
            self._stop = True
        for other in [p for p in self._streams if p != profile]:
            del self._streams[other]
        if profile not in self._streams:
            self._streams[profile] = self._open(profile)
        try:
            uav, sat, gt = next(self._streams[profile])
        except Exception as exc:  # a worker died or failed, or none delivered within batch_timeout_s
            if not self.workers:
                raise DataError(f"no {profile!r} batch rendered in this process: {exc}") from exc
            log.error("no %r batch from %d rendering workers (%s): rendering in this process from here on",
                      profile, self.workers, exc)
            self.workers = 0
            self._streams.clear()
            return self.next_batch(profile)
        nb = self.device.type == "cuda"
        return (uav.to(self.device, non_blocking=nb).float().div_(255.0),
                sat.to(self.device, non_blocking=nb).float().div_(255.0), gt.to(self.device, non_blocking=nb))

    def close(self) -> None:
        """Stop the rendering workers."""
        self._streams.clear()

    def run(self, resume: bool | str = False) -> Path:
        try:
            return super().run(resume=resume)
        finally:
            self.close()
