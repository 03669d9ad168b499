"""``navsvc run``: assemble the daemon from the effective config and run it until the camera ends or a signal.

Everything is validated before the link opens: config values (:mod:`navsvc.config`), the map, the camera source,
the localizer, the selected outputs and the signing key file (``[link] signing_key_path``: read and its
permissions checked by :func:`navsvc.link.load_signing_key`), so a bad setting fails at start with the key and the
value (``navsvc check`` runs the same checks and more without starting: :mod:`navsvc.preflight`).

The link runs under the peer policy (:mod:`navsvc.link.peers`, ``[link] autopilot_*`` / ``gcs_system_ids``). Under
systemd (``Type=notify``) the service sends ``READY=1`` once the daemon runs, ``WATCHDOG=1`` while its main loop is
well (``WatchdogSec=``) and ``STOPPING=1`` when it stops (:mod:`navsvc.sdnotify`).
"""

from __future__ import annotations

import json
import logging
import signal
import threading

from maps import Mosaic

from .camera import FrameSource, ImageFolderSource, LatestFrameReader, OpenCVCaptureSource
from .config import NavConfig
from .daemon import DaemonStats, NavDaemon
from .errors import ConfigError, LinkError
from .link import MavlinkConnection, load_signing_key
from .link.peers import PeerPolicy
from .localizers import create_localizer
from .publish import OutputContext, Publisher
from .sdnotify import Notifier, Watchdog, daemon_healthy, watchdog_period_s
from .tracklog import TrackLog

log = logging.getLogger(__name__)


def open_frame_source(spec: str, timestamps: str = "read") -> FrameSource:
    """``folder:DIR`` (images in name order, or CSV order with ``timestamps = "csv:PATH"``) or
    ``opencv:ADDRESS`` (device index, file, RTSP/HTTP URL, GStreamer pipeline), read on its own thread with the
    latest-frame policy."""
    kind, sep, rest = spec.partition(":")
    if sep and kind == "folder":
        return ImageFolderSource(rest, timestamps=timestamps)
    if sep and kind == "opencv":
        return LatestFrameReader(OpenCVCaptureSource(rest))
    raise ConfigError(f"[camera] source must be folder:DIR or opencv:ADDRESS, got {spec!r}")


class JsonLineFormatter(logging.Formatter):
    """One JSON object per log record: time, level, logger, message."""

    def format(self, record: logging.LogRecord) -> str:
        out = {"t": round(record.created, 3), "level": record.levelname, "logger": record.name,
               "msg": record.getMessage()}
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        return json.dumps(out)


def setup_logging(cfg: NavConfig, verbose: int = 0) -> None:
    """Root logging from ``[logging]`` (``-v`` flags lower the level further)."""
    level = getattr(logging, cfg.logging.level.upper())
    level = min(level, logging.WARNING - 10 * min(verbose, 2)) if verbose else level
    handler = logging.StreamHandler()
    handler.setFormatter(JsonLineFormatter() if cfg.logging.format == "json"
                         else logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    root.addHandler(handler)
    root.setLevel(level)


def check_config(cfg: NavConfig) -> None:
    """Start-time checks that need more than the config file: required keys and the selected outputs."""
    if not cfg.map.path:
        raise ConfigError("[map] path is required, got ''")
    if not cfg.camera.source:
        raise ConfigError("[camera] source is required (folder:DIR or opencv:ADDRESS), got ''")
    Publisher(cfg, None, OutputContext(lambda: 0, lambda: 0, lambda t: t, lambda: None))  # checks [outputs]


def signing_key(cfg: NavConfig) -> bytes | None:
    """The MAVLink 2 signing key from ``[link] signing_key_path`` (``None`` when empty); :class:`ConfigError`
    naming the key and the file when it is missing, malformed or readable by other users."""
    path = cfg.link.signing_key_path
    if not path:
        return None
    try:
        return load_signing_key(path)
    except LinkError as exc:
        raise ConfigError(f"[link] signing_key_path = {path!r}: {exc}") from exc


def peer_policy(cfg: NavConfig) -> PeerPolicy:
    """The link's peer policy from ``[link]``."""
    c = cfg.link
    try:
        return PeerPolicy(c.autopilot_system_id, c.autopilot_component_id, tuple(c.gcs_system_ids), c.relock_after_s)
    except LinkError as exc:
        raise ConfigError(f"[link]: {exc}") from exc


def _supervise(daemon: NavDaemon, notifier: Notifier) -> Watchdog | None:
    """READY=1 to systemd, and the watchdog when it asks for one (``None`` otherwise)."""
    notifier.notify("READY=1", f"STATUS=running, track {daemon.estimator.state}")
    period = watchdog_period_s()
    if not notifier.enabled or period is None:
        return None
    stats = daemon.stats
    return Watchdog(notifier, period, lambda: daemon_healthy(daemon, period),
                    lambda: f"track {daemon.estimator.state}, frames {stats.frames}, fixes sent {stats.fixes_sent}"
                    ).start()


def run_service(cfg: NavConfig, init_latlon: tuple[float, float] | None = None,
                stop_event: threading.Event | None = None) -> DaemonStats:
    """Run the daemon for ``cfg`` (already validated by :func:`navsvc.config.load_config`)."""
    check_config(cfg)
    key = signing_key(cfg)
    policy = peer_policy(cfg)
    notifier = Notifier.from_env()
    loc = create_localizer(cfg.localizer.name, **cfg.localizer.options)
    with loc, Mosaic(cfg.map.path, in_memory_mb=cfg.map.in_memory_mb) as mosaic:
        source = open_frame_source(cfg.camera.source, cfg.camera.timestamps)
        tracklog = TrackLog(cfg.tracklog.path) if cfg.tracklog.path else None
        link = MavlinkConnection.open(cfg.link.address, system_id=cfg.link.system_id,
                                      component_id=cfg.link.component_id, heartbeat_hz=cfg.link.heartbeat_hz,
                                      signing_key=key, require_signing=cfg.link.require_signing,
                                      peer_policy=policy)
        if key is not None:
            log.info("MAVLink 2 signing on (key %s); unsigned messages %s", cfg.link.signing_key_path,
                     "refused" if cfg.link.require_signing else "accepted")
        try:
            with link:
                daemon = NavDaemon(cfg, mosaic, loc, link, source, tracklog=tracklog)
                if init_latlon is not None:
                    daemon.set_initial_position(*init_latlon)
                if threading.current_thread() is threading.main_thread():
                    signal.signal(signal.SIGTERM, lambda *_: daemon.stop())
                if stop_event is not None:
                    threading.Thread(target=lambda: (stop_event.wait(), daemon.stop()), daemon=True).start()
                watchdog = _supervise(daemon, notifier)
                try:
                    return daemon.run()
                except KeyboardInterrupt:
                    daemon.stop()
                    return daemon.stats
                finally:
                    notifier.notify("STOPPING=1")
                    if watchdog is not None:
                        watchdog.stop()
        finally:
            if tracklog is not None:
                tracklog.close()
