"""``--set SECTION.KEY=VALUE`` overrides of a config: parsed, applied to the raw nested dicts, and blamed.

``VALUE`` is TOML (``3``, ``true``, ``"udpin:0.0.0.0:14550"``, ``[1, 2]``); a bare word that is not TOML is taken
as a string (``--set localizer.name=sift``). Keys nest to any depth: ``--set localizer.options.weights=w.pt`` sets
``weights`` in the ``[localizer.options]`` table, creating the tables on the way.

:func:`build_with_overrides` validates the config with every override applied; when that fails it names the cause:
the file's own error when the file alone is already wrong, else the first ``--set`` that makes it wrong, quoted with
its value (``--set estimator.accel_psd=abc [estimator]: accel_psd must be float, got 'abc'``), never the file.
"""

from __future__ import annotations

from typing import Any, Callable, TypeVar

from .errors import ConfigError

T = TypeVar("T")


def parse_override(item: str, where: str = "--set") -> tuple[list[str], Any]:
    """``"a.b.c=VALUE"`` -> (``["a", "b", "c"]``, the TOML value, or the bare text when it is not TOML)."""
    import tomllib

    lhs, eq, rhs = item.partition("=")
    path = [part.strip() for part in lhs.split(".")]
    if not eq or len(path) < 2 or not all(path):
        raise ConfigError(f"{where}: expected SECTION.KEY=VALUE (KEY may be nested: SECTION.TABLE.KEY), got {item!r}")
    try:
        value = tomllib.loads(f"v = {rhs.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = rhs.strip()
    return path, value


def apply_overrides(data: dict[str, Any], overrides: list[str], where: str = "--set") -> dict[str, Any]:
    """A copy of the raw config ``data`` with each ``SECTION.KEY[.KEY...]=VALUE`` applied in order (``data`` and
    the tables it shares are not changed)."""
    out = dict(data)
    for item in overrides:
        path, value = parse_override(item, where)
        table = out
        for depth, key in enumerate(path[:-1]):
            inner = table.get(key, {})
            if not isinstance(inner, dict):
                raise ConfigError(f"{where} {item}: {'.'.join(path[:depth + 1])} is not a table in the config, "
                                  f"got {inner!r}")
            table[key] = dict(inner)  # copy on the way down: the caller's dicts stay as they were
            table = table[key]
        table[path[-1]] = value
    return out


def build_with_overrides(data: dict[str, Any], overrides: list[str], where: str,
                         build: Callable[[dict[str, Any], str], T]) -> T:
    """``build(data with overrides, where)``. On a :class:`ConfigError`: the error of the file alone if it has one,
    else that of the override after which every longer prefix of ``overrides`` fails (the last one that broke it:
    an earlier one that a later one repairs, e.g. a window side and its maximum, is not blamed), named ``--set
    ITEM``."""
    if not overrides:
        return build(data, where)
    try:
        return build(apply_overrides(data, overrides), where)
    except ConfigError:
        build(data, where)  # the file alone is wrong: its own error, naming the file
        for k in range(len(overrides) - 1, -1, -1):
            try:
                build(apply_overrides(data, overrides[:k]), where)
            except ConfigError:
                continue
            try:  # overrides[:k] is fine and every longer prefix fails: overrides[k] broke it
                build(apply_overrides(data, overrides[: k + 1]), f"--set {overrides[k]}")
            except ConfigError as exc:
                raise ConfigError(str(exc)) from None
        raise
