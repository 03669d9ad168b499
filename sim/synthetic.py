"""Synthetic flights: frames rendered from any map (:class:`maps.Mosaic`) at a known pose, with exact ground truth.

Camera: a pinhole of horizontal field of view ``hfov_deg`` and ``width_px`` x ``height_px`` pixels (principal point
at the image centre, focal ``f = (width_px / 2) / tan(hfov_deg / 2)`` px), fixed to the body looking down, image top
= the vehicle's nose, over flat ground ``alt_agl_m`` below. Level, it sees exactly a heading-up orthographic crop of
the map: :meth:`maps.Mosaic.crop` at the vehicle position with ``rotation_deg = yaw_deg`` and ``side_m = width_px x
alt_agl_m / f`` (the frame is the central ``height_px`` rows, so ``width_px - height_px`` must be even).

Roll / pitch (degrees; right wing down / nose up positive, ZYX Euler after yaw) tilt the camera. A rotation about the
camera centre maps the level (nadir) image onto the tilted one by the homography ``H = K R_cam K^-1``, with
``R_cam = C^T R_body^T C``, ``R_body = R_y(pitch) R_x(roll)`` (body -> level, axes forward, right, down) and ``C``
the camera -> body axes (x right, y back, z down). The frame is ``cv2.warpPerspective`` of a larger heading-up
nadir crop at the same ground resolution.

Ground truth (``truth_lat_deg`` / ``truth_lon_deg``) is the ground point on the optical axis (the image centre),
what navsvc localizes: the vehicle position when level, else ``alt_agl_m x (d_fwd, d_right) / d_down`` from it
(geodesic, ``d = R_body (0, 0, 1)``). :attr:`SyntheticSequence.frames` also keeps the vehicle position and attitude.

Image effects, in order: Gaussian blur (``blur_sigma_px``), exposure gain, per-channel colour offset (RGB, 0..255
units), Gaussian pixel noise. Roll / pitch noise and pixel noise are drawn from ``seed``. ``appearance``
(:class:`sim.appearance.Appearance`) adds the training pairs' changes: the frames are rendered from the flight day's
ground (the map under the flight with a time-gap profile applied once, a GeoTIFF in ``cache_dir``) and each frame
gets a camera shift profile; the daemon still localizes on the unchanged map.

Yaw (``YawSpec``): ``along_track`` (the path's track), ``fixed`` (``yaw_deg``), or ``steps``: a heading change of
``step_deg`` at every frame, ``yaw_i = yaw_deg + i x step_deg``.

Frames are written as PNG into ``cache_dir`` (a temporary folder removed by :meth:`SyntheticSequence.close` when
none is given), so :attr:`SequenceItem.image_path` works like any other sequence's.
"""

from __future__ import annotations

import logging
import math
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np
from pyproj import Geod

from maps import Mosaic

from .appearance import Appearance, flight_ground
from .errors import SimConfigError
from .paths import box_lawnmower, map_lawnmower, sample_path
from .replay_options import YAW_MODES
from .sequence import Sequence, SequenceItem

log = logging.getLogger(__name__)

_GEOD = Geod(ellps="WGS84")
# camera axes (x right, y back, z down) -> body axes (forward, right, down)
_CAM_TO_BODY = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class CameraSpec:
    hfov_deg: float = 73.7
    width_px: int = 640
    height_px: int = 480

    def __post_init__(self) -> None:
        if not (math.isfinite(self.hfov_deg) and 0 < self.hfov_deg < 170):
            raise SimConfigError(f"camera hfov_deg must be in (0, 170), got {self.hfov_deg!r}")
        if int(self.width_px) < 16 or int(self.height_px) < 16:
            raise SimConfigError(f"camera image must be at least 16 x 16 px, got {self.width_px} x {self.height_px}")
        if (int(self.width_px) - int(self.height_px)) % 2:
            raise SimConfigError(f"camera width_px - height_px must be even, got {self.width_px} x {self.height_px}")

    @property
    def focal_px(self) -> float:
        return (self.width_px / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    def matrix(self) -> np.ndarray:
        """Pinhole matrix, principal point at the image centre (OpenCV pixel-centre coordinates)."""
        f = self.focal_px
        return np.array([[f, 0.0, (self.width_px - 1) / 2.0], [0.0, f, (self.height_px - 1) / 2.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class YawSpec:
    mode: str = "along_track"
    yaw_deg: float = 0.0
    step_deg: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in YAW_MODES:
            raise SimConfigError(f"yaw mode must be one of {', '.join(YAW_MODES)}, got {self.mode!r}")

    def at(self, index: int, track_deg: float) -> float:
        if self.mode == "along_track":
            return track_deg % 360.0
        if self.mode == "fixed":
            return self.yaw_deg % 360.0
        return (self.yaw_deg + index * self.step_deg) % 360.0


@dataclass(frozen=True)
class ImageEffects:
    blur_sigma_px: float = 0.0
    gain: float = 1.0
    offset_rgb: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise_sigma: float = 0.0

    @property
    def identity(self) -> bool:
        """No effect at all: :meth:`apply` returns the frame as it is (and draws nothing)."""
        return self.blur_sigma_px <= 0 and self.gain == 1.0 and not any(self.offset_rgb) and self.noise_sigma <= 0

    def apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if self.identity:
            return image
        out = image.astype(np.float32)
        if self.blur_sigma_px > 0:
            out = cv2.GaussianBlur(out, (0, 0), self.blur_sigma_px)
        out = out * self.gain + np.asarray(self.offset_rgb, np.float32)
        if self.noise_sigma > 0:
            out = out + rng.normal(0.0, self.noise_sigma, out.shape).astype(np.float32)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class SyntheticFlight:
    """What to fly. Path: ``waypoints`` (WGS84 (lat, lon)), else a lawn-mower over ``lawnmower_box`` (south, west,
    north, east degrees), else over the map's valid area; lines ``line_spacing_m`` apart (default 0.8 x the
    footprint's short side). ``tilt_sigma_deg``: 1-sigma of the roll and pitch noise."""

    waypoints: tuple[tuple[float, float], ...] | None = None
    lawnmower_box: tuple[float, float, float, float] | None = None
    line_spacing_m: float | None = None
    alt_agl_m: float = 100.0
    speed_mps: float = 10.0
    frame_rate_hz: float = 1.0
    n_frames: int | None = None
    yaw: YawSpec = field(default_factory=YawSpec)
    camera: CameraSpec = field(default_factory=CameraSpec)
    tilt_sigma_deg: float = 0.0
    effects: ImageEffects = field(default_factory=ImageEffects)
    ground_alt_msl_m: float | None = None
    seed: int = 0
    appearance: Appearance | None = None
    frame_ext: str = ".png"  # ".bmp" writes faster (long flights), ".png" smaller

    def __post_init__(self) -> None:
        if not (math.isfinite(self.alt_agl_m) and self.alt_agl_m > 0):
            raise SimConfigError(f"alt_agl_m must be > 0 m, got {self.alt_agl_m!r}")
        if not (math.isfinite(self.tilt_sigma_deg) and 0 <= self.tilt_sigma_deg < 20):
            raise SimConfigError(f"tilt_sigma_deg must be in [0, 20), got {self.tilt_sigma_deg!r}")

    def footprint_m(self) -> tuple[float, float]:
        """Ground width and height of a level frame, metres."""
        gsd = self.alt_agl_m / self.camera.focal_px
        return self.camera.width_px * gsd, self.camera.height_px * gsd


@dataclass(frozen=True)
class SyntheticFrame:
    """One rendered frame: the sequence item plus the vehicle's true pose (WGS84, degrees) and the share of the
    frame that shows map data."""

    item: SequenceItem
    vehicle_lat_deg: float
    vehicle_lon_deg: float
    valid_fraction: float


def body_rotation(roll_deg: float, pitch_deg: float) -> np.ndarray:
    """Body -> level rotation (axes forward, right, down): ``R_y(pitch) R_x(roll)``."""
    r, p = math.radians(roll_deg), math.radians(pitch_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    return ry @ rx


def axis_ground_point(lat_deg: float, lon_deg: float, yaw_deg: float, alt_agl_m: float, roll_deg: float,
                      pitch_deg: float) -> tuple[float, float]:
    """WGS84 ground point on the optical axis of the camera of a vehicle at (lat, lon) with this attitude."""
    d = body_rotation(roll_deg, pitch_deg) @ np.array([0.0, 0.0, 1.0])
    fwd, right = alt_agl_m * d[0] / d[2], alt_agl_m * d[1] / d[2]
    dist = math.hypot(fwd, right)
    if dist < 1e-9:
        return lat_deg, lon_deg
    lon, lat, _ = _GEOD.fwd(lon_deg, lat_deg, yaw_deg + math.degrees(math.atan2(right, fwd)), dist)
    return float(lat), float(lon)


def render_frame(mosaic: Mosaic, lat_deg: float, lon_deg: float, yaw_deg: float, alt_agl_m: float,
                 camera: CameraSpec, roll_deg: float = 0.0, pitch_deg: float = 0.0) -> tuple[np.ndarray, float]:
    """The RGB frame (``height_px`` x ``width_px``) of a vehicle at WGS84 (lat, lon) heading ``yaw_deg``, and the
    share of it that shows map data."""
    w, h = camera.width_px, camera.height_px
    gsd = alt_agl_m / camera.focal_px
    if roll_deg == 0.0 and pitch_deg == 0.0:
        side = max(w, h)
        win = mosaic.crop(lat_deg, lon_deg, side * gsd, side, rotation_deg=yaw_deg)
        r0, c0 = (side - h) // 2, (side - w) // 2
        return win.image[r0:r0 + h, c0:c0 + w].copy(), float(win.valid[r0:r0 + h, c0:c0 + w].mean())
    m_cam = _CAM_TO_BODY.T @ body_rotation(roll_deg, pitch_deg).T @ _CAM_TO_BODY  # nadir -> tilted camera axes
    k_t = camera.matrix()
    corners = np.array([[0, 0, 1], [w - 1, 0, 1], [0, h - 1, 1], [w - 1, h - 1, 1]], float).T
    rays = m_cam.T @ np.linalg.inv(k_t) @ corners  # in nadir camera axes
    if np.any(rays[2] <= 0.05):
        raise SimConfigError(f"camera tilt roll {roll_deg:.1f} / pitch {pitch_deg:.1f} deg sees the horizon")
    half = float(np.max(np.abs(rays[:2] / rays[2]))) * camera.focal_px + 3.0
    side = 2 * int(math.ceil(half))
    f = camera.focal_px
    k_n = np.array([[f, 0.0, (side - 1) / 2.0], [0.0, f, (side - 1) / 2.0], [0.0, 0.0, 1.0]])
    win = mosaic.crop(lat_deg, lon_deg, side * gsd, side, rotation_deg=yaw_deg)
    hom = k_t @ m_cam @ np.linalg.inv(k_n)
    image = cv2.warpPerspective(win.image, hom, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    valid = cv2.warpPerspective(win.valid.astype(np.uint8), hom, (w, h), flags=cv2.INTER_NEAREST)
    return image, float(valid.mean())


class SyntheticSequence(Sequence):
    """A :class:`SyntheticFlight` over the map at ``map_path``, rendered at construction into ``cache_dir``."""

    def __init__(self, map_path: str | Path, flight: SyntheticFlight | None = None,
                 cache_dir: str | Path | None = None, name: str = "synthetic"):
        self.flight = flight or SyntheticFlight()
        self.map_path = Path(map_path)
        self.name = name
        self.hfov_deg = float(self.flight.camera.hfov_deg)
        self._owned = cache_dir is None
        self.cache_dir = Path(tempfile.mkdtemp(prefix="navsvc-synthetic-")) if cache_dir is None else Path(cache_dir)
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        with Mosaic(self.map_path) as mosaic:
            self.waypoints = self._waypoints(mosaic)
        self.ground_path = self._ground()
        with Mosaic(self.ground_path) as ground:
            self.frames = tuple(self._render_all(ground))
        self._items = [f.item for f in self.frames]
        low = [f.item.index for f in self.frames if f.valid_fraction < 0.99]
        if low:
            log.warning("synthetic: %d frame(s) partly off the map's valid area (first: %d)", len(low), low[0])

    def _waypoints(self, mosaic: Mosaic) -> list[tuple[float, float]]:
        fl = self.flight
        if fl.waypoints is not None:
            return [tuple(map(float, p)) for p in fl.waypoints]
        gw, gh = fl.footprint_m()
        spacing = fl.line_spacing_m if fl.line_spacing_m is not None else 0.8 * min(gw, gh)
        if fl.lawnmower_box is not None:
            return box_lawnmower(*fl.lawnmower_box, spacing_m=spacing)
        tilt_m = fl.alt_agl_m * math.tan(math.radians(3.0 * fl.tilt_sigma_deg))
        return map_lawnmower(mosaic, spacing, margin_m=math.hypot(gw, gh) / 2.0 + tilt_m)

    def _ground(self) -> Path:
        """The raster the frames are rendered from: the map, or the flight day's ground under the path."""
        app = self.flight.appearance
        if app is None or app.time_gap is None:
            return self.map_path
        lats = [p[0] for p in self.waypoints]
        lons = [p[1] for p in self.waypoints]
        gw, gh = self.flight.footprint_m()
        margin = math.hypot(gw, gh) + self.flight.alt_agl_m * math.tan(math.radians(3.0 * self.flight.tilt_sigma_deg))
        return flight_ground(self.map_path, (min(lats), min(lons), max(lats), max(lons)), app,
                             self.cache_dir / "flight_ground.tif", margin_m=margin)

    def _render_all(self, mosaic: Mosaic) -> Iterator[SyntheticFrame]:
        fl = self.flight
        rng = np.random.default_rng(fl.seed)
        app_rng = np.random.default_rng([fl.seed, 1])  # the camera shift's own stream: the path draws stay as before
        for i, s in enumerate(sample_path(self.waypoints, fl.speed_mps, fl.frame_rate_hz, fl.n_frames)):
            yaw = fl.yaw.at(i, s.track_deg)
            roll, pitch = (float(v) for v in rng.normal(0.0, fl.tilt_sigma_deg, 2)) if fl.tilt_sigma_deg > 0 \
                else (0.0, 0.0)
            image, valid = render_frame(mosaic, s.lat_deg, s.lon_deg, yaw, fl.alt_agl_m, fl.camera, roll, pitch)
            image = fl.effects.apply(image, rng)
            if fl.appearance is not None:
                image = fl.appearance.shift_frame(image, app_rng)
            path = self.cache_dir / f"frame_{i:05d}{fl.frame_ext}"
            if not cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_PNG_COMPRESSION, 1] if path.suffix == ".png" else []):
                raise SimConfigError(f"{path}: cannot write the synthetic frame")
            t_lat, t_lon = axis_ground_point(s.lat_deg, s.lon_deg, yaw, fl.alt_agl_m, roll, pitch)
            msl = None if fl.ground_alt_msl_m is None else fl.ground_alt_msl_m + fl.alt_agl_m
            item = SequenceItem(index=i, t_us=int(round(s.t_s * 1e6)), image_path=path, truth_lat_deg=t_lat,
                                truth_lon_deg=t_lon, yaw_deg=yaw, alt_agl_m=fl.alt_agl_m, alt_msl_m=msl,
                                roll_deg=roll, pitch_deg=pitch)
            yield SyntheticFrame(item, s.lat_deg, s.lon_deg, valid)

    def __iter__(self) -> Iterator[SequenceItem]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def close(self) -> None:
        """Remove the frames' folder when this sequence created it."""
        if self._owned:
            shutil.rmtree(self.cache_dir, ignore_errors=True)

    def __enter__(self) -> "SyntheticSequence":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
