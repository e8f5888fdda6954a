"""Virtual time for asyncio tests: an event loop whose clock jumps to the next timer.

`run_virtual(main)` runs `main(clock)` on a loop whose time is `clock`: whenever every task is
waiting, the clock advances by what the loop would have slept, so a 10 s flight takes
milliseconds and every run is the same. Code under test must take its clock from the loop (or
be handed `clock`) and must not wait on threads, whose results would race the jumps.
"""

from __future__ import annotations

import asyncio
import selectors
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

T = TypeVar("T")

EPOCH = 1000.0
"""[s] Virtual clock at the start of a run."""


class VirtualClock:
    """A monotonic clock [s] that only moves when the event loop is idle."""

    def __init__(self, now: float = EPOCH) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


class _JumpingSelector(selectors.DefaultSelector):
    """Polls instead of waiting, and advances the clock by the time it would have waited."""

    def __init__(self, clock: VirtualClock) -> None:
        super().__init__()
        self.clock = clock

    def select(self, timeout: float | None = None) -> list[Any]:
        events = super().select(0)
        if not events and timeout is not None and timeout > 0:
            self.clock.now += timeout
        return events


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An event loop on a `VirtualClock`."""

    def __init__(self, clock: VirtualClock) -> None:
        super().__init__(_JumpingSelector(clock))
        self.clock = clock

    def time(self) -> float:
        return self.clock.now


def run_virtual(main: Callable[[VirtualClock], Coroutine[Any, Any, T]]) -> T:
    """Run `main(clock)` to completion on a fresh virtual-time loop."""
    clock = VirtualClock()
    loop = VirtualTimeLoop(clock)
    try:
        return loop.run_until_complete(main(clock))
    finally:
        loop.close()
