"""The flights and fixes the calibration (:mod:`sim.calibration`) is fitted and checked on.

A *set* is a list of :class:`CalFlight`: a sequence, its map and its wrong maps (:mod:`sim.wrong_maps`). Specs:

- a folder-csv flight (a folder with ``flight.csv``; its map by :func:`sim.suite.find_map`), or a folder of them;
- ``synthetic:PATH``: a rendered flight (:class:`sim.synthetic.SyntheticSequence`) over each ``.tif`` of PATH (a
  map or a folder of maps): the map is first cut to a square of ``SYNTHETIC_CROP_M`` around its centre (smaller
  maps whole), the height chosen so the camera sees a third of the crop's short side (clamped to
  ``ALT_RANGE_M``), ``SYNTHETIC_FRAMES`` frames at ``SYNTHETIC_SPEED_MPS`` and ``SYNTHETIC_RATE_HZ`` along a
  lawn-mower, with blur, gain, colour offset and noise (:data:`SYNTHETIC_EFFECTS`), 3 degrees of tilt noise, and
  the telemetry the daemon gets perturbed (:class:`NoisyTelemetry`: yaw ``YAW_SIGMA_DEG``, height above ground
  ``ALT_SIGMA_FRAC``), so that the frame is not the map's own pixels at the exact scale and heading. Rendered from
  the map itself, these true matches are still easier than a real camera's (the calibration uses their false
  matches, not their true ones, :mod:`sim.calibration`).

Wrong maps of a flight: ``wrong_per_flight`` of the other maps of the same set laid on its map's grid
(:func:`sim.wrong_maps.write_other_on_grid`, chosen in a fixed rotation), plus, for real flights, the shifts and the
mirror.

Samples (:func:`alone_samples`): every frame localized alone (:func:`sim.localizer_alone.localizer_alone`, window
``offset_m`` from the truth) on the right map and on each wrong map; a fix is *true* within ``TRUE_M`` of the truth
on the right map, *false* beyond ``FALSE_M`` on it or anywhere on a wrong map other than a shift (whose fixes are
right matches of wrong coordinates).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np
import rasterio
from rasterio.windows import Window as RioWindow

from maps import Mosaic

from .localizer_alone import AloneConfig, localizer_alone
from .sequence import FolderCsvSequence, Sequence, SequenceItem
from .suite import find_map
from .synthetic import CameraSpec, ImageEffects, SyntheticFlight, SyntheticSequence, YawSpec
from .wrong_maps import WrongMapCase, wrong_map_cases, write_other_on_grid

SYNTHETIC_CROP_M = 900.0
SYNTHETIC_FRAMES = 40
SYNTHETIC_SPEED_MPS = 8.0
SYNTHETIC_RATE_HZ = 0.5
ALT_RANGE_M = (30.0, 110.0)
SYNTHETIC_EFFECTS = ImageEffects(blur_sigma_px=1.5, gain=0.85, offset_rgb=(10.0, -6.0, 4.0), noise_sigma=6.0)
TRUE_M = 10.0
FALSE_M = 20.0
YAW_SIGMA_DEG = 3.0
ALT_SIGMA_FRAC = 0.05


@dataclass(frozen=True)
class CalFlight:
    """One flight of a set: ``kind`` ``real`` or ``synthetic``, its sequence and map, its wrong maps."""

    name: str
    kind: str
    sequence: Sequence
    map_path: Path
    wrong: tuple[WrongMapCase, ...] = ()


@dataclass(frozen=True)
class Sample:
    """One localizer-alone frame: flight and its kind (``real`` / ``synthetic``), map case (``right`` or a wrong
    map's kind), frame index, the fix's confidence, error and
    the localizer's sigma (m) (``None`` each without a fix), and its class ``true`` / ``false`` / ``None`` (no fix,
    between the thresholds, or a shifted map)."""

    flight: str
    kind: str
    case: str
    index: int
    confidence: float | None
    error_m: float | None
    sigma_m: float | None
    label: bool | None


class NoisyTelemetry(Sequence):
    """``inner``'s frames with the telemetry the daemon gets perturbed: yaw + N(0, ``yaw_sigma_deg``), height above
    ground x (1 + N(0, ``alt_sigma_frac``)), drawn from ``seed`` (the truth is unchanged)."""

    def __init__(self, inner: Sequence, yaw_sigma_deg: float = YAW_SIGMA_DEG, alt_sigma_frac: float = ALT_SIGMA_FRAC,
                 seed: int = 0):
        rng = np.random.default_rng(seed)
        self.inner, self.name, self.hfov_deg = inner, inner.name, inner.hfov_deg
        self._items = [dataclasses.replace(it, yaw_deg=float((it.yaw_deg + rng.normal(0.0, yaw_sigma_deg)) % 360.0),
                                           alt_agl_m=float(it.alt_agl_m * (1.0 + rng.normal(0.0, alt_sigma_frac))))
                       for it in inner]

    def __iter__(self) -> Iterator[SequenceItem]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)


@dataclass
class _Spec:
    folders: list[Path] = field(default_factory=list)
    synthetic: list[Path] = field(default_factory=list)


def _parse(specs: list[str]) -> _Spec:
    out = _Spec()
    for spec in specs:
        if spec.startswith("synthetic:"):
            p = Path(spec.split(":", 1)[1])
            out.synthetic.extend(sorted(p.glob("*.tif")) if p.is_dir() else [p])
            continue
        p = Path(spec)
        out.folders.extend([p] if (p / "flight.csv").is_file() else
                           sorted(d for d in p.iterdir() if (d / "flight.csv").is_file()) if p.is_dir() else [])
    return out


def crop_map(src: Path, dst: Path, side_m: float = SYNTHETIC_CROP_M) -> Path:
    """A square of about ``side_m`` ground metres around ``src``'s centre (all of a smaller map), with its mask."""
    with Mosaic(src) as mosaic:
        e0, n0, e1, n1 = mosaic.bounds_enu_m
        frac = min(1.0, side_m / max(1e-6, e1 - e0)), min(1.0, side_m / max(1e-6, n1 - n0))
    with rasterio.open(src) as ds:
        w, h = max(16, int(ds.width * frac[0])), max(16, int(ds.height * frac[1]))
        win = RioWindow((ds.width - w) // 2, (ds.height - h) // 2, w, h)
        data, mask = ds.read((1, 2, 3), window=win), ds.read_masks(1, window=win)
        profile = ds.profile.copy()
        profile.update(width=w, height=h, transform=ds.window_transform(win), count=3, compress="deflate",
                       photometric="rgb", nodata=None)
    dst.parent.mkdir(parents=True, exist_ok=True)
    with rasterio.open(dst, "w", **profile) as out:
        out.write(data)
        if (mask == 0).any():
            out.write_mask(mask)
    return dst


def synthetic_flight(map_path: Path, work: Path, n_frames: int = SYNTHETIC_FRAMES, seed: int = 0) -> CalFlight:
    """A rendered flight over the centre of ``map_path`` (module docstring), its frames and crop in ``work``."""
    crop = crop_map(map_path, work / f"{map_path.stem}_crop.tif")
    camera = CameraSpec()
    with Mosaic(crop) as mosaic:
        e0, n0, e1, n1 = mosaic.bounds_enu_m
    footprint_m = min(e1 - e0, n1 - n0) / 3.0
    alt = min(ALT_RANGE_M[1], max(ALT_RANGE_M[0], footprint_m * camera.focal_px / camera.width_px))
    flight = SyntheticFlight(alt_agl_m=alt, speed_mps=SYNTHETIC_SPEED_MPS, frame_rate_hz=SYNTHETIC_RATE_HZ,
                             n_frames=n_frames, yaw=YawSpec("along_track"), camera=camera, tilt_sigma_deg=3.0,
                             effects=SYNTHETIC_EFFECTS, seed=seed)
    seq = SyntheticSequence(crop, flight, cache_dir=work / f"{map_path.stem}_frames", name=f"syn:{map_path.stem}")
    return CalFlight(f"syn:{map_path.stem}", "synthetic", NoisyTelemetry(seq, seed=seed), crop)


def _rotation(others: list[Path], own: Path, k: int, n: int) -> list[Path]:
    pool = [p for p in others if p.resolve() != own.resolve()]
    if not pool or n <= 0:
        return []
    return [pool[(k + i) % len(pool)] for i in range(min(n, len(pool)))]


def build_set(specs: list[str], work: Path, wrong_per_flight: int = 3, n_frames: int = SYNTHETIC_FRAMES,
              real_wrong: bool = True) -> list[CalFlight]:
    """The flights of ``specs`` with their wrong maps, written under ``work``."""
    spec = _parse(specs)
    flights: list[CalFlight] = []
    for folder in spec.folders:
        flights.append(CalFlight(folder.name, "real", FolderCsvSequence(folder), find_map(folder)))
    for k, tif in enumerate(spec.synthetic):
        flights.append(synthetic_flight(tif, work / "synthetic", n_frames, seed=k))
    maps = [f.map_path for f in flights]
    out = []
    for k, f in enumerate(flights):
        folder = work / "wrong" / f.name.replace(":", "_")
        chosen = _rotation(maps, f.map_path, k + 1, wrong_per_flight)
        if f.kind == "real" and real_wrong:
            cases = tuple(wrong_map_cases(f.map_path, chosen, folder))
        else:
            folder.mkdir(parents=True, exist_ok=True)
            cases = tuple(WrongMapCase(f"other:{o.stem}", "other",
                                       write_other_on_grid(o, f.map_path, folder / f"other_{o.stem}.tif"))
                          for o in chosen)
        out.append(CalFlight(f.name, f.kind, f.sequence, f.map_path, cases))
    return out


def _label(case: str, error_m: float) -> bool | None:
    if case == "shifted":
        return None
    if case != "right":
        return False
    return True if error_m < TRUE_M else False if error_m > FALSE_M else None


def alone_samples(flight: CalFlight, localizer: str = "ncc", offset_m: float = 20.0) -> list[Sample]:
    """Localizer-alone frames of ``flight`` on its right map and on each of its wrong maps."""
    cfg = AloneConfig(offset_m=offset_m, seed=1)
    out: list[Sample] = []
    for case, path in [("right", flight.map_path)] + [(w.kind, w.path) for w in flight.wrong]:
        result = localizer_alone(flight.sequence, path, localizer=localizer, alone=cfg)
        for fr in result.per_frame:
            if fr.error_m is None or fr.confidence is None or not math.isfinite(fr.confidence):
                out.append(Sample(flight.name, flight.kind, case, fr.index, None, None, None, None))
                continue
            out.append(Sample(flight.name, flight.kind, case, fr.index, float(fr.confidence), float(fr.error_m),
                              fr.sigma_m,
                              _label(case, fr.error_m)))
    return out
