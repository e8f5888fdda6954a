"""One vehicle's attitude + thrust setpoints through MAVSDK's offboard plugin, and their end.

`OffboardAsync.set_attitude` only queues a MAVLink message, so `send` calls the ctypes plugin
the asyncio wrapper holds (`OffboardAsync._plugin`) directly from the 50 Hz streamer rather
than through a thread-pool executor. MAVSDK keeps re-sending the last setpoint at 20 Hz;
`release` ends that by destroying the plugin (`Offboard.stop` would also ask for HOLD, fighting
a failsafe that chose LAND or RTL), and `reopen` makes a new one when the station takes the
vehicle back. `release` may come from another thread (a loop watchdog's) while the loop sends:
a lock guards the plugin.
"""

from __future__ import annotations

import logging
import math
import threading
from typing import Any

logger = logging.getLogger(__name__)


class OffboardStream:
    """Vehicle `index`'s offboard plugin (none until `open`)."""

    def __init__(self, index: int) -> None:
        self.index = index
        self.plugin: Any = None  # OffboardAsync: start, stop (awaited by the link)
        self._sync: Any = None  # its ctypes plugin: set_attitude; None once released
        self._attitude: Any = None
        self._lock = threading.Lock()

    @property
    def is_open(self) -> bool:
        """Setpoints can be sent (opened and not released)."""
        return self._sync is not None

    def open(self, system: Any) -> None:
        """The plugin for MAVSDK `system` (once connected)."""
        from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync

        self._attitude = Attitude
        with self._lock:
            self.plugin = OffboardAsync(system)
            self._sync = self.plugin._plugin

    def reopen(self, system: Any) -> None:
        """A new plugin after a `release`, so that setpoints can flow again."""
        if self._sync is None:
            self.open(system)

    def send(self, roll: float, pitch: float, yaw: float, thrust: float) -> bool:
        """One setpoint: angles [rad], thrust as the autopilot takes it; False if released or
        refused (logged, never fatal)."""
        attitude = self._attitude(math.degrees(roll), math.degrees(pitch), math.degrees(yaw),
                                  float(thrust))  # fmt: skip
        with self._lock:
            if self._sync is None:  # released meanwhile (the watchdog's thread)
                return False
            try:
                self._sync.set_attitude(attitude)
            except Exception as e:
                logger.debug("vehicle %d: setpoint refused: %s", self.index, e)
                return False
        return True

    def release(self, reason: str) -> bool:
        """No setpoint any more, MAVSDK's re-sending included; True if it was streaming."""
        with self._lock:
            plugin, self._sync = self._sync, None
        if plugin is None:
            return False
        try:
            plugin.destroy()
        except Exception as e:
            logger.debug("vehicle %d: releasing offboard after %s: %s", self.index, reason, e)
        return True

    def close(self) -> None:
        """Destroy the plugin (before the MAVSDK instance: an offboard plugin left to the
        garbage collector after its Mavsdk was destroyed corrupts the heap at exit)."""
        with self._lock:
            plugin, self.plugin, self._sync = self.plugin, None, None
        if plugin is not None:
            try:
                plugin.destroy()  # idempotent
            except Exception as e:
                logger.debug("vehicle %d: plugin destroy: %s", self.index, e)
