"""The evaluation's exception, in a module of its own so that registering ``navsvc eval`` (:mod:`.cli`) imports
neither NumPy nor OpenCV."""

from __future__ import annotations

from ..errors import NavsvcError


class EvalError(NavsvcError):
    """An evaluation input (dataset, option) is unusable."""
