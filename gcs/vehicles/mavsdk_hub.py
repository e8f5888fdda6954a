"""MAVSDK instances: one shared by many vehicle links, and MAVSDK's log lines routed to logging."""

from __future__ import annotations

import asyncio
import logging
import time
from typing import Any

_mavsdk_logs_routed = False


def route_mavsdk_logs() -> None:
    """Send MAVSDK's own log lines (printed to stdout by default) to the "mavsdk" logger."""
    global _mavsdk_logs_routed
    if _mavsdk_logs_routed:
        return
    from mavsdk import LogLevel, log_subscribe

    mavsdk_logger = logging.getLogger("mavsdk")
    levels = {
        LogLevel.DEBUG: logging.DEBUG,
        LogLevel.INFO: logging.INFO,
        LogLevel.WARN: logging.WARNING,
        LogLevel.ERROR: logging.ERROR,
    }

    def handler(level: Any, message: str, file: str | None, line: int) -> bool:
        mavsdk_logger.log(levels.get(level, logging.INFO), "%s", message)
        return True  # handled: do not print

    log_subscribe(handler)
    _mavsdk_logs_routed = True


class MavsdkHub:
    """One MAVSDK instance for one MAVLink network (`gcs.config.fleet.MavlinkNetwork`): a
    system-id namespace, its systems told apart by system id.

    Measured on this 2-core machine with 24 simulated vehicles streaming telemetry: one shared
    instance costs 0.28 of a core (simulator included), one instance per vehicle 0.43, each
    instance running its own I/O and callback threads. The station uses a hub by default.

    Args:
        connections: URLs opened with the first `system` call (besides the one it names).
        station_system_id: The station's own system id on this network.
    """

    def __init__(
        self, connections: tuple[str, ...] = (), station_system_id: int | None = None
    ) -> None:
        self.connections = connections
        self.station_system_id = station_system_id
        self._sdk: Any = None
        self._urls: set[str] = set()

    async def _instance(self) -> Any:
        if self._sdk is None:
            from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

            route_mavsdk_logs()
            config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            if self.station_system_id is not None:
                config.system_id = self.station_system_id
            self._sdk = Mavsdk(config)
        return self._sdk

    async def system(self, url: str, system_id: int, timeout: float) -> Any:
        """The autopilot with `system_id` on this network (its connections and `url`, each
        opened once), or None.

        Raises:
            OSError: MAVSDK could not open a connection (`MavsdkConnectionError` is one).
        """
        sdk = await self._instance()
        for connection in (*self.connections, url):
            if connection not in self._urls:
                try:
                    await sdk.add_any_connection(connection)
                except Exception as e:
                    raise OSError(f"MAVSDK could not open {connection}: {e}") from e
                self._urls.add(connection)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for system in await sdk.get_systems():
                if await system.get_system_id() == system_id and await system.has_autopilot():
                    return system
            await asyncio.sleep(0.1)
        return None

    def close(self) -> None:
        """Destroy the instance (after every link using it has stopped)."""
        if self._sdk is not None:
            sdk, self._sdk = self._sdk, None
            sdk.destroy()
        self._urls.clear()
