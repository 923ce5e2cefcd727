"""Repeated log lines limited: one line per kind (logger, level, message) per interval, then the count of the rest."""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

MAX_KINDS = 1000
"""Kinds of line whose repeats are counted at once; beyond, the oldest kind is forgotten."""
SUMMARY = "iwip_repeat_summary"
"""The attribute that marks a record counting repeats (never limited itself)."""

Kind = tuple[str, int, str]


@dataclass
class _Window:
    """One kind's interval: when it began, the first line's text, the repeats left out since."""

    start: float
    text: str
    dropped: int = 0


class RepeatLimit(logging.Filter):
    """A filter letting through the first warning or error of each kind per ``interval`` s; the
    repeats left out are counted, on the next line of the kind or by :meth:`flush`. Lines below
    WARNING pass untouched. Memory: at most :data:`MAX_KINDS` kinds."""

    def __init__(self, interval: float, clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__()
        self.interval = interval
        self.clock = clock
        self.windows: OrderedDict[Kind, _Window] = OrderedDict()
        self.lock = threading.Lock()

    def _note(self, dropped: int) -> str:
        return f" [{dropped} more like this in {self.interval:g} s, not logged]"

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno < logging.WARNING or getattr(record, SUMMARY, False):
            return True
        kind = (record.name, record.levelno, str(record.msg))
        now = self.clock()
        with self.lock:
            window = self.windows.get(kind)
            if window is not None and now - window.start < self.interval:
                window.dropped += 1
                return False
            dropped = window.dropped if window is not None else 0
            self.windows[kind] = _Window(now, record.getMessage())
            self.windows.move_to_end(kind)
            while len(self.windows) > MAX_KINDS:
                self.windows.popitem(last=False)
        if dropped:
            record.msg = f"{record.getMessage()}{self._note(dropped)}"
            record.args = None
        return True

    def flush(self) -> int:
        """Log one line for each kind whose interval has ended with repeats left out; returns how many."""
        now = self.clock()
        due: list[tuple[Kind, _Window]] = []
        with self.lock:
            for kind, window in self.windows.items():
                if window.dropped and now - window.start >= self.interval:
                    due.append((kind, _Window(window.start, window.text, window.dropped)))
                    window.dropped = 0
        for (name, level, _), window in due:
            logging.getLogger(name).log(level, "%s%s", window.text, self._note(window.dropped), extra={SUMMARY: True})
        return len(due)


def _flush_every(limit: RepeatLimit) -> None:
    while True:
        time.sleep(limit.interval / 2)
        limit.flush()


def install(interval: float) -> RepeatLimit:
    """Limit the repeats of every line this process logs: the filter on each handler of the root
    logger (given one like Python's last-resort handler, message only to stderr, if it has none)
    and of uvicorn's loggers, and a daemon thread that counts the repeats of quiet kinds."""
    limit = RepeatLimit(interval)
    root = logging.getLogger()
    if not root.handlers:
        fallback = logging.StreamHandler(sys.stderr)
        fallback.setLevel(logging.WARNING)
        root.addHandler(fallback)
    for logger in (root, logging.getLogger("uvicorn"), logging.getLogger("uvicorn.access")):
        for handler in logger.handlers:
            handler.addFilter(limit)
    threading.Thread(target=_flush_every, args=(limit,), name="log-repeat-flush", daemon=True).start()
    return limit
