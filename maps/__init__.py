"""maps: georeferenced mosaics of any size and CRS, exact metric windows cut from them, and map building.

Imports only rasterio, pyproj, numpy and affine. See ``maps/mosaic.py`` for the crop pipeline, thread safety and
cache, ``maps/build.py`` for COG building, ``maps/cli.py`` for ``navsvc map``.

Importing the package imports only :mod:`maps.errors`; the other names load their submodule (rasterio, pyproj) on
first use (PEP 562), so that :mod:`maps.progress` serves the GPU training path, where neither is installed.
"""

from __future__ import annotations

import importlib
from typing import Any

from .errors import MapBuildError, MapError, MapOpenError, MapReadError, WindowError, WindowOutsideMapError

#: public name -> the submodule defining it
_LAZY = {"GeoTransform": "georef", "LocalFrame": "georef", "MapInfo": "info", "Mosaic": "mosaic",
         "open_mosaic": "mosaic", "Window": "window"}

__all__ = ["GeoTransform", "LocalFrame", "MapBuildError", "MapError", "MapInfo", "MapOpenError", "MapReadError",
           "Mosaic", "Window", "WindowError", "WindowOutsideMapError", "open_mosaic"]


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'maps' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"maps.{_LAZY[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
