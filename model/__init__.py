"""OS-FPI and its baselines: networks, losses, post-processing, metrics, registry.

``model`` never imports ``navsvc`` or ``sim``. Typical use::

    from model import create_model, fpi_loss, postprocess
    net = create_model("osfpi")
    out = net(uav, sat)                # uav (B,3,96,96), sat (B,3,384,384) in [0, 1]
    loss = fpi_loss(out, gt_rc).total  # gt_rc (B,2) = (row, col) / (H-1)
    pred = postprocess(out.cls, out.offset)

Importing the package imports only :mod:`model.errors`; the names below load their submodule (and torch) on first
use (PEP 562), so that ``navsvc --help`` and an ``ncc`` daemon, which import ``model.errors`` or
``model.data.profiles``, never import torch.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import Any

from model.errors import CheckpointError, ConfigError, InputShapeError, ModelError, UnknownModelError

#: public name -> the submodule defining it
_LAZY = {
    "FPIModel": "base", "FPIOutput": "base",
    "LossTerms": "losses", "classification_loss": "losses", "fpi_loss": "losses", "offset_loss": "losses",
    "haversine_m": "metrics", "ma_at_k": "metrics", "rds": "metrics",
    "Prediction": "postprocess",  # the function postprocess: _Package below
    "create_model": "registry", "get_spec": "registry", "list_models": "registry", "register_model": "registry",
}
#: submodules the package used to import eagerly, still reachable as attributes (``model.registry``)
_SUBMODULES = ("base", "losses", "metrics", "registry")

__all__ = [
    "CheckpointError", "ConfigError", "FPIModel", "FPIOutput", "InputShapeError", "LossTerms", "ModelError",
    "Prediction", "UnknownModelError", "classification_loss", "create_model", "fpi_loss", "get_spec",
    "haversine_m", "list_models", "ma_at_k", "offset_loss", "postprocess", "rds", "register_model",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(f"model.{_LAZY[name]}"), name)
    elif name in _SUBMODULES:
        value = importlib.import_module(f"model.{name}")
    else:
        raise AttributeError(f"module 'model' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__, *_SUBMODULES})


class _Package(types.ModuleType):
    """``model.postprocess`` is the function, as with the eager imports: importing the submodule of the same name
    (which binds it on the package) must not replace it."""

    @property
    def postprocess(self) -> Any:
        return importlib.import_module("model.postprocess").postprocess

    @postprocess.setter
    def postprocess(self, value: Any) -> None:
        """Ignored: the import system binds the submodule here."""


sys.modules[__name__].__class__ = _Package
