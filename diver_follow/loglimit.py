"""Rate-limited logging for lines that can repeat at message rate. ROS-free.

A node under a flood of bad input (or a state that flips at message rate) must not write
a line per message. :class:`LogLimiter` lets one line per *key* through per ``period``
seconds; the lines held back are counted, and the next line of that key (or ``flush()``,
which a node calls from a slow timer) says how many were suppressed, so the newest state
always reaches the log within about one period.
"""

from __future__ import annotations

import time
import warnings
from contextlib import contextmanager
from typing import Callable, Iterator

__all__ = ["LogLimiter"]


class LogLimiter:
    """``emit(level, text)`` at most once per ``period`` (s) per key.

    ``log(level, key, text)``: ``level`` is passed through (e.g. "info", "warning").
    ``clock`` returns seconds (default ``time.monotonic``). ``suppressed`` counts every
    line held back, by key.
    """

    def __init__(self, emit: Callable[[str, str], None], period: float = 2.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._emit = emit
        self.period = float(period)
        self._clock = clock
        self._last: dict[str, float] = {}
        self._held: dict[str, tuple[str, str, int]] = {}   # key -> (level, text, count)
        self.suppressed: dict[str, int] = {}

    def log(self, level: str, key: str, text: str) -> bool:
        """Emit ``text`` now or hold it back; returns whether it was emitted."""
        now = self._clock()
        last = self._last.get(key)
        if last is not None and now - last < self.period:
            n = self._held.get(key, ("", "", 0))[2] + 1
            self._held[key] = (level, text, n)
            self.suppressed[key] = self.suppressed.get(key, 0) + 1
            return False
        held = self._held.pop(key, None)
        if held is not None:
            text = f"{text} ({_similar(held[2])} suppressed)"
        self._last[key] = now
        self._emit(level, text)
        return True

    def flush(self) -> None:
        """Emit the newest held-back line of every key whose period has passed."""
        now = self._clock()
        for key in list(self._held):
            if now - self._last.get(key, -float("inf")) >= self.period:
                level, text, n = self._held.pop(key)
                self._last[key] = now
                if n > 1:
                    text = f"{text} ({_similar(n - 1)} suppressed)"
                self._emit(level, text)

    @contextmanager
    def warnings_to_log(self, where: str) -> Iterator[None]:
        """Catch Python warnings (numpy's RuntimeWarnings) raised inside the block and log
        them through this limiter (level "warning", one key per warning text)."""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            yield
        for w in caught:
            msg = f"{where}: {w.category.__name__}: {w.message}"
            self.log("warning", msg, msg)


def _similar(n: int) -> str:
    return f"{n} similar line{'s' if n != 1 else ''}"
