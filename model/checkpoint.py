"""Loading state dicts by name, with a report of what matched.

Backbones use timm's Twins names, so a timm / ImageNet ``twins_pcpvt_small`` state dict loads straight into
``model.backbone`` (OS-FPI) or ``model.backbone["uav"|"sat"]`` (WAMF-FPI); for the 3-stage OS-PCPVT the 4th
stage, the final norm and the head are reported as unexpected. :func:`authors_key` renames the OS-FPI authors'
checkpoint keys to ours.
"""

from __future__ import annotations

import logging
import os
import pickle
import struct
from dataclasses import dataclass, field
from typing import Callable, Mapping

import torch
from torch import nn

from model.errors import CheckpointError

logger = logging.getLogger(__name__)

_WRAPPER_KEYS = ("state_dict", "model", "module")
_STRIP_PREFIXES = ("module.", "model.")


@dataclass
class LoadReport:
    """What a load did: keys copied, model keys left untouched, checkpoint keys not used, and shape clashes."""

    loaded: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    unexpected: list[str] = field(default_factory=list)
    mismatched: list[tuple[str, tuple[int, ...], tuple[int, ...]]] = field(default_factory=list)

    def summary(self) -> str:
        return (f"loaded {len(self.loaded)}, missing {len(self.missing)}, unexpected {len(self.unexpected)}, "
                f"shape-mismatched {len(self.mismatched)}")


_ZIP_MAGIC = b"PK\x03\x04"  # torch.save's format since PyTorch 1.6
_PICKLE_MAGIC = b"\x80"  # the legacy torch.save format (a pickle, protocol >= 2)


def load_tensor_file(path: str | os.PathLike[str], what: str = "weights") -> object:
    """``torch.load(weights_only=True)`` on CPU; a file that cannot be read raises :class:`CheckpointError` saying
    why: missing, empty (0 bytes), not a PyTorch file (its first bytes), truncated or corrupt (its size), or
    holding more than tensors and plain values."""
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise CheckpointError(f"{p}: {what} file not found")
    size = os.path.getsize(p)
    if size == 0:
        raise CheckpointError(f"{p}: cannot read {what}: the file is empty (0 bytes)")
    with open(p, "rb") as fh:
        head = fh.read(4)
    if not (head.startswith(_ZIP_MAGIC) or head.startswith(_PICKLE_MAGIC)):
        raise CheckpointError(f"{p}: cannot read {what}: not a PyTorch file (torch.save writes a zip archive "
                              f"starting b'PK\\x03\\x04'; this one starts {head!r}, {size} bytes)")
    try:
        return torch.load(p, map_location="cpu", weights_only=True)
    except (EOFError, RuntimeError, pickle.UnpicklingError, struct.error) as exc:
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        if "Weights only load failed" in first:  # weights_only refuses pickled code
            raise CheckpointError(f"{p}: cannot read {what}: it holds more than tensors and plain values "
                                  f"(torch.load weights_only refused it)") from exc
        reason = first.split(". ")[0] or type(exc).__name__  # zip directory / records missing: a cut-off copy
        raise CheckpointError(f"{p}: cannot read {what}: the file is truncated or corrupt ({size} bytes; "
                              f"{reason})") from exc
    except Exception as exc:  # noqa: BLE001  (zip / pickle errors of every other kind)
        raise CheckpointError(f"{p}: cannot read {what}: {type(exc).__name__}: {exc}") from exc


def read_state_dict(path: str | os.PathLike[str]) -> dict[str, torch.Tensor]:
    """Read a ``.pth``/``.pt`` file (tensors only, ``weights_only``) and unwrap ``{"state_dict": ...}`` etc."""
    return unwrap_state_dict(load_tensor_file(path, "checkpoint"))


def unwrap_state_dict(obj: object) -> dict[str, torch.Tensor]:
    """Return the tensor mapping inside common checkpoint wrappers."""
    for _ in range(3):
        if isinstance(obj, Mapping) and not any(isinstance(v, torch.Tensor) for v in obj.values()):
            inner = next((obj[k] for k in _WRAPPER_KEYS if k in obj), None)
            if inner is None:
                break
            obj = inner
    if not isinstance(obj, Mapping):
        raise CheckpointError(f"checkpoint is a {type(obj).__name__}, not a state dict")
    return {k: v for k, v in obj.items() if isinstance(v, torch.Tensor)}


def _strip(key: str) -> str:
    changed = True
    while changed:
        changed = False
        for p in _STRIP_PREFIXES:
            if key.startswith(p):
                key, changed = key[len(p):], True
    return key


def load_into(module: nn.Module, state_dict: Mapping[str, torch.Tensor],
              rename: Callable[[str], str | None] | None = None, strict: bool = False) -> LoadReport:
    """Copy matching tensors of ``state_dict`` into ``module`` by name and report.

    ``rename`` maps a checkpoint key to a module key (``None`` drops it); ``module.``/``model.`` prefixes are
    stripped first. With ``strict`` any missing, unexpected or mismatched key raises :class:`CheckpointError`
    (nothing is copied then).
    """
    own = module.state_dict()
    report = LoadReport()
    to_copy: dict[str, torch.Tensor] = {}
    for raw_key, value in state_dict.items():
        key = _strip(raw_key)
        key = rename(key) if rename is not None else key
        if key is None or key not in own:
            report.unexpected.append(raw_key)
        elif tuple(own[key].shape) != tuple(value.shape):
            report.mismatched.append((key, tuple(value.shape), tuple(own[key].shape)))
        else:
            to_copy[key] = value
    report.missing = [k for k in own if k not in to_copy and not k.endswith("num_batches_tracked")]
    if strict and (report.missing or report.unexpected or report.mismatched):
        raise CheckpointError(f"strict load failed: {report.summary()}")
    if not to_copy:
        raise CheckpointError(f"no checkpoint key matched the module ({report.summary()})")
    with torch.no_grad():
        for key, value in to_copy.items():
            own[key].copy_(value.to(dtype=own[key].dtype))
    report.loaded = sorted(to_copy)
    logger.info("state dict load: %s", report.summary())
    if report.missing:
        logger.info("missing keys (kept as initialised): %s", ", ".join(report.missing[:20]))
    if report.unexpected:
        logger.info("unexpected keys (ignored): %s", ", ".join(report.unexpected[:20]))
    return report


def load_twins_backbone(backbone: nn.Module, state_dict: Mapping[str, torch.Tensor]) -> LoadReport:
    """Load a timm/ImageNet Twins-PCPVT state dict into a :class:`~model.pcpvt.PCPVT`."""
    return load_into(backbone, state_dict)


_AUTHORS_PREFIXES = (
    ("model_uav.transformer.", "backbone."),
    ("model_neck.FPN.", "neck.fpn."),
    ("model_neck.aspp.", "neck.aspp."),
    ("model_neck.project_xy.", "head.offset.project_xy."),
)


def authors_key(key: str) -> str | None:
    """Rename a key of the OS-FPI authors' checkpoint (``model_uav.transformer.*``, ``model_neck.*``) to ours."""
    for src, dst in _AUTHORS_PREFIXES:
        if key.startswith(src):
            return dst + key[len(src):]
    return key


def load_network(path: str | os.PathLike[str], arch: str | None = None) -> tuple[nn.Module, dict]:
    """Build the network stored in a weights file (float32, eval mode); returns it and the file's metadata.

    The file is one written by :func:`model.train.export_weights` (``{"arch", "model_kwargs", "state_dict",
    ...}``, fp16) or a training checkpoint (``{"model", "config", ...}``), read with ``torch.load(weights_only=True)``
    (no pickled code runs). ``arch`` overrides the architecture recorded in the file. Raises
    :class:`CheckpointError` for a missing, unreadable or unfitting file.
    """
    from model.errors import ModelError
    from model.registry import create_model

    p = os.fspath(path)
    payload = load_tensor_file(p, "weights")
    if not isinstance(payload, dict):
        raise CheckpointError(f"{p}: not a weights file (a {type(payload).__name__})")
    if "state_dict" in payload:  # export_weights payload
        state, rec_arch, kwargs = payload["state_dict"], payload.get("arch"), payload.get("model_kwargs") or {}
    elif "model" in payload and "config" in payload:  # training checkpoint (last.pt)
        cfg = payload["config"]
        state, rec_arch, kwargs = payload["model"], cfg.get("arch"), cfg.get("model_kwargs") or {}
    else:
        raise CheckpointError(f"{p}: not a weights file (keys {sorted(payload)[:6]})")
    name = arch or rec_arch
    if not name:
        raise CheckpointError(f"{p}: the file records no architecture; pass arch=")
    try:
        net = create_model(name, **dict(kwargs))
        net.load_state_dict({k: (v.float() if v.is_floating_point() else v) for k, v in state.items()})
    except (ModelError, RuntimeError, TypeError) as exc:
        raise CheckpointError(f"{p}: weights do not fit architecture {name!r}: {exc}") from exc
    net.eval()
    meta = {k: v for k, v in payload.items() if k not in ("state_dict", "model", "opt", "rng", "torch_rng")}
    meta["arch"] = name
    return net, meta
