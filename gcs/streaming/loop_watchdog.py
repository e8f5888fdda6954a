"""A watchdog outside the event loop: stops the offboard streams of a stalled streamer.

MAVSDK's offboard plugin re-sends the last setpoint at about 20 Hz from its own C++ thread. If
the setpoint streamer's event loop blocks (a long GC, a blocking call), the vehicles keep
flying that stale attitude open loop (0.8 m/s seen over 2 s) and their own offboard-loss
failsafe never fires. The streamer `feed`s this watchdog at every tick that sent a setpoint;
its thread checks the time since the last feed and, past `timeout`, calls `on_stall` from the
thread (the links then destroy their offboard plugins, which ends the re-sending), so each
vehicle's own failsafe (PX4: COM_OF_LOSS_T, then COM_OBL_RC_ACT = Hold, which the station
sets) takes over. It trips once per
stall; `tripped` says whether it did. Once every stream has ended (`idle`) there is nothing to
watch.

Its clock is the real monotonic clock, not the station's (possibly virtual) one: a stall is a
wall-time event. Feeding costs one attribute store.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

logger = logging.getLogger(__name__)

STALL_TIMEOUT = 0.5
"""[s] Without a fresh setpoint for this long the station counts as stalled."""


class LoopWatchdog:
    """A thread that calls `on_stall(silence [s])` once the feeds stop for `timeout` [s]."""

    def __init__(self, timeout: float, on_stall: Callable[[float], None]) -> None:
        self.timeout = timeout
        self.on_stall = on_stall
        self.tripped = False
        self.stalls = 0
        self._last_feed = time.monotonic()
        self._armed = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def feed(self) -> None:
        """A fresh setpoint was produced (called from the event loop)."""
        self._last_feed = time.monotonic()
        self._armed = True

    def idle(self) -> None:
        """No setpoint is due any more (every stream ended): nothing to watch until a feed."""
        self._armed = False

    def start(self) -> None:
        if self._thread is not None:
            return
        self.feed()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="loop-watchdog", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread (from the loop; returns within a check period)."""
        thread, self._thread = self._thread, None
        if thread is not None:
            self._stop.set()
            thread.join(max(self.timeout, 1.0))

    def _run(self) -> None:
        period = self.timeout / 5
        while not self._stop.wait(period):
            silence = time.monotonic() - self._last_feed
            if not self._armed:
                continue
            if silence > self.timeout and not self.tripped:
                self.tripped = True
                self.stalls += 1
                logger.error(
                    "setpoint streamer stalled: no fresh setpoint for %.2f s: offboard streams "
                    "stopped, the vehicles' own offboard-loss failsafe takes over",
                    silence,
                )
                try:
                    self.on_stall(silence)
                except Exception:  # the thread must survive to watch the next stall
                    logger.exception("stopping the offboard streams after a stall failed")
            elif silence <= self.timeout and self.tripped:
                self.tripped = False
