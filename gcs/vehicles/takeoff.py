"""Waiting for a PX4 takeoff to finish: in the air, out of TAKEOFF and climbing no more.

PX4 climbs to its takeoff altitude above home (where its estimate was at arming, which drifts
+-0.2 m from the local origin on the ground) and switches TAKEOFF -> HOLD on the way (seen at
1.4 of 2 m), HOLD finishing the climb. The height is the local z since the takeoff command
(MAVSDK's relative altitude jumps by metres with PX4 SITL, so it is not used).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable

from gcs.exceptions import VehicleCommandError
from gcs.vehicles.session import Telemetry

logger = logging.getLogger(__name__)

TAKEOFF_TOLERANCE = 0.3
"""[m] A vehicle at rest this close below its takeoff height above home is airborne."""

TAKEOFF_START_TIMEOUT = 5.0
"""[s] A vehicle still on the ground, never in TAKEOFF, this long after the command is asked
again (once)."""

TAKEOFF_SETTLED_SPEED = 0.1
"""[m/s] A takeoff is over once the vertical speed is below this."""


async def wait_airborne(
    index: int,
    telemetry: Telemetry,
    clock: Callable[[], float],
    z_home: float,
    altitude: float,
    timeout: float,
    ask_again: Callable[[], Awaitable[None]],
) -> tuple[float, str]:
    """Wait until vehicle `index` is done taking off to `altitude` [m] above `z_home` (its
    local NED z [m] at the command); returns its height above home [m] and its mode then.

    Done is: in the air, out of TAKEOFF, climbing no more (`TAKEOFF_SETTLED_SPEED`), and
    either seen in TAKEOFF or within `TAKEOFF_TOLERANCE` of the height (a mode change
    missed). A vehicle still on the ground, never in TAKEOFF, after `TAKEOFF_START_TIMEOUT`
    is asked once more (`ask_again`: arm and take off).

    Raises:
        VehicleCommandError: not there within `timeout` [s]: the message says what was seen
            (mode, landed state, height above home, vertical speed).
    """
    started = clock()
    deadline = started + timeout
    climbing_seen = retried = False
    while True:
        tel = telemetry
        mode = tel.flight_mode
        climbing_seen = climbing_seen or mode == "TAKEOFF"
        if (
            not climbing_seen
            and not retried
            and tel.landed_state == "ON_GROUND"
            and clock() > started + TAKEOFF_START_TIMEOUT
        ):
            # PX4 acknowledges a takeoff it then drops, e.g. when its landing detector
            # disarms it just after a landing: arm and ask once more
            retried = True
            logger.warning(
                "vehicle %d: still %s on the ground (armed %s) %.0f s after the takeoff "
                "command: arming and asking again",
                index, mode, tel.armed, TAKEOFF_START_TIMEOUT,
            )  # fmt: skip
            await ask_again()
        height = z_home - float(tel.position_ned[2])
        climb = -float(tel.velocity_ned[2])
        in_air = tel.landed_state == "IN_AIR"
        if (
            in_air
            and mode != "TAKEOFF"
            and abs(climb) < TAKEOFF_SETTLED_SPEED
            and (climbing_seen or height >= altitude - TAKEOFF_TOLERANCE)
        ):
            break
        if clock() > deadline:
            raise VehicleCommandError(
                index,
                "takeoff",
                f"not {altitude:.2f} m above home after {timeout:g} s: saw mode {mode}, "
                f"landed state {tel.landed_state}, {height:.2f} m above home, climbing at "
                f"{climb:.2f} m/s" + ("" if climbing_seen else ", never in TAKEOFF"),
            )
        await asyncio.sleep(0.1)
    return height, mode
