"""STATUSTEXT pacing: a flapping track must not flood the pilot's screen.

:class:`StatusTextLimiter` decides whether a text goes out now. At most one text every ``min_interval_s``; the same
text (and severity) again within ``repeat_s`` of its last sending is dropped; a text held back by the interval is
kept as the pending one (the newest replaces an older one, which is then dropped, so after a burst the pilot sees
where the track ended up, not every step) and goes out from :meth:`poll` once the interval has passed, unless by then
it repeats the last text sent. The clock is passed in (seconds, monotonic), so the policy is tested without waiting.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StatusText:
    text: str
    warning: bool = False


class StatusTextLimiter:
    """``offer(text, now_s)`` -> the :class:`StatusText` to send now, or ``None``; ``poll(now_s)`` -> a pending one
    that may go now, or ``None``. ``sent`` / ``suppressed`` count the texts."""

    def __init__(self, min_interval_s: float = 1.0, repeat_s: float = 30.0):
        if not min_interval_s >= 0 or not repeat_s >= 0:
            raise ValueError(f"intervals must be >= 0, got {min_interval_s} and {repeat_s}")
        self.min_interval_s = float(min_interval_s)
        self.repeat_s = float(repeat_s)
        self._last_any_s: float | None = None
        self._last_sent: dict[StatusText, float] = {}
        self._last_text: StatusText | None = None
        self._pending: StatusText | None = None
        self.sent = 0
        self.suppressed = 0

    def _repeat(self, item: StatusText, now_s: float) -> bool:
        t = self._last_sent.get(item)
        return t is not None and now_s - t < self.repeat_s

    def _release(self, item: StatusText, now_s: float) -> StatusText:
        self._last_any_s = now_s
        self._last_sent[item] = now_s
        self._last_text = item
        self.sent += 1
        return item

    def offer(self, text: str, now_s: float, warning: bool = False) -> StatusText | None:
        item = StatusText(text, warning)
        if self._repeat(item, now_s):
            self.suppressed += 1
            if self._pending is not None and self._pending != item and item == self._last_text:
                self._pending = None  # back where the last text left it: the pending step is moot
                self.suppressed += 1
            return None
        if self._last_any_s is not None and now_s - self._last_any_s < self.min_interval_s:
            if self._pending is not None:
                self.suppressed += 1
            self._pending = item
            return None
        self._pending = None
        return self._release(item, now_s)

    def poll(self, now_s: float) -> StatusText | None:
        item = self._pending
        if item is None or (self._last_any_s is not None and now_s - self._last_any_s < self.min_interval_s):
            return None
        self._pending = None
        if self._repeat(item, now_s):
            self.suppressed += 1
            return None
        return self._release(item, now_s)
