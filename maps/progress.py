"""Progress of a long job (map build, training, evaluation, replay), reported the same way by every command.

One :class:`Progress` per job: ``update(done, detail)`` after each item, ``finish(detail)`` at the end. Where the
lines go:

- not a terminal (CI logs, ``make demo > log``): one plain log line (logger ``maps.progress``, level INFO) every
  ``every_s`` seconds (default 10) and every ``every_n`` items if given, plus one after the first item and the
  final line; no control characters;
- a terminal (stderr is a TTY): one line rewritten in place (``\\r``) at most 5 times a second, ended by the final
  line;
- nothing when INFO is off for ``maps.progress``: the ``navsvc`` CLI turns it on by default, ``-q`` / ``--quiet``
  turns it off, and a library caller that never configured logging sees nothing.

A line: ``LABEL: DONE/TOTAL UNIT (PCT%), DETAIL, RATE UNIT/s, ETA …`` (``DETAIL`` is the caller's: fixes and
median error, loss, running RDS...). This module lives in ``maps``, the package every other one may import
(DESIGN.md), so that it needs nothing beyond the standard library.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, TextIO

log = logging.getLogger(__name__)

TTY_REFRESH_S = 0.2


def format_duration(seconds: float) -> str:
    """``42 s``, ``3 min 05 s``, ``2 h 07 min``; ``?`` for an unknown (negative or non-finite) duration."""
    if not seconds >= 0 or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {(s % 3600) // 60:02d} min"


class Progress:
    """Progress lines of one job of ``total`` items (``None``: unknown, no percentage or ETA)."""

    def __init__(self, label: str, total: int | None = None, unit: str = "items", *, every_s: float = 10.0,
                 every_n: int | None = None, start: int = 0, start_fraction: float | None = None,
                 stream: TextIO | None = None, clock: Callable[[], float] = time.monotonic):
        if not every_s > 0:
            raise ValueError(f"every_s must be > 0, got {every_s!r}")
        if every_n is not None and every_n < 1:
            raise ValueError(f"every_n must be >= 1, got {every_n!r}")
        self.label, self.total, self.unit, self.start = label, total, unit, start
        # how far the job already was when this process took it up (a resumed run): the ETA extrapolates only the
        # progress made since then
        if start_fraction is None:
            start_fraction = start / total if total else 0.0
        if not 0.0 <= start_fraction <= 1.0:
            raise ValueError(f"start_fraction must be in [0, 1], got {start_fraction!r}")
        self.start_fraction = float(start_fraction)
        self.every_s, self.every_n = float(every_s), every_n
        self._stream = stream if stream is not None else sys.stderr
        self._clock = clock
        self._t0 = clock()
        self._last_line_t = self._t0
        self._done = start
        self._tty_open = False
        self._first = True
        self.lines: list[str] = []  # the plain lines emitted (for tests and summaries)

    @property
    def enabled(self) -> bool:
        return log.isEnabledFor(logging.INFO)

    @property
    def tty(self) -> bool:
        isatty = getattr(self._stream, "isatty", None)
        return bool(isatty and isatty())

    def text(self, done: int, detail: str = "", fraction: float | None = None, final: bool = False) -> str:
        """The progress line for ``done`` items: rate over those done since the start, ETA from the remaining items
        or, given, from ``fraction`` (the job's own measure of how far it is, 0..1, e.g. a wall-time schedule); a resumed
        job's ETA comes from the progress made since ``start_fraction``."""
        elapsed = self._clock() - self._t0
        rate = (done - self.start) / elapsed if elapsed > 0 else 0.0
        if fraction is None and self.total:
            fraction = done / max(1, self.total)
        head = f"{self.label}: {done}/{self.total} {self.unit}" if self.total else f"{self.label}: {done} {self.unit}"
        parts = [head if fraction is None else f"{head} ({100 * fraction:.0f}%)"]
        if detail:
            parts.append(detail)
        parts.append(f"{rate:.2f} {self.unit}/s" if rate < 10 else f"{rate:.0f} {self.unit}/s")
        if final or (fraction is not None and fraction >= 1):
            parts.append(f"took {format_duration(elapsed)}")
        elif fraction is not None:
            made = fraction - self.start_fraction
            parts.append(f"ETA {format_duration(elapsed * (1 - fraction) / made) if made > 0 else '?'}")
        else:
            parts.append(f"{format_duration(elapsed)} so far")
        return ", ".join(parts)

    def update(self, done: int, detail: "str | Callable[[], str]" = "", fraction: float | None = None) -> None:
        """``done`` items finished; ``detail`` (or a callable returning it, called only when a line is due)."""
        self._done = done
        if not self.enabled:
            return
        now = self._clock()
        if self.tty:
            if now - self._last_line_t >= TTY_REFRESH_S:
                self._last_line_t = now
                self._write_tty(self.text(done, detail() if callable(detail) else detail, fraction))
            return
        due = self._first or now - self._last_line_t >= self.every_s or (
            self.every_n is not None and done % self.every_n == 0)
        if due:
            self._first = False
            self._last_line_t = now
            self._emit(self.text(done, detail() if callable(detail) else detail, fraction))

    def finish(self, detail: "str | Callable[[], str]" = "", done: int | None = None,
               fraction: float | None = None) -> None:
        """The final line (always, when enabled): ends the rewritten terminal line with a newline."""
        if done is not None:
            self._done = done
        if not self.enabled:
            return
        line = self.text(self._done, detail() if callable(detail) else detail, fraction, final=True)
        if self.tty:
            self._write_tty(line)
            self._stream.write("\n")
            self._stream.flush()
            self._tty_open = False
            self.lines.append(line)
        else:
            self._emit(line)

    def _emit(self, line: str) -> None:
        self.lines.append(line)
        log.info("%s", line)

    def _write_tty(self, line: str) -> None:
        self._stream.write(f"\r{line}\x1b[K")  # carriage return, the line, erase to its end
        self._stream.flush()
        self._tty_open = True

    def close(self) -> None:
        """End a terminal line left open (by an exception or a job stopped early) so what follows starts clean."""
        if self._tty_open:
            self._stream.write("\n")
            self._stream.flush()
            self._tty_open = False

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _bytes_under(folder: Path, prefix: str) -> int:
    total = 0
    for p in folder.glob(f"{prefix}*"):
        try:
            total += p.stat().st_size
        except OSError:  # written and removed between the listing and the stat (a temporary file)
            pass
    return total


@contextmanager
def watching_files(label: str, out: Path, tick_s: float = 1.0, **kwargs) -> Iterator[Progress]:
    """Progress of one call we cannot hook into (GDAL writing a COG): megabytes written so far to ``out`` and its
    temporary siblings (``out.*``: overviews first), in the job's lines, from a thread that looks every ``tick_s``."""
    out = Path(out)
    progress = Progress(label, None, "MB", **kwargs)
    stop = threading.Event()

    def look() -> None:
        while not stop.wait(tick_s):
            progress.update(_bytes_under(out.parent, out.name) // 2**20)

    watcher = threading.Thread(target=look, name="progress-watch", daemon=True)
    watcher.start()
    try:
        yield progress
    finally:
        stop.set()
        watcher.join()
        progress.close()
    progress.finish(done=_bytes_under(out.parent, out.name) // 2**20)
