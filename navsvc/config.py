"""Daemon configuration: one TOML (or JSON) file with every setting, validated at start.

Sections and keys are the frozen dataclasses below (every key optional except ``[map] path`` for ``navsvc run``);
an unknown section or key, a value of the wrong type or one out of range is a :class:`ConfigError` naming the file,
the section, the key and the bad value. ``navsvc run --print-config`` writes the effective config (file + CLI
overrides) in this format; ``examples/sitl-arducopter.toml`` documents every key.

Units are in the key names (``_m`` metres, ``_deg`` degrees, ``_s`` seconds, ``_hz``, ``_mps`` m/s); ``accel_psd`` is
the filter's acceleration spectral density in m^2/s^3.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from .errors import ConfigError
from .overrides import build_with_overrides

#: outputs the daemon knows; ``gps_input`` is implemented here, the others by ``navsvc/outputs/<name>.py``
KNOWN_OUTPUTS = ("gps_input", "odometry", "vision_position_estimate", "hil_gps", "statustext", "named_value_float")

#: per localizer: ``sigma_scale`` turns its ``sigma_m`` into the filter's measurement noise; ``report_scale``
#: multiplies the reported 1-sigma (covariance by its square). ncc's ``sigma_m`` is the DRMS of its true matches
#: (``python -m sim.calibration``: ``sigma_px`` 2.0), and the filter takes 2.4 x that (the 1.6 x 3 px it had), since its
#: noise also stands for what the motion model misses (README, "Track integrity")
DEFAULT_SIGMA_SCALE = {"ncc": 2.4, "sift": 1.0, "osfpi": 1.0}
DEFAULT_REPORT_SCALE = {"ncc": 1.0, "sift": 1.0, "osfpi": 1.0}
#: per localizer: ``(a, b)`` of the confidence likelihood ratio false/true ``exp(a + b c)`` (navsvc/integrity.py),
#: fitted by ``python -m sim.calibration``; a localizer without one gets ``(0, 0)``: its confidence is no evidence
DEFAULT_CONFIDENCE_LR = {"ncc": [4.19, -13.9]}


@dataclass(frozen=True)
class MapConfig:
    """``in_memory_mb``: a map whose full-resolution pixels decode to at most this many MB is held in memory (read
    whole on first use per resolution level and decimation; up to ~1.65x this in all)."""
    path: str = ""
    in_memory_mb: float = 64.0


@dataclass(frozen=True)
class CameraConfig:
    """``source``: ``folder:DIR`` or ``opencv:ADDRESS``; ``timestamps`` for a folder: ``read`` (local clock when
    read), ``mtime`` (file modification time, UTC) or ``csv:PATH`` (columns ``file,t_us`` on the autopilot clock).
    Model: ``hfov_deg``, or intrinsics ``fx, fy, cx, cy`` in pixels (``fx`` > 0 enables them; the HFOV is then
    derived from ``fx`` and the image width) with OpenCV distortion ``k1, k2, p1, p2, k3`` (undistorted when any is
    non-zero). Mount: the image's up direction relative to the nose, clockwise (``mount_yaw_deg``), and the camera's
    roll/pitch relative to the body (added to the vehicle's for the nadir check). Frames older than
    ``max_frame_age_s`` when the daemon reaches them are dropped (latest-frame policy)."""

    source: str = ""
    timestamps: str = "read"
    hfov_deg: float = 73.7
    fx: float = 0.0
    fy: float = 0.0
    cx: float = 0.0
    cy: float = 0.0
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    mount_yaw_deg: float = 0.0
    mount_roll_deg: float = 0.0
    mount_pitch_deg: float = 0.0
    max_frame_age_s: float = 1.0


@dataclass(frozen=True)
class LinkConfig:
    """``address``: a pymavlink-style connection string. ``system_id`` 0 = adopt the autopilot's.

    MAVLink 2 signing (:mod:`navsvc.link.signing`): ``signing_key_path`` names the file holding the 32-byte secret
    key (raw, hex, base64 or a MAVProxy passphrase; refused when other users can read it), empty = no signing.
    With a key every message sent is signed and signed messages received are verified; ``require_signing`` (needs
    a key) also drops unsigned or badly signed incoming messages (counted as ``signature_rejects``), except the
    radio's RADIO_STATUS / RADIO, as ArduPilot does.

    Peer policy (:mod:`navsvc.link.peers`, docs/link.md): the daemon locks onto the autopilot, the first HEARTBEAT of
    a flight controller, or the one with ``autopilot_system_id`` / ``autopilot_component_id`` (0: any), talks only to
    its address and drops what other systems send, except requests (commands, PARAM, PING) from ``gcs_system_ids``;
    after ``relock_after_s`` of silence it waits for the autopilot's HEARTBEAT again. ``component_id`` 1 is refused:
    it is the autopilot's own (MAV_COMP_ID_AUTOPILOT1). STATUSTEXT: at most one every ``statustext_interval_s``,
    the same text not again within ``statustext_repeat_s``."""

    address: str = "udpout:127.0.0.1:14550"
    system_id: int = 0
    component_id: int = 191
    heartbeat_hz: float = 1.0
    signing_key_path: str = ""
    require_signing: bool = False
    autopilot_system_id: int = 0
    autopilot_component_id: int = 0
    gcs_system_ids: list[int] = field(default_factory=lambda: [255])
    relock_after_s: float = 5.0
    statustext_interval_s: float = 1.0
    statustext_repeat_s: float = 30.0


@dataclass(frozen=True)
class LocalizerConfig:
    name: str = "ncc"
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class EstimatorConfig:
    """Search, filter and track states (see ``navsvc/estimator.py``, ``filter.py``, ``tracking.py``).

    ``hfov_deg`` is copied from ``[camera]`` (or derived from its ``fx``); ``sigma_scale`` maps a localizer name
    to the factor applied to its ``sigma_m`` for the filter, ``report_scale`` to the factor on the reported
    1-sigma; ``integrity_*`` are the track-integrity monitor's rates and priors (``navsvc/integrity.py``);
    ``vel_tau_s`` is the filter's velocity decorrelation time (``navsvc/filter.py``; ``inf``: constant velocity);
    ``fuse_max_false_prob``: a fix inside the innovation gate whose chance of being a false match (its confidence,
    where it lies against the prior, the false-match rate: ``navsvc/integrity.py``) is above this is not fused but
    counted as gated, so that a vague prior after a gap does not follow a likely false match; ``init_fixes``: accepted
    fixes after an initial position before the track is TRACKING and sends good fixes (``navsvc/tracking.py``);
    ``reacquire_max_false_prob`` > 0: a re-acquisition below ``reacquire_confidence`` (but at least
    ``accept_confidence``) is also taken when its chance of being a false match is at most this (0: never; measured
    in README "Track integrity": on the embedded flight it re-acquires a look-alike 324 m off).

    Search windows (``navsvc/search.py``): a window's ground side lies in ``[search_side_m, max_search_side_m]``,
    clamped into the localizer's trained range and capped at the longer side of the map's valid extent (a map
    smaller than the window is searched whole), and is at least 1.25 x the view's footprint; a window partly off the
    map is searched on its valid pixels unless they cannot hold one view or less than ``min_valid_fraction`` of its
    part inside the map's valid extent is valid. The effective bounds are logged at start."""

    search_side_m: float = 300.0
    max_search_side_m: float = 600.0
    n_sigma_window: float = 3.0
    accept_confidence: float = 0.2
    reacquire_confidence: float = 0.4
    confirm_speed_mps: float = 0.0
    fuse_max_false_prob: float = 0.1
    init_fixes: int = 2
    reacquire_max_false_prob: float = 0.0
    false_match_prob: float = 0.134
    false_match_prob_after_miss: float = 0.197
    integrity_accept_rate: float = 0.67
    integrity_fix_rate: float = 0.12
    integrity_init_map_risk: float = 0.05
    integrity_init_offset_risk: float = 0.1
    integrity_offset_sigma_m: float = 100.0
    integrity_on_map_prob: float = 0.9
    integrity_prior_tail: list[float] = field(default_factory=lambda: [0.140, 1.70])
    integrity_confidence_lr: dict[str, list[float]] = field(default_factory=lambda: {
        k: list(v) for k, v in DEFAULT_CONFIDENCE_LR.items()})
    min_valid_fraction: float = 0.3
    max_speed_mps: float = 25.0
    accel_psd: float = 5.0
    vel_tau_s: float = 30.0
    gate_d2: float = 9.21
    init_lat_deg: float | None = None
    init_lon_deg: float | None = None
    init_sigma_m: float = 20.0
    init_vel_sigma_mps: float = 5.0
    min_sigma_m: float = 1.0
    sigma_scale: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_SIGMA_SCALE))
    report_scale: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_REPORT_SCALE))
    degrade_after: int = 2
    lost_after: int = 5
    lost_sigma_m: float = 150.0
    lost_min_radius_m: float = 200.0
    lost_max_radius_m: float = 500.0
    max_search_windows: int = 9
    max_tilt_deg: float = 15.0
    view_px: int | None = None
    hfov_deg: float = 73.7
    telemetry_wait_s: float = 0.5


@dataclass(frozen=True)
class GpsInputConfig:
    """GPS_INPUT choices. ``gps_id`` must be the zero-based GPS instance the autopilot expects (ArduPilot drops a
    mismatch silently); ``satellites_visible`` is a constant reported while the fix is good; ``hdop_per_m`` turns
    the 1-sigma horizontal error into HDOP (hdop = sigma_m x hdop_per_m); below ``min_confidence_3d`` or above
    ``max_integrity_risk`` (:mod:`navsvc.integrity`) no output claims a good fix."""

    gps_id: int = 0
    satellites_visible: int = 10
    hdop_per_m: float = 0.2
    min_confidence_3d: float = 0.05
    max_integrity_risk: float = 0.05


@dataclass(frozen=True)
class OutputsConfig:
    """``enabled``: the messages to send (several at once), from :data:`KNOWN_OUTPUTS`; ``propagate_hz``: rate of
    filter-propagated estimates between image fixes for the local-position outputs (ODOMETRY,
    VISION_POSITION_ESTIMATE); 0 = image fixes only."""

    enabled: list[str] = field(default_factory=lambda: ["gps_input"])
    propagate_hz: float = 30.0


@dataclass(frozen=True)
class TrackLogConfig:
    """``path``: prefix of the track log (``PATH.csv`` and ``PATH.geojson``); empty = no track log."""

    path: str = ""


@dataclass(frozen=True)
class LoggingConfig:
    """``level``: debug / info / warning / error; ``format``: ``human`` or ``json`` (one JSON object a line)."""

    level: str = "warning"
    format: str = "human"


@dataclass(frozen=True)
class NavConfig:
    map: MapConfig = field(default_factory=MapConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    localizer: LocalizerConfig = field(default_factory=LocalizerConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    gps_input: GpsInputConfig = field(default_factory=GpsInputConfig)
    outputs: OutputsConfig = field(default_factory=OutputsConfig)
    tracklog: TrackLogConfig = field(default_factory=TrackLogConfig)
    logging: LoggingConfig = field(default_factory=LoggingConfig)


def _pos(v: Any) -> bool:
    return math.isfinite(v) and v > 0


def _nonneg(v: Any) -> bool:
    return math.isfinite(v) and v >= 0


def _unit(v: Any) -> bool:
    return 0.0 <= v <= 1.0


def _open_unit(v: Any) -> bool:
    return 0.0 < v < 1.0


#: (section, key) -> (predicate, what it must be)
_RULES: dict[tuple[str, str], tuple[Callable[[Any], bool], str]] = {
    ("camera", "hfov_deg"): (lambda v: 0 < v < 180, "in (0, 180)"),
    ("camera", "fx"): (_nonneg, ">= 0"), ("camera", "fy"): (_nonneg, ">= 0"),
    ("camera", "timestamps"): (lambda v: v in ("read", "mtime") or (v.startswith("csv:") and len(v) > 4),
                               "read, mtime or csv:PATH"),
    ("camera", "max_frame_age_s"): (_pos, "> 0"), ("map", "in_memory_mb"): (_nonneg, ">= 0"),
    ("link", "system_id"): (lambda v: 0 <= v <= 255, "in [0, 255]"),
    ("link", "component_id"): (lambda v: 2 <= v <= 255, "in [2, 255] (1 is MAV_COMP_ID_AUTOPILOT1, the autopilot's "
                                                         "own id; a companion computer is 191)"),
    ("link", "autopilot_system_id"): (lambda v: 0 <= v <= 255, "in [0, 255] (0: from its HEARTBEAT)"),
    ("link", "autopilot_component_id"): (lambda v: 0 <= v <= 255, "in [0, 255] (0: from its HEARTBEAT)"),
    ("link", "gcs_system_ids"): (lambda v: all(isinstance(x, int) and not isinstance(x, bool) and 1 <= x <= 255
                                               for x in v), "a list of system ids in [1, 255]"),
    ("link", "relock_after_s"): (_pos, "> 0"),
    ("link", "statustext_interval_s"): (lambda v: 0 <= v <= 60, "in [0, 60]"),
    ("link", "statustext_repeat_s"): (lambda v: 0 <= v <= 3600, "in [0, 3600]"),
    ("link", "heartbeat_hz"): (_nonneg, ">= 0"),
    ("link", "signing_key_path"): (lambda v: v == v.strip() and "\0" not in v,
                                   "a file path without surrounding spaces (or empty: no signing)"),
    ("estimator", "search_side_m"): (_pos, "> 0"), ("estimator", "max_search_side_m"): (_pos, "> 0"),
    ("estimator", "n_sigma_window"): (_pos, "> 0"),
    ("estimator", "accept_confidence"): (_unit, "in [0, 1]"), ("estimator", "reacquire_confidence"): (_unit, "in [0, 1]"),
    ("estimator", "confirm_speed_mps"): (_nonneg, ">= 0"),
    ("estimator", "fuse_max_false_prob"): (lambda v: 0.0 < v <= 1.0, "in (0, 1]"),
    ("estimator", "reacquire_max_false_prob"): (_unit, "in [0, 1]"),
    ("estimator", "init_fixes"): (lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1,
                                  "an integer >= 1"),
    ("estimator", "false_match_prob"): (lambda v: 0.0 <= v < 1.0, "in [0, 1)"),
    ("estimator", "false_match_prob_after_miss"): (lambda v: 0.0 <= v < 1.0, "in [0, 1)"),
    ("estimator", "integrity_accept_rate"): (_open_unit, "in (0, 1)"),
    ("estimator", "integrity_fix_rate"): (_open_unit, "in (0, 1)"),
    ("estimator", "integrity_init_map_risk"): (_open_unit, "in (0, 1)"),
    ("estimator", "integrity_init_offset_risk"): (lambda v: 0.0 <= v < 1.0, "in [0, 1)"),
    ("estimator", "integrity_offset_sigma_m"): (_pos, "> 0"), ("estimator", "vel_tau_s"): (lambda v: v > 0, "> 0"),
    ("estimator", "integrity_on_map_prob"): (_unit, "in [0, 1]"),
    ("estimator", "integrity_prior_tail"): (lambda v: len(v) == 2 and 0 <= v[0] < 1 and v[1] >= 1, "[eps, kappa]: "
                                            "eps in [0, 1), kappa >= 1"),
    ("estimator", "integrity_confidence_lr"): (lambda v: all(
        isinstance(x, list) and len(x) == 2 and all(isinstance(y, (int, float)) and not isinstance(y, bool)
                                                    and math.isfinite(y) for y in x) for x in v.values()),
        "a table of [a, b] pairs of numbers"),
    ("estimator", "min_valid_fraction"): (_unit, "in [0, 1]"), ("estimator", "max_speed_mps"): (_pos, "> 0"),
    ("estimator", "accel_psd"): (_pos, "> 0"), ("estimator", "gate_d2"): (_pos, "> 0"),
    ("estimator", "init_lat_deg"): (lambda v: isinstance(v, (int, float)) and -90 <= v <= 90, "a number in [-90, 90]"),
    ("estimator", "init_lon_deg"): (lambda v: isinstance(v, (int, float)) and -180 <= v <= 180,
                                    "a number in [-180, 180]"),
    ("estimator", "init_sigma_m"): (_pos, "> 0"), ("estimator", "init_vel_sigma_mps"): (_pos, "> 0"),
    ("estimator", "min_sigma_m"): (_pos, "> 0"),
    ("estimator", "sigma_scale"): (lambda v: all(isinstance(x, (int, float)) and not isinstance(x, bool) and _pos(x)
                                                 for x in v.values()), "a table of positive numbers"),
    ("estimator", "report_scale"): (lambda v: all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                  and _pos(x) for x in v.values()), "a table of positive numbers"),
    ("estimator", "degrade_after"): (lambda v: v >= 1, ">= 1"), ("estimator", "lost_after"): (lambda v: v >= 1, ">= 1"),
    ("estimator", "lost_sigma_m"): (_pos, "> 0"), ("estimator", "lost_min_radius_m"): (_nonneg, ">= 0"),
    ("estimator", "lost_max_radius_m"): (_nonneg, ">= 0"), ("estimator", "telemetry_wait_s"): (_nonneg, ">= 0"),
    ("estimator", "max_search_windows"): (lambda v: v >= 1, ">= 1"),
    ("estimator", "max_tilt_deg"): (lambda v: 0 < v <= 90, "in (0, 90]"),
    ("estimator", "view_px"): (lambda v: v is None or (isinstance(v, int) and v >= 16), "an integer >= 16"),
    ("gps_input", "gps_id"): (lambda v: 0 <= v <= 255, "in [0, 255]"),
    ("gps_input", "satellites_visible"): (lambda v: 0 <= v <= 255, "in [0, 255]"),
    ("gps_input", "hdop_per_m"): (_pos, "> 0"), ("gps_input", "min_confidence_3d"): (_unit, "in [0, 1]"),
    ("gps_input", "max_integrity_risk"): (_unit, "in [0, 1]"),
    ("outputs", "enabled"): (lambda v: all(x in KNOWN_OUTPUTS for x in v) and len(set(v)) == len(v),
                             f"a list of distinct names from {', '.join(KNOWN_OUTPUTS)}"),
    ("outputs", "propagate_hz"): (lambda v: 0 <= v <= 200, "in [0, 200]"),
    ("logging", "level"): (lambda v: v.lower() in ("debug", "info", "warning", "error"), "debug/info/warning/error"),
    ("logging", "format"): (lambda v: v in ("human", "json"), "human or json"),
}


def _section(cls: type, data: Any, where: str, name: str):
    """Build one section dataclass, checking key names, value types (against the defaults) and ranges."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table, got {type(data).__name__} {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(fields)}")
    defaults = cls()
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        default = getattr(defaults, key)
        if default is None:
            kwargs[key] = value
        elif isinstance(default, float) and isinstance(value, (int, float)) and not isinstance(value, bool):
            kwargs[key] = float(value)
        elif not isinstance(value, type(default)) or isinstance(value, bool) != isinstance(default, bool):
            raise ConfigError(f"{where}: {key} must be {type(default).__name__}, got {value!r}")
        else:
            kwargs[key] = value
        rule = _RULES.get((name, key))
        if rule is not None:
            ok, what = rule
            try:
                good = bool(ok(kwargs[key]))
            except (TypeError, ValueError, AttributeError):
                good = False
            if not good:
                raise ConfigError(f"{where}: {key} must be {what}, got {value!r}")
    return cls(**kwargs)


_SECTIONS = {f.name: type(f.default_factory()) for f in dataclasses.fields(NavConfig)}


def _cross_checks(cfg: NavConfig, where: str) -> None:
    e = cfg.estimator
    if e.max_search_side_m < e.search_side_m:
        raise ConfigError(f"{where} [estimator]: max_search_side_m must be >= search_side_m "
                          f"({e.search_side_m!r}), got {e.max_search_side_m!r}")
    if e.lost_after < e.degrade_after:
        raise ConfigError(f"{where} [estimator]: lost_after must be >= degrade_after ({e.degrade_after!r}), "
                          f"got {e.lost_after!r}")
    if e.lost_max_radius_m < e.lost_min_radius_m:
        raise ConfigError(f"{where} [estimator]: lost_max_radius_m must be >= lost_min_radius_m "
                          f"({e.lost_min_radius_m!r}), got {e.lost_max_radius_m!r}")
    if (e.init_lat_deg is None) != (e.init_lon_deg is None):
        raise ConfigError(f"{where} [estimator]: init_lat_deg and init_lon_deg go together, got "
                          f"{e.init_lat_deg!r} and {e.init_lon_deg!r}")
    if cfg.link.autopilot_component_id and cfg.link.component_id == cfg.link.autopilot_component_id:
        raise ConfigError(f"{where} [link]: component_id must differ from autopilot_component_id "
                          f"({cfg.link.autopilot_component_id!r}), got {cfg.link.component_id!r}")
    if cfg.link.require_signing and not cfg.link.signing_key_path:
        raise ConfigError(f"{where} [link]: require_signing = true needs signing_key_path (the 32-byte key file), "
                          f"got {cfg.link.signing_key_path!r}")
    if not isinstance(cfg.localizer.options, dict):
        raise ConfigError(f"{where} [localizer]: options must be a table, got {cfg.localizer.options!r}")


def config_from_dict(data: dict[str, Any], where: str = "config") -> NavConfig:
    """A validated :class:`NavConfig` from nested dicts (sections as in :class:`NavConfig`)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table of sections, got {data!r}")
    unknown = sorted(set(data) - set(_SECTIONS))
    if unknown:
        raise ConfigError(f"{where}: unknown section(s) {', '.join(unknown)}; allowed: {', '.join(_SECTIONS)}")
    cfg = NavConfig(**{name: _section(_SECTIONS[name], value, f"{where} [{name}]", name)
                       for name, value in data.items()})
    _cross_checks(cfg, where)
    est = dataclasses.replace(cfg.estimator, hfov_deg=float(cfg.camera.hfov_deg))
    return dataclasses.replace(cfg, estimator=est)


def config_to_dict(cfg: NavConfig) -> dict[str, Any]:
    """Nested plain dicts of ``cfg`` (the inverse of :func:`config_from_dict`; ``estimator.hfov_deg`` is left out,
    it is copied from ``[camera]``)."""
    out = dataclasses.asdict(cfg)
    out["estimator"].pop("hfov_deg", None)
    return out


def parse_file(path: str | Path) -> dict[str, Any]:
    """The raw nested dict of a TOML or JSON config; errors name the file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: config file does not exist")
    text = path.read_text(encoding="utf-8")
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            try:
                import tomllib
            except ModuleNotFoundError:  # Python 3.10
                raise ConfigError(f"{path}: TOML configs need Python >= 3.11; use a .json config") from None
            data = tomllib.loads(text)
    except (ValueError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: cannot parse: {exc}") from exc
    return data


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> NavConfig:
    """Read a TOML or JSON config (``None``: all defaults) and apply ``SECTION.KEY[.KEY]=VALUE`` overrides
    (:mod:`navsvc.overrides`: an error names the file for its own keys, the ``--set`` for an override's)."""
    data = parse_file(path) if path is not None else {}
    return build_with_overrides(data, list(overrides or []), str(path) if path is not None else "config",
                                config_from_dict)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ConfigError(f"cannot write {v!r} as a TOML value")


def config_to_toml(cfg: NavConfig) -> str:
    """The effective config as TOML (``None`` values, e.g. ``view_px``, are written as comments)."""
    lines: list[str] = []
    for section, values in config_to_dict(cfg).items():
        tables = {k: v for k, v in values.items() if isinstance(v, dict)}
        lines.append(f"[{section}]")
        for key, value in values.items():
            if key in tables:
                continue
            lines.append(f"# {key} = (unset)" if value is None else f"{key} = {_toml_value(value)}")
        for key, table in tables.items():
            lines.append(f"\n[{section}.{key}]")
            lines.extend(f"{k} = {_toml_value(v)}" for k, v in table.items())
        lines.append("")
    return "\n".join(lines)
