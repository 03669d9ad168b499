"""Dataset writers: UL14-layout test/train sets from any georeferenced orthophoto (``navsvc dataset ul14``).

The names load :mod:`.ul14_writer` (which renders with ``model.data.pairs``, i.e. torch) on first use (PEP 562), so
that registering ``navsvc dataset`` does not import torch.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["DatasetError", "UL14WriteSummary", "ul14_scales_m", "write_ul14"]


def __getattr__(name: str) -> Any:
    if name not in __all__:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(".ul14_writer", __name__), name)
    globals()[name] = value
    return value
