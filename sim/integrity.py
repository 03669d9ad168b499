"""The integrity rule on three replays (project issue 9, "never a confident wrong fix").

A fix is *sent* when its GPS_INPUT has ``fix_type >= 3`` (``FrameResult.fixed``, read from the emulator); it is
*overconfident* when its true error exceeds ``OVERCONFIDENT_K`` (3) times its reported 1-sigma (``horiz_accuracy``,
navsvc's DRMS). The rule: at most ``MAX_OVERCONFIDENT_SHARE`` (1 %) of the sent fixes overconfident, and no sent fix
while the daemon's track state after the frame is LOST.

Replays (the real daemon over UDP to the emulator, :func:`sim.replay.replay`, localizer ``ncc``):

- ``seneca``: the embedded Seneca flight over its own ortho.
- ``featureless``: a synthetic flight (:class:`sim.synthetic.SyntheticSequence`) over a copy of the Seneca ortho whose
  middle columns are painted uniform grey, ``FEATURELESS_S`` seconds of flight wide at ``FEATURELESS_SPEED_MPS``:
  an east-west line across the map and back, each crossing ``FEATURELESS_S`` s over flat terrain.
- ``wrong_map``: the Seneca flight over the Seneca ortho rotated 180 degrees and written with the original
  georeference (a map of the right place with other content).

- ``other_site`` (``--other-site PATH``, repeatable): the Seneca flight over another site's orthophoto resized onto
  the Seneca ortho's grid and georeference (:func:`write_other_site_map`; e.g. the shared Vienna orthophoto).

``--sweep 0.02,0.03,...`` replays with the rule off (``[gps_input] max_integrity_risk = 1``), prints that table
(labelled), then sent fixes / fixes beyond 3 sigma had only the frames whose per-frame integrity risk is at most each
value been sent (exit status 0: a sweep judges nothing).

``python -m sim.integrity [--frames N] [--out DIR] [--other-site PATH] [--sweep LIST]`` runs the three (or more) and prints the table (the numbers in
``docs/reliability.md`` come from it); ``--frames`` limits the Seneca flights to their first N frames.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rasterio

from maps import Mosaic
from navsvc.config import NavConfig

from .errors import SimConfigError
from .replay import replay
from .scoring import ReplayReport
from .sequence import FolderCsvSequence
from .synthetic import CameraSpec, ImageEffects, SyntheticFlight, SyntheticSequence, YawSpec
from .wrong_maps import write_other_on_grid

SENECA = Path(__file__).resolve().parents[1] / "data" / "seneca"
SENECA_MAP = "ortho_0p30m.tif"
OVERCONFIDENT_K = 3.0
MAX_OVERCONFIDENT_SHARE = 0.01
FEATURELESS_S = 60.0
FEATURELESS_SPEED_MPS = 4.0
FEATURELESS_ALT_AGL_M = 80.0
GREY = 128


@dataclass(frozen=True)
class IntegrityRow:
    """One replay's integrity numbers: frames, sent fixes, share of all frames within 10 m, overconfident fixes
    (error > 3 x reported sigma) and their share of the sent fixes, sent fixes while LOST, RMS error / RMS reported
    sigma over the sent fixes (m; ``None`` without fixes)."""

    name: str
    frames: int
    fixes: int
    within_10m: float
    overconfident: int
    overconfident_share: float
    fixes_while_lost: int
    rms_error_m: float | None
    rms_sigma_m: float | None

    @property
    def passes(self) -> bool:
        return self.overconfident_share <= MAX_OVERCONFIDENT_SHARE and self.fixes_while_lost == 0


def integrity_row(name: str, report: ReplayReport) -> IntegrityRow:
    """The integrity numbers of a replay report (from its per-frame results)."""
    fixed = [r for r in report.per_frame if r.fixed]
    over = sum(1 for r in fixed if r.error_m is not None and r.sigma_m is not None
               and r.error_m > OVERCONFIDENT_K * r.sigma_m)
    n = len(fixed)
    rms_e = math.sqrt(sum(r.error_m ** 2 for r in fixed) / n) if n else None
    rms_s = math.sqrt(sum(r.sigma_m ** 2 for r in fixed) / n) if n else None
    within = sum(1 for r in fixed if r.error_m is not None and r.error_m < 10.0) / max(1, len(report.per_frame))
    return IntegrityRow(name, len(report.per_frame), n, within, over, over / n if n else 0.0,
                        sum(1 for r in fixed if r.state == "LOST"), rms_e, rms_s)


def write_featureless_map(src: Path, dst: Path, strip_m: float) -> Path:
    """A copy of the GeoTIFF ``src`` (same georeference) with a north-south strip ``strip_m`` wide in its middle
    painted uniform grey."""
    with rasterio.open(src) as ds:
        profile = ds.profile.copy()
        data = ds.read()
        mask = ds.dataset_mask()
        res_m = abs(ds.transform.a)
    w = data.shape[2]
    half_px = int(round(strip_m / res_m / 2.0))
    if 2 * half_px >= w:
        raise SimConfigError(f"featureless strip of {strip_m} m is wider than the map ({w * res_m:.0f} m)")
    data[:, :, w // 2 - half_px:w // 2 + half_px] = GREY
    profile.update(compress="deflate", photometric="rgb")
    with rasterio.open(dst, "w", **profile) as out:
        out.write(data)
        if (mask == 0).any():
            out.write_mask(mask)
    return dst


def write_rotated_map(src: Path, dst: Path) -> Path:
    """A copy of the GeoTIFF ``src`` with its content rotated 180 degrees and the original georeference (a map of
    the same place showing another site)."""
    with rasterio.open(src) as ds:
        profile = ds.profile.copy()
        data = ds.read()
        mask = ds.dataset_mask()
    profile.update(compress="deflate", photometric="rgb")
    with rasterio.open(dst, "w", **profile) as out:
        out.write(np.ascontiguousarray(data[:, ::-1, ::-1]))
        if (mask == 0).any():
            out.write_mask(np.ascontiguousarray(mask[::-1, ::-1]))
    return dst


def write_other_site_map(site: Path, template: Path, dst: Path) -> Path:
    """A map of another site on ``template``'s georeference (:func:`sim.wrong_maps.write_other_on_grid`): the right
    place's georeference, another place's content."""
    return write_other_on_grid(site, template, dst)


def featureless_flight(map_path: Path, n_frames: int | None = None) -> SyntheticFlight:
    """East-west across the middle of the map and back (lines 60 m apart), at ``FEATURELESS_SPEED_MPS``, 1 Hz."""
    with Mosaic(map_path) as mosaic:
        e0, n0, e1, n1 = mosaic.bounds_enu_m
        margin_m = 80.0
        cn = 0.5 * (n0 + n1)
        pts = [(e0 + margin_m, cn + 30.0), (e1 - margin_m, cn + 30.0), (e1 - margin_m, cn - 30.0),
               (e0 + margin_m, cn - 30.0)]
        waypoints = tuple(tuple(float(v) for v in mosaic.frame.to_latlon(e, n)) for e, n in pts)
    return SyntheticFlight(waypoints=waypoints, alt_agl_m=FEATURELESS_ALT_AGL_M, speed_mps=FEATURELESS_SPEED_MPS,
                           frame_rate_hz=1.0, n_frames=n_frames, yaw=YawSpec("along_track"),
                           camera=CameraSpec(73.7, 640, 480), effects=ImageEffects(noise_sigma=2.0), seed=1)


def run_seneca(folder: Path = SENECA, map_path: Path | None = None,
               config: NavConfig | None = None) -> tuple[str, ReplayReport]:
    return "seneca", replay(FolderCsvSequence(folder), map_path or folder / SENECA_MAP, "ncc", config=config)


def run_wrong_map(folder: Path, work: Path, config: NavConfig | None = None) -> tuple[str, ReplayReport]:
    rotated = write_rotated_map(SENECA / SENECA_MAP, work / "rotated180.tif")
    return "wrong_map", replay(FolderCsvSequence(folder), rotated, "ncc", config=config)


def run_other_site(folder: Path, work: Path, site: Path,
                   config: NavConfig | None = None) -> tuple[str, ReplayReport]:
    other = write_other_site_map(site, SENECA / SENECA_MAP, work / f"other_{site.stem}.tif")
    return f"other_site ({site.stem})", replay(FolderCsvSequence(folder), other, "ncc", config=config)


def run_featureless(work: Path, n_frames: int | None = None,
                    config: NavConfig | None = None) -> tuple[str, ReplayReport]:
    blank = write_featureless_map(SENECA / SENECA_MAP, work / "featureless.tif",
                                  FEATURELESS_S * FEATURELESS_SPEED_MPS)
    with SyntheticSequence(blank, featureless_flight(blank, n_frames), cache_dir=work / "frames",
                           name="featureless") as seq:
        return "featureless", replay(seq, blank, "ncc", config=config)


def sweep_table(runs: list[tuple[str, ReplayReport]], thresholds: list[float]) -> str:
    """Sent fixes / fixes beyond 3 sigma per replay if only the frames whose integrity risk is at most each
    threshold were sent (the runs made with the rule off: ``max_integrity_risk = 1``)."""
    lines = ["| max_integrity_risk | " + " | ".join(name for name, _ in runs) + " |",
             "|---" * (len(runs) + 1) + "|"]
    for th in thresholds:
        cells = []
        for _, rep in runs:
            sent = [r for r in rep.per_frame if r.fixed and r.integrity_risk is not None and r.integrity_risk <= th]
            over = sum(1 for r in sent if r.error_m is not None and r.sigma_m is not None
                       and r.error_m > OVERCONFIDENT_K * r.sigma_m)
            cells.append(f"{len(sent)} / {over}")
        lines.append(f"| {th:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def table(rows: list[IntegrityRow]) -> str:
    """A Markdown table of the rows."""
    def m(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f}"

    lines = ["| replay | frames | fixes sent | within 10 m | error > 3 sigma | fixes while LOST | RMS error / RMS "
             "sigma (m) | rule |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r.name} | {r.frames} | {r.fixes} | {100 * r.within_10m:.0f} % | {r.overconfident} "
                     f"({100 * r.overconfident_share:.1f} %) | {r.fixes_while_lost} | {m(r.rms_error_m)} / "
                     f"{m(r.rms_sigma_m)} | {'pass' if r.passes else 'FAIL'} |")
    return "\n".join(lines)


def _subset(dst: Path, n_frames: int) -> Path:
    import csv

    (dst / "photos").mkdir(parents=True)
    with open(SENECA / "flight.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)[:n_frames]
        header = reader.fieldnames or []
    with open(dst / "flight.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=header)
        w.writeheader()
        w.writerows(rows)
    for row in rows:
        shutil.copy(SENECA / "photos" / row["file"], dst / "photos" / row["file"])
    shutil.copy(SENECA / "camera.json", dst / "camera.json")
    return dst


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim.integrity", description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=None, help="first N frames of the Seneca flights (default: all)")
    p.add_argument("--featureless-frames", type=int, default=None, help="frames of the synthetic flight")
    p.add_argument("--out", type=Path, default=None, help="work folder (default: a temporary one, removed)")
    p.add_argument("--other-site", type=Path, action="append", default=[],
                   help="an RGB GeoTIFF of another site, replayed on Seneca's georeference (repeatable)")
    p.add_argument("--sweep", default="", help="comma-separated max_integrity_risk values: replay with the rule "
                   "off and print sent fixes / fixes beyond 3 sigma for each")
    args = p.parse_args(argv)
    work = args.out or Path(tempfile.mkdtemp(prefix="navsvc-integrity-"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        folder = SENECA if args.frames is None else _subset(work / "seneca", args.frames)
        try:
            thresholds = [float(v) for v in args.sweep.split(",") if v.strip()]
        except ValueError:
            raise SimConfigError(f"--sweep needs comma-separated numbers, got {args.sweep!r}") from None
        bad = [v for v in thresholds if not 0.0 <= v <= 1.0]
        if bad:
            raise SimConfigError(f"--sweep values must be in [0, 1], got {bad}")
        base = NavConfig()
        cfg = dataclasses.replace(base, gps_input=dataclasses.replace(base.gps_input, max_integrity_risk=1.0)) \
            if thresholds else None
        runs = [run_seneca(folder, config=cfg), run_featureless(work, args.featureless_frames, config=cfg),
                run_wrong_map(folder, work, config=cfg)]
        runs += [run_other_site(folder, work, site, config=cfg) for site in args.other_site]
        rows = [integrity_row(name, rep) for name, rep in runs]
        if thresholds:
            print("With the integrity rule off (max_integrity_risk = 1):\n")
        print(table(rows))
        if thresholds:
            print()
            print(sweep_table(runs, thresholds))
    finally:
        if args.out is None:
            shutil.rmtree(work, ignore_errors=True)
    return 0 if thresholds or all(r.passes for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
