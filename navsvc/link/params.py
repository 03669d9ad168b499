"""A small MAVLink parameter set and the PARAM protocol over it (PARAM_REQUEST_LIST / _READ / PARAM_SET ->
PARAM_VALUE; https://mavlink.io/en/services/parameter.html).

Every value is a ``MAV_PARAM_TYPE_REAL32`` (integers and switches are sent as their float value, which both the
C-cast and the bytewise encodings read the same for REAL32), so a ground station needs no type table. A read-only
parameter, a value out of range or not finite is refused the protocol's way: the PARAM_VALUE answering the
PARAM_SET carries the value unchanged. A name or index that does not exist gets no answer (the protocol's rule; the
requester times out).
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink2

from ..errors import LinkError

log = logging.getLogger(__name__)

PARAM_ID_LEN = 16
REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32


@dataclass(frozen=True)
class Param:
    """One parameter: ``name`` (<= 16 ASCII characters), ``get`` its current value, ``set`` (``None``: read-only)
    applies a new one within ``[lo, hi]``; ``integer`` values are rounded to whole numbers first."""

    name: str
    get: Callable[[], float]
    set: Callable[[float], None] | None = None
    lo: float = -math.inf
    hi: float = math.inf
    integer: bool = False
    doc: str = ""

    def __post_init__(self) -> None:
        if not 1 <= len(self.name) <= PARAM_ID_LEN or not self.name.isascii() or not self.name.isprintable():
            raise LinkError(f"parameter name must be 1..{PARAM_ID_LEN} printable ASCII characters, got {self.name!r}")


def _param_id(raw) -> str:
    text = raw.decode("ascii", "replace") if isinstance(raw, (bytes, bytearray)) else str(raw)
    return text.split("\0", 1)[0]


class ParamServer:
    """Answers the PARAM protocol for ``params`` on ``connection`` (a :class:`navsvc.link.MavlinkConnection`):
    :meth:`on_message` is its listener. ``counters``: ``param_sets`` applied, ``param_refused``."""

    def __init__(self, connection, params: list[Param]):
        names = [p.name for p in params]
        if len(set(names)) != len(names):
            raise LinkError(f"duplicate parameter names in {names}")
        self.connection = connection
        self.params = list(params)
        self._index = {p.name: i for i, p in enumerate(self.params)}
        self._lock = threading.Lock()
        self.param_sets = 0
        self.param_refused = 0

    def value(self, name: str) -> float:
        return float(self.params[self._index[name]].get())

    def _for_us(self, msg) -> bool:
        c = self.connection
        return msg.target_system in (0, c.system_id) and msg.target_component in (0, c.component_id)

    def _send_value(self, index: int) -> None:
        p = self.params[index]
        c = self.connection
        c.send(c.codec.param_value_encode(p.name.encode("ascii"), float(p.get()), REAL32, len(self.params), index))

    def on_message(self, msg) -> None:
        kind = msg.get_type()
        if kind not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET") or not self._for_us(msg):
            return
        if kind == "PARAM_REQUEST_LIST":
            for i in range(len(self.params)):
                self._send_value(i)
            return
        if kind == "PARAM_REQUEST_READ":
            i = msg.param_index if msg.param_index >= 0 else self._index.get(_param_id(msg.param_id), -1)
            if 0 <= i < len(self.params):
                self._send_value(i)
            else:
                log.info("PARAM_REQUEST_READ for unknown parameter %r (index %d): not answered",
                         _param_id(msg.param_id), msg.param_index)
            return
        name = _param_id(msg.param_id)
        i = self._index.get(name)
        if i is None:
            log.info("PARAM_SET of unknown parameter %r: not answered", name)
            return
        with self._lock:
            self._apply(self.params[i], float(msg.param_value))
        self._send_value(i)

    def _apply(self, p: Param, value: float) -> None:
        why = None
        if p.set is None:
            why = "read-only"
        elif not math.isfinite(value) or not p.lo <= value <= p.hi:
            why = f"outside [{p.lo:g}, {p.hi:g}]"
        if why is not None:
            self.param_refused += 1
            log.warning("PARAM_SET %s = %g refused: %s", p.name, value, why)
            return
        p.set(float(round(value)) if p.integer else value)
        self.param_sets += 1
        log.warning("PARAM_SET %s = %g", p.name, p.get())
