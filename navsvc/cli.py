"""The ``navsvc`` console script: a thin dispatcher.

``run`` and ``check`` live here (the daemon is this package's product; ``check`` validates a config as a start would,
:mod:`navsvc.preflight`). Other packages contribute subcommands through the
``navsvc.commands`` entry-point group (``replay`` from ``sim``, ``model`` from ``model``), so ``navsvc`` never
imports the packages that sit above it. Each entry point is a ``register(subparsers)`` function whose parsers set
``func(args) -> int`` and which returns the package's root exception types, reported as one line.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from importlib.metadata import PackageNotFoundError, entry_points, version

from maps import MapError
from maps.progress import log as progress_log

from .errors import ConfigError, NavsvcError

log = logging.getLogger(__name__)


def _register_run(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run the navigation daemon against a real autopilot link and camera",
                       description="Settings come from --config (TOML/JSON, see examples/sitl-arducopter.toml); "
                                   "the flags below override it, --set any key.")
    p.add_argument("--config", help="TOML or JSON config file (default: built-in defaults)")
    p.add_argument("--print-config", action="store_true",
                   help="print the effective config as TOML and exit (no checks beyond the config's own: "
                        "navsvc check validates the map, localizer, start position, ...)")
    _add_overrides(p)
    p.set_defaults(func=_run)


def _register_check(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="validate a config as a start would (map, localizer, weights, start position, "
                                     "link address, signing key) and exit non-zero with the reason",
                       description="Everything `navsvc run` checks at start, without opening the link or the camera "
                                   "(for systemd ExecStartPre=). Exit 0: ready to start; 2: the first problem, "
                                   "one line.")
    p.add_argument("config_file", nargs="?", metavar="CONFIG", help="TOML or JSON config file")
    p.add_argument("--config", help="the same, as a flag")
    _add_overrides(p)
    p.set_defaults(func=_check)


def _add_overrides(p: argparse.ArgumentParser) -> None:
    p.add_argument("--map", help="override [map] path")
    p.add_argument("--camera", help="override [camera] source (folder:DIR or opencv:ADDRESS)")
    p.add_argument("--link", help="override [link] address (udpin:/udpout:/tcp:/tcpin:HOST:PORT, HOST:PORT = udpin, "
                                  "PATH,BAUD or PATH:BAUD = serial)")
    p.add_argument("--localizer", help="override [localizer] name (ncc, sift, osfpi)")
    p.add_argument("--output", action="append", help="output to send (repeatable; replaces [outputs] enabled)")
    p.add_argument("--tracklog", help="override [tracklog] path (prefix of PATH.csv / PATH.geojson)")
    p.add_argument("--log-format", choices=("human", "json"), help="override [logging] format")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override any key (VALUE in TOML syntax), e.g. --set estimator.accel_psd=3")
    p.add_argument("--init-lat", type=float, help="initial latitude, deg (default: the autopilot's GNSS fix)")
    p.add_argument("--init-lon", type=float, help="initial longitude, deg")


def effective_config(args: argparse.Namespace):
    """The config file with the ``run`` flags applied, validated (:class:`ConfigError` names key and value)."""
    from .config import load_config

    sets = list(args.set or [])
    for flag, key in (("map", "map.path"), ("camera", "camera.source"), ("link", "link.address"),
                      ("localizer", "localizer.name"), ("tracklog", "tracklog.path"),
                      ("log_format", "logging.format")):
        value = getattr(args, flag, None)
        if value is not None:
            sets.append(f"{key}={json.dumps(value)}")
    if args.output:
        sets.append(f"outputs.enabled={json.dumps(list(args.output))}")
    if (args.init_lat is None) != (args.init_lon is None):
        raise ConfigError(f"--init-lat and --init-lon go together, got {args.init_lat!r} and {args.init_lon!r}")
    if args.init_lat is not None:
        sets += [f"estimator.init_lat_deg={args.init_lat!r}", f"estimator.init_lon_deg={args.init_lon!r}"]
    return load_config(args.config, overrides=sets)


def _run(args: argparse.Namespace) -> int:
    from .config import config_to_toml

    cfg = effective_config(args)
    if args.print_config:
        sys.stdout.write(config_to_toml(cfg))
        return 0
    from .service import run_service, setup_logging  # the daemon (NumPy, OpenCV, pymavlink) loads only to run

    setup_logging(cfg, getattr(args, "verbose", 0))
    stats = run_service(cfg)
    log.warning("stopped: frames %d, fixes sent %d, no fix %d, stale %d, errors %d", stats.frames, stats.fixes_sent,
                stats.no_fix, stats.stale, stats.errors)
    print(f"frames {stats.frames}, fixes sent {stats.fixes_sent}, no fix {stats.no_fix}, errors {stats.errors}")
    return 0


def _check(args: argparse.Namespace) -> int:
    from .preflight import preflight

    if args.config_file is not None and args.config is not None and args.config_file != args.config:
        raise ConfigError(f"check takes one config, got {args.config_file!r} and --config {args.config!r}")
    args.config = args.config or args.config_file
    cfg = effective_config(args)
    for line in preflight(cfg):
        print(f"ok  {line}")
    print(f"navsvc: {args.config or 'the built-in config'} is ready to start")
    return 0


def package_version() -> str:
    """The installed distribution's version (``pyproject.toml``), or ``unknown`` when run from an uninstalled tree."""
    try:
        return version("navsvc")
    except PackageNotFoundError:
        return "unknown"


def build_parser() -> tuple[argparse.ArgumentParser, tuple[type[BaseException], ...]]:
    """The parser with every subcommand, and the exception types the commands report as one-line errors."""
    reported: list[type[BaseException]] = [NavsvcError, MapError]
    parser = argparse.ArgumentParser(prog="navsvc", description="GNSS-denied visual navigation for MAVLink autopilots")
    parser.add_argument("--version", action="version", version=f"navsvc {package_version()}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-v info, -vv debug)")
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="no progress lines from long jobs (replay, eval, train, map build); warnings still show")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _register_run(sub)
    _register_check(sub)
    for ep in sorted(entry_points(group="navsvc.commands"), key=lambda e: e.name):
        reported.extend(ep.load()(sub) or ())
    return parser, tuple(reported)


def main(argv: list[str] | None = None) -> int:
    parser, reported = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    # long jobs' progress (maps.progress): a line every 10 s off a terminal, one rewritten line on it
    progress_log.setLevel(logging.WARNING if args.quiet else min(level, logging.INFO))
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except reported as exc:
        print(f"navsvc: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
