"""Log lines that can repeat, at most once per period each (shared by the station and the sim).

A message that fires every replan, every 50 ms health check or on every bad packet would fill
the log (a 2000 packets/s flood wrote 27 MB); `Throttle` lets the first one through, drops the
repeats of the same key for `period` seconds and says how many it dropped with the next one.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Hashable
from typing import Any


class Throttle:
    """Rate-limits `logger`'s repeating messages, per key.

    Args:
        logger: Where the lines go.
        period: At most one line per key per this many seconds [s].
        clock: Monotonic clock [s] (injectable for tests).
    """

    def __init__(
        self,
        logger: logging.Logger,
        period: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.logger = logger
        self.period = period
        self.clock = clock
        self._last: dict[Hashable, float] = {}
        self._dropped: dict[Hashable, int] = {}

    def log(self, level: int, key: Hashable, msg: str, *args: Any, **kwargs: Any) -> bool:
        """Log `msg % args` unless `key` was logged less than `period` ago; True if logged."""
        now = self.clock()
        last = self._last.get(key)
        if last is not None and now - last < self.period:
            self._dropped[key] = self._dropped.get(key, 0) + 1
            return False
        self._last[key] = now
        dropped = self._dropped.pop(key, 0)
        if dropped:
            msg += " (%d more like this in the last %.0f s)"
            args = (*args, dropped, now - last if last is not None else self.period)
        self.logger.log(level, msg, *args, **kwargs)
        return True

    def warning(self, key: Hashable, msg: str, *args: Any, **kwargs: Any) -> bool:
        return self.log(logging.WARNING, key, msg, *args, **kwargs)

    def error(self, key: Hashable, msg: str, *args: Any, **kwargs: Any) -> bool:
        return self.log(logging.ERROR, key, msg, *args, **kwargs)

    def info(self, key: Hashable, msg: str, *args: Any, **kwargs: Any) -> bool:
        return self.log(logging.INFO, key, msg, *args, **kwargs)
