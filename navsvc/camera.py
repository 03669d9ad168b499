"""Camera frames and the ``FrameSource`` seam: an image folder, an OpenCV capture, and an in-process feed.

A :class:`Frame` carries an RGB uint8 image (row 0 = the image's top edge) and its capture time in microseconds,
either on the autopilot's clock (``clock="autopilot"``, e.g. from camera-trigger feedback or replay) or on this
computer's monotonic clock (``clock="local"``), which the daemon maps through the telemetry clock offset, or as UTC
(``clock="unix"``, e.g. file modification times), mapped through the autopilot's SYSTEM_TIME.

:class:`CameraModel` holds what preprocessing needs from the camera: the horizontal field of view (given, or derived
from the focal length ``fx`` in pixels), OpenCV's pinhole distortion ``k1, k2, p1, p2, k3`` (undistorted with
``cv2.undistort`` maps when any is non-zero), and the mount rotation relative to the body (yaw: the image-up
direction relative to the nose, clockwise; roll/pitch: added to the vehicle's attitude for the nadir check).
"""

from __future__ import annotations

import abc
import csv
import logging
import math
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from .config import CameraConfig
from .errors import ConfigError, FrameError
from .telemetry import local_monotonic_us

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp")
#: the smallest frame side (pixels) the pipeline accepts
MIN_FRAME_PX = 8


@dataclass(frozen=True, eq=False)
class Frame:
    image: np.ndarray
    t_capture_us: int
    clock: str = "local"
    name: str = ""


def as_rgb8(image: object) -> np.ndarray:
    """A frame's image as H x W x 3 uint8 RGB, or :class:`FrameError` saying what it is instead.

    Grey frames (H x W or H x W x 1, a monochrome camera) are expanded to three channels. Anything else that is not
    8-bit RGB of at least :data:`MIN_FRAME_PX` per side is refused: 16-bit and float frames (including NaN-filled
    ones) have no agreed scaling to the map's 8-bit colours, and other channel counts are not a camera's.
    """
    if not isinstance(image, np.ndarray):
        raise FrameError(f"frame image must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise FrameError(f"frame image must be 8-bit (uint8), got {image.dtype} of shape {image.shape}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 2 and min(image.shape) >= MIN_FRAME_PX:
        image = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_GRAY2RGB)
    if image.ndim != 3 or image.shape[2] != 3 or min(image.shape[:2]) < MIN_FRAME_PX:
        raise FrameError(f"frame image must be H x W x 3 (or grey H x W) with sides >= {MIN_FRAME_PX} px, got "
                         f"shape {image.shape}")
    return image


def read_image(path: str | Path) -> np.ndarray:
    """Read an image file as RGB uint8; :class:`FrameError` names the file when it cannot be decoded."""
    path = Path(path)
    if not path.is_file():
        raise FrameError(f"{path}: frame file does not exist")
    data = np.fromfile(str(path), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None:
        raise FrameError(f"{path}: cannot decode image (corrupt or not an image)")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


class FrameSource(abc.ABC):
    """An iterator of frames; ``close()`` ends it. Unreadable frames are logged and skipped, never fatal."""

    @abc.abstractmethod
    def __iter__(self) -> Iterator[Frame]: ...

    def close(self) -> None:
        """Stop producing frames."""

    skipped: int = 0


class CameraModel:
    """Field of view, distortion and mount of the camera (pixels, degrees). Build with :meth:`from_config`."""

    def __init__(self, hfov_deg: float = 73.7, fx: float = 0.0, fy: float = 0.0, cx: float = 0.0, cy: float = 0.0,
                 dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0),
                 mount_yaw_deg: float = 0.0, mount_roll_deg: float = 0.0, mount_pitch_deg: float = 0.0):
        if not 0 < hfov_deg < 180:
            raise ConfigError(f"camera hfov_deg must be in (0, 180), got {hfov_deg!r}")
        if any(dist) and fx <= 0:
            raise ConfigError(f"camera distortion {list(dist)} needs intrinsics: fx must be > 0, got {fx!r}")
        self.hfov_deg = float(hfov_deg)
        self.fx, self.fy = float(fx), float(fy or fx)
        self.cx, self.cy = float(cx), float(cy)
        self.dist = np.array(dist, dtype=np.float64)
        self.mount_yaw_deg = float(mount_yaw_deg)
        self.mount_roll_deg = float(mount_roll_deg)
        self.mount_pitch_deg = float(mount_pitch_deg)
        self._maps: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

    @classmethod
    def from_config(cls, c: CameraConfig) -> "CameraModel":
        return cls(c.hfov_deg, c.fx, c.fy, c.cx, c.cy, (c.k1, c.k2, c.p1, c.p2, c.k3), c.mount_yaw_deg,
                   c.mount_roll_deg, c.mount_pitch_deg)

    @property
    def distorted(self) -> bool:
        return bool(np.any(self.dist != 0))

    def hfov_for(self, width_px: int) -> float:
        """Horizontal FOV in degrees for an image ``width_px`` wide: from ``fx`` when given, else ``hfov_deg``."""
        if self.fx > 0:
            return math.degrees(2.0 * math.atan(width_px / (2.0 * self.fx)))
        return self.hfov_deg

    def camera_matrix(self, width_px: int, height_px: int) -> np.ndarray:
        """The 3 x 3 pinhole matrix (principal point defaults to the image centre)."""
        cx = self.cx if self.cx > 0 else (width_px - 1) / 2.0
        cy = self.cy if self.cy > 0 else (height_px - 1) / 2.0
        return np.array([[self.fx, 0.0, cx], [0.0, self.fy, cy], [0.0, 0.0, 1.0]])

    def undistort(self, image: np.ndarray) -> np.ndarray:
        """The image with lens distortion removed (same size and intrinsics); unchanged when there is none."""
        if not self.distorted:
            return image
        h, w = image.shape[:2]
        maps = self._maps.get((w, h))
        if maps is None:
            k = self.camera_matrix(w, h)
            maps = cv2.initUndistortRectifyMap(k, self.dist, None, k, (w, h), cv2.CV_32FC1)
            self._maps[(w, h)] = maps
        return cv2.remap(image, maps[0], maps[1], interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)

    def tilt_deg(self, roll_deg: float, pitch_deg: float) -> tuple[float, float]:
        """Camera roll and pitch from nadir (small-angle sum of the vehicle's attitude and the mount), degrees."""
        return roll_deg + self.mount_roll_deg, pitch_deg + self.mount_pitch_deg


def read_timestamps_csv(path: str | Path) -> dict[str, int]:
    """``file,t_us`` rows (capture time on the autopilot clock, microseconds) -> {file name: t_us}."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"camera timestamps CSV does not exist: {path}")
    out: dict[str, int] = {}
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        if not reader.fieldnames or not {"file", "t_us"} <= set(reader.fieldnames):
            raise ConfigError(f"{path}: timestamps CSV needs columns file,t_us, got {reader.fieldnames}")
        for i, row in enumerate(reader, start=2):
            try:
                out[row["file"]] = int(float(row["t_us"]))
            except (TypeError, ValueError):
                raise ConfigError(f"{path}:{i}: t_us is not a number: {row['t_us']!r}") from None
    return out


class ImageFolderSource(FrameSource):
    """Every image in a folder, in name order (or CSV order), with a capture time from ``timestamps``:
    ``read`` (local monotonic clock when read), ``mtime`` (file modification time, UTC) or ``csv:PATH``
    (``file,t_us`` on the autopilot clock; only files listed there are read). Undecodable files are skipped."""

    def __init__(self, folder: str | Path, timestamps: str = "read"):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise FrameError(f"{self.folder}: frame folder does not exist")
        self.timestamps = timestamps
        self._stamps: dict[str, int] | None = None
        if timestamps.startswith("csv:"):
            self._stamps = read_timestamps_csv(timestamps[4:])
        elif timestamps not in ("read", "mtime"):
            raise ConfigError(f"camera timestamps must be read, mtime or csv:PATH, got {timestamps!r}")
        self.skipped = 0
        self._closed = False

    def _paths(self) -> list[Path]:
        if self._stamps is not None:
            return [self.folder / name for name in sorted(self._stamps, key=lambda n: (self._stamps[n], n))]
        return sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)

    def __iter__(self) -> Iterator[Frame]:
        for path in self._paths():
            if self._closed:
                return
            try:
                image = read_image(path)
            except FrameError as exc:
                self.skipped += 1
                log.error("%s", exc)
                continue
            if self._stamps is not None:
                yield Frame(image, self._stamps[path.name], clock="autopilot", name=path.name)
            elif self.timestamps == "mtime":
                yield Frame(image, path.stat().st_mtime_ns // 1000, clock="unix", name=path.name)
            else:
                yield Frame(image=image, t_capture_us=local_monotonic_us(), clock="local", name=path.name)

    def close(self) -> None:
        self._closed = True


class OpenCVCaptureSource(FrameSource):
    """A camera or stream opened by OpenCV (device index, file, RTSP/GStreamer URL), stamped at grab time."""

    def __init__(self, address: str):
        self.address = address
        target: int | str = int(address) if address.isdigit() else address
        self._cap = cv2.VideoCapture(target)
        if not self._cap.isOpened():
            raise FrameError(f"camera {address!r}: cannot open")
        self.skipped = 0
        self._closed = False

    def __iter__(self) -> Iterator[Frame]:
        n = 0
        while not self._closed:
            ok = self._cap.grab()
            t_us = local_monotonic_us()
            if not ok:
                log.warning("camera %r: end of stream or grab failed", self.address)
                return
            ok, bgr = self._cap.retrieve()
            if not ok or bgr is None:
                self.skipped += 1
                log.error("camera %r: frame %d could not be decoded", self.address, n)
                continue
            n += 1
            yield Frame(image=cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), t_capture_us=t_us, clock="local",
                        name=f"frame{n:06d}")

    def close(self) -> None:
        self._closed = True
        self._cap.release()


class FrameFeed(FrameSource):
    """An in-process camera: a producer ``push``es frames, the daemon iterates them.

    One slot, latest frame wins: a push replaces a frame the consumer has not taken yet (counted in ``dropped``).
    ``push(frame, wait=True)`` blocks until the consumer has taken the frame *and* asked for the next one, i.e. has
    finished processing it — what a replay needs to run as fast as the daemon can, without dropping. A waiting push
    whose frame is replaced before the consumer takes it returns False at once.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._slot: Frame | None = None
        self._slot_seq = 0  # sequence number of the frame in the slot
        self._current_seq = 0  # sequence number of the frame the consumer took last
        self._closed = False
        self._taken = 0
        self._pushed = 0
        self._waiting: dict[int, str] = {}  # seq of a waiting push -> "pending" | "taken" | "done" | "dropped"
        self.dropped = 0
        self.skipped = 0

    def push(self, frame: Frame, wait: bool = False, timeout_s: float = 60.0) -> bool:
        """Offer a frame; with ``wait`` return once the consumer is done with it (False on timeout/close, or when a
        newer frame replaced it first)."""
        with self._cond:
            if self._closed:
                return False
            if self._slot is not None:
                self.dropped += 1
                if self._slot_seq in self._waiting:
                    self._waiting[self._slot_seq] = "dropped"
            self._pushed += 1
            my_seq = self._pushed
            self._slot, self._slot_seq = frame, my_seq
            self._cond.notify_all()
            if not wait:
                return True
            self._waiting[my_seq] = "pending"
            try:
                self._cond.wait_for(lambda: self._closed or self._waiting[my_seq] in ("done", "dropped"),
                                    timeout=timeout_s)
                return self._waiting[my_seq] == "done"
            finally:
                del self._waiting[my_seq]

    def __iter__(self) -> Iterator[Frame]:
        while True:
            with self._cond:
                if self._waiting.get(self._current_seq) == "taken":  # asking again: done with the last frame
                    self._waiting[self._current_seq] = "done"
                self._cond.notify_all()
                self._cond.wait_for(lambda: self._closed or self._slot is not None)
                if self._slot is None:
                    return
                frame, self._slot = self._slot, None
                self._current_seq = self._slot_seq
                if self._current_seq in self._waiting:
                    self._waiting[self._current_seq] = "taken"
                self._taken += 1
            yield frame

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()


class LatestFrameReader(FrameSource):
    """Reads another source on its own thread into a one-slot :class:`FrameFeed`: the consumer always gets the
    newest frame and the ones it had no time for are dropped (counted in ``dropped``), never queued."""

    def __init__(self, source: FrameSource):
        self.source = source
        self._feed = FrameFeed()
        self._thread = threading.Thread(target=self._pump, name="navsvc-camera", daemon=True)
        self._started = False

    @property
    def dropped(self) -> int:
        return self._feed.dropped

    @property
    def skipped(self) -> int:  # type: ignore[override]
        return self.source.skipped

    def _pump(self) -> None:
        try:
            for frame in self.source:
                if not self._feed.push(frame):
                    break
        except Exception as exc:  # noqa: BLE001  (a camera failure ends the stream, logged, never silently)
            log.error("camera source failed: %s", exc)
        finally:
            self._feed.close()

    def __iter__(self) -> Iterator[Frame]:
        if not self._started:
            self._started = True
            self._thread.start()
        return iter(self._feed)

    def close(self) -> None:
        self.source.close()
        self._feed.close()
