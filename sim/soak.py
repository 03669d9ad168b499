"""Soak run: a long accelerated replay through the real daemon, with memory and file descriptors sampled.

``python -m sim.soak [--replay-minutes 60] [--rate-hz 10] [--localizer ncc] [--json OUT]`` loops the embedded
Seneca flight's photos at ``rate_hz`` (capture times spaced 1 / rate_hz apart on the emulated autopilot clock, so
``replay_minutes`` of flight time = minutes x 60 x rate_hz frames) and replays them as fast as the daemon goes.
At every loop start the ground truth jumps back to the first photo (the track is lost and re-acquired: the LOST
path is soaked too). A sampler thread records this process's resident memory (``VmRSS``) and open file descriptors
every ``sample_s`` seconds. Growth is the last sample minus the median of the samples taken between 10 % and 20 % of
the run (after warm-up allocations: caches, the emulator's and the scorer's per-frame records keep growing by a few
hundred bytes a frame, which is counted), in MB and descriptors.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from .replay import replay
from .sequence import FolderCsvSequence, Sequence, SequenceItem

REPO = Path(__file__).resolve().parents[1]
SENECA = REPO / "data" / "seneca"


class LoopedSequence(Sequence):
    """``base`` repeated until ``n_frames`` frames, re-timed to ``rate_hz``."""

    def __init__(self, base: Sequence, n_frames: int, rate_hz: float):
        self.base_items = list(base)
        self.n_frames, self.rate_hz = int(n_frames), float(rate_hz)
        self.name = f"{base.name}-loop{self.n_frames}"
        self.hfov_deg = base.hfov_deg

    def __len__(self) -> int:
        return self.n_frames

    def __iter__(self) -> Iterator[SequenceItem]:
        dt_us = int(round(1e6 / self.rate_hz))
        for i in range(self.n_frames):
            item = self.base_items[i % len(self.base_items)]
            yield dataclasses.replace(item, index=i, t_us=i * dt_us)


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return float(line.split()[1]) / 1024.0
    return float("nan")


def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def soak(replay_minutes: float = 60.0, rate_hz: float = 10.0, localizer: str = "ncc",
         sample_s: float = 5.0) -> dict[str, Any]:
    n = int(round(replay_minutes * 60 * rate_hz))
    seq = LoopedSequence(FolderCsvSequence(SENECA), n, rate_hz)
    samples: list[tuple[float, float, int]] = []
    stop = threading.Event()
    t0 = time.perf_counter()

    def sampler() -> None:
        while not stop.is_set():
            samples.append((time.perf_counter() - t0, _rss_mb(), _open_fds()))
            stop.wait(sample_s)

    th = threading.Thread(target=sampler, name="soak-sampler", daemon=True)
    th.start()
    try:
        report = replay(seq, SENECA / "ortho_0p30m.tif", localizer=localizer)
    finally:
        stop.set()
        th.join(timeout=2 * sample_s)
    samples.append((time.perf_counter() - t0, _rss_mb(), _open_fds()))
    arr = np.array(samples, float)
    span = arr[-1, 0]
    head = arr[(arr[:, 0] >= 0.1 * span) & (arr[:, 0] <= 0.2 * span)]
    if len(head) == 0:
        head = arr[:1]
    rss_growth = float(arr[-1, 1] - np.median(head[:, 1]))
    fd_growth = int(arr[-1, 2] - np.median(head[:, 2]))
    return {"replay_minutes": replay_minutes, "rate_hz": rate_hz, "frames": n, "localizer": localizer,
            "wall_s": round(time.perf_counter() - t0, 1), "fps": round(report.fps, 2), "fixes": report.fixes,
            "messages": int(report.latency_ms.get("n") or 0),
            "daemon_errors": report.daemon_errors, "samples": len(samples),
            "rss_start_mb": round(float(np.median(head[:, 1])), 1), "rss_end_mb": round(float(arr[-1, 1]), 1),
            "rss_max_mb": round(float(arr[:, 1].max()), 1), "rss_growth_mb": round(rss_growth, 1),
            "fds_start": int(np.median(head[:, 2])), "fds_end": int(arr[-1, 2]), "fd_growth": fd_growth,
            "flat": bool(rss_growth <= 20.0 and fd_growth <= 0)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim.soak", description=__doc__.splitlines()[0])
    p.add_argument("--replay-minutes", type=float, default=60.0)
    p.add_argument("--rate-hz", type=float, default=10.0)
    p.add_argument("--localizer", default="ncc")
    p.add_argument("--sample-s", type=float, default=5.0)
    p.add_argument("--json", help="also write the result here")
    args = p.parse_args(argv)
    import logging

    logging.basicConfig(level=logging.ERROR)
    res = soak(args.replay_minutes, args.rate_hz, args.localizer, args.sample_s)
    text = json.dumps(res, indent=2)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
