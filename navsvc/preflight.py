"""``navsvc check``: everything a start would check, without opening the link or the camera, so that a systemd
``ExecStartPre=`` (or a pilot before a flight) learns of a bad setting with the key and the value.

Checked, in order, the first failure raised as :class:`ConfigError` (one line): the config itself (types, ranges:
:func:`navsvc.config.load_config`), required keys and the outputs (:func:`navsvc.service.check_config`), the link
address (any spelling :func:`navsvc.link.address.parse_address` takes), the signing key file, the localizer name
(registered?) and the localizer itself (constructed with its options, so its weights load), the map (opens, is
georeferenced, has valid pixels), the configured start position (``[estimator] init_lat_deg/init_lon_deg``: on
the map's valid pixels), a folder camera (the folder exists) and the track log's folder.
"""

from __future__ import annotations

import logging
from pathlib import Path

from maps import MapError, Mosaic

from .config import NavConfig
from .errors import ConfigError, LinkError, NavsvcError
from .link.address import parse_address
from .localizers import available_localizers, create_localizer
from .search import map_extent, start_position_problem
from .service import check_config, signing_key

log = logging.getLogger(__name__)


def preflight(cfg: NavConfig) -> list[str]:
    """Check ``cfg`` as a start would; returns one line per check passed, raises :class:`ConfigError` at the first
    that fails."""
    ok: list[str] = []
    check_config(cfg)
    ok.append("config: valid")
    try:
        address = parse_address(cfg.link.address)
    except LinkError as exc:
        raise ConfigError(f"[link] address = {cfg.link.address!r}: {exc}") from exc
    ok.append(f"link: {address.canonical}" + (" (listening)" if address.listening else ""))
    if signing_key(cfg) is not None:
        ok.append(f"link: signing key {cfg.link.signing_key_path} readable, private")
    ok.append(_check_localizer(cfg))
    ok.extend(_check_map(cfg))
    ok.extend(_check_files(cfg))
    return ok


def _check_localizer(cfg: NavConfig) -> str:
    name = cfg.localizer.name
    names = available_localizers()
    if name not in names:
        raise ConfigError(f"[localizer] name = {name!r}: no such localizer; available: {', '.join(names)}")
    try:
        loc = create_localizer(name, **cfg.localizer.options)
    except (NavsvcError, MapError, OSError, TypeError, ValueError, ImportError, RuntimeError) as exc:
        raise ConfigError(f"[localizer] {name!r} with options {cfg.localizer.options!r} cannot be created: "
                          f"{exc}") from exc
    close = getattr(loc, "close", None)
    if callable(close):
        close()
    return f"localizer: {name} created" + (f" (options {cfg.localizer.options})" if cfg.localizer.options else "")


def _check_map(cfg: NavConfig) -> list[str]:
    path = cfg.map.path
    if not Path(path).exists():
        raise ConfigError(f"[map] path = {path!r}: no such file")
    try:
        with Mosaic(path, in_memory_mb=cfg.map.in_memory_mb) as mosaic:
            extent = map_extent(mosaic)
            if extent.longest_m <= 0:
                raise ConfigError(f"[map] path = {path!r}: the map has no valid pixels")
            out = [f"map: {mosaic.label}, valid extent {extent.describe()}"]
            e = cfg.estimator
            if e.init_lat_deg is not None and e.init_lon_deg is not None:
                problem = start_position_problem(mosaic, extent, float(e.init_lat_deg), float(e.init_lon_deg))
                if problem is not None:
                    raise ConfigError(f"[estimator] init_lat_deg/init_lon_deg: {problem}")
                out.append(f"start position {e.init_lat_deg}, {e.init_lon_deg}: on the map")
            else:
                out.append("start position: from the autopilot's GNSS at start (not checked here)")
            return out
    except MapError as exc:
        raise ConfigError(f"[map] path = {path!r}: {exc}") from exc


def _check_files(cfg: NavConfig) -> list[str]:
    out = []
    kind, _, rest = cfg.camera.source.partition(":")
    if kind == "folder":
        if not Path(rest).is_dir():
            raise ConfigError(f"[camera] source = {cfg.camera.source!r}: no such folder")
        out.append(f"camera: folder {rest}")
    else:
        out.append(f"camera: {cfg.camera.source} (opened at start, not here)")
    if cfg.tracklog.path:
        parent = Path(cfg.tracklog.path).parent
        if not parent.is_dir():
            raise ConfigError(f"[tracklog] path = {cfg.tracklog.path!r}: folder {str(parent)!r} does not exist")
        out.append(f"track log: {cfg.tracklog.path}.csv/.geojson")
    return out
