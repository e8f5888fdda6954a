"""Waiting until a vehicle can be flown, saying what it still lacks.

A heartbeat is not enough: ArduCopter answers at once but has no position estimate for about
40 s (GPS). The wait names the autopilot and the missing thing in the log, at once and then
whenever it changes or `READY_REPORT_PERIOD` has passed, and in the error at the end.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable

from gcs.vehicles.autopilots.base import Autopilot
from gcs.vehicles.autopilots.errors import VehicleNotReadyError
from gcs.vehicles.session import Telemetry

logger = logging.getLogger(__name__)

READY_REPORT_PERIOD = 10.0
"""[s] between two log lines of a vehicle that is still not ready."""
POLL_PERIOD = 0.05
"""[s] between two looks at the telemetry."""


async def wait_ready(
    index: int,
    autopilot: Autopilot,
    telemetry: Telemetry,
    follow_global: bool,
    timeout: float,
    clock: Callable[[], float],
) -> None:
    """Return once `autopilot.missing(telemetry, follow_global)` is None.

    Raises:
        VehicleNotReadyError: still missing something after `timeout` [s].
    """
    start = clock()
    reported, said = -float("inf"), ""
    while (missing := autopilot.missing(telemetry, follow_global)) is not None:
        now = clock()
        if now - start > timeout:
            raise VehicleNotReadyError(index, autopilot.name, missing, timeout)
        if missing != said or now - reported >= READY_REPORT_PERIOD:
            reported, said = now, missing
            logger.info(
                "vehicle %d (%s): heartbeat seen, %s (%.0f s of %g s)",
                index, autopilot.name, missing, now - start, timeout,
            )  # fmt: skip
        await asyncio.sleep(POLL_PERIOD)
