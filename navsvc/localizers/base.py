"""The localizer seam: ``Localizer.localize(view, window) -> Fix | None`` and a registry by name."""

from __future__ import annotations

import abc
import importlib
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

from ..errors import LocalizerError

if TYPE_CHECKING:  # annotations only: listing the localizers imports neither numpy nor OpenCV
    from maps import Window

    from ..preprocess import UavView


@dataclass(frozen=True)
class Fix:
    """Where the UAV view's centre lies in a window.

    ``row``/``col`` are window pixel coordinates (row down, col right; the centre of pixel (r, c) is (r + 0.5,
    c + 0.5)); ``confidence`` is in [0, 1]; ``sigma_m`` is the localizer's own estimate of its 1-sigma horizontal
    error in metres.
    """

    row: float
    col: float
    confidence: float
    sigma_m: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.row) and math.isfinite(self.col)):
            raise LocalizerError(f"fix position must be finite, got row={self.row}, col={self.col}")
        if not 0.0 <= self.confidence <= 1.0:
            raise LocalizerError(f"fix confidence must be in [0, 1], got {self.confidence}")
        if not (math.isfinite(self.sigma_m) and self.sigma_m > 0):
            raise LocalizerError(f"fix sigma must be a positive number of metres, got {self.sigma_m}")


def on_map(window: Window, row: float, col: float) -> bool:
    """Whether window pixel (row, col) (pixel-corner convention, clamped into the window) is a valid map pixel: a
    localizer never places a match on off-map or masked pixels (``window.valid`` False)."""
    n = window.valid.shape[0]
    return bool(window.valid[min(n - 1, max(0, int(row))), min(n - 1, max(0, int(col)))])


class Localizer(abc.ABC):
    """Finds a north-up UAV view inside a north-up map window."""

    #: registry name, set by :func:`register_localizer`
    name: str = ""

    #: ground resolution the localizer wants its windows at (metres per pixel)
    window_m_per_px: float = 0.6

    #: whether :meth:`localize` uses ``view.footprint_m`` (the classical localizers rescale the view with it; a
    #: network that takes the view at a fixed input size does not)
    needs_footprint: bool = True

    #: ground side range (metres) of the windows the localizer was trained/validated on, ``(lo, hi)``; the estimator
    #: clamps its search window into it. ``None``: no limit of its own (the estimator's config decides)
    window_side_range_m: tuple[float, float] | None = None

    def window_px(self, side_m: float) -> int:
        """Window size in pixels for a window of ground side ``side_m``."""
        return max(16, int(round(side_m / self.window_m_per_px)))

    @abc.abstractmethod
    def localize(self, view: UavView, window: Window) -> Fix | None:
        """Window pixel of the view's centre, or ``None`` when there is no trustworthy match."""

    def close(self) -> None:
        """Release what the localizer holds beyond memory (worker threads). Idempotent; a closed localizer still
        localizes, without those resources. Default: nothing to release."""

    def __enter__(self) -> "Localizer":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


_REGISTRY: dict[str, Callable[..., Localizer]] = {}
#: localizers named before their module is imported: name -> module whose import registers it (every built-in
#: one, so that listing the names imports no NumPy, OpenCV or torch, and running ``ncc`` never imports torch)
_LAZY: dict[str, str] = {}


def register_localizer(name: str) -> Callable[[type[Localizer]], type[Localizer]]:
    """Class decorator: make a localizer constructible by ``create_localizer(name, **options)``."""

    def deco(cls: type[Localizer]) -> type[Localizer]:
        if name in _REGISTRY:
            raise LocalizerError(f"localizer name registered twice: {name!r}")
        cls.name = name
        _REGISTRY[name] = cls
        _LAZY.pop(name, None)
        return cls

    return deco


def register_lazy_localizer(name: str, module: str) -> None:
    """Name a localizer whose ``module`` (which registers ``name`` with :func:`register_localizer`) is imported only
    when the first one is created (:func:`localizer_class`)."""
    if name in _REGISTRY or name in _LAZY:
        raise LocalizerError(f"localizer name registered twice: {name!r}")
    _LAZY[name] = module


def available_localizers() -> list[str]:
    """Every registered name, imported or not."""
    return sorted({*_REGISTRY, *_LAZY})


def localizer_class(name: str) -> Callable[..., Localizer]:
    """The factory registered as ``name``, importing its module first when it was registered lazily."""
    module = _LAZY.get(name)
    if module is not None and name not in _REGISTRY:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise LocalizerError(f"localizer {name!r} is not usable here: importing {module} failed: {exc}") from exc
        if name not in _REGISTRY:
            raise LocalizerError(f"localizer {name!r}: importing {module} did not register it")
    try:
        return _REGISTRY[name]
    except KeyError:
        raise LocalizerError(f"unknown localizer {name!r}; available: {', '.join(available_localizers())}") from None


def create_localizer(name: str, **options: object) -> Localizer:
    """Build a registered localizer; unknown names and options raise :class:`LocalizerError`."""
    factory = localizer_class(name)
    try:
        return factory(**options)
    except TypeError as exc:
        raise LocalizerError(f"bad options for localizer {name!r}: {exc}") from exc
