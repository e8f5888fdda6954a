"""Before the flight: which vehicles may fly (the flight area's start check, `area_check`) and
the take-off of those standing on the ground. Fleet frame [m]."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Sequence

import numpy as np

from gcs.config.vehicles import VehicleConfig
from gcs.exceptions import GcsError
from gcs.station import area_check
from gcs.station.fleet_state import FleetState
from gcs.vehicles.session import VehicleSession
from planner.scenarios.scenario import Scenario

logger = logging.getLogger(__name__)

LANDED_STATE_WAIT = 5.0
"""[s] The start waits at most this long for every vehicle's landed state (EXTENDED_SYS_STATE)
before it decides which are on the ground: on a loaded machine it can come a second after the
vehicle's first position, and a hovering vehicle taken for a landed one is sent a take-off
(seen: five companions starting at once; two vehicles flew to 0.5 m above home, one down
through the vehicle below it)."""
POLL = 0.05


async def landed_states_known(links: Sequence[VehicleSession],
                              timeout: float = LANDED_STATE_WAIT) -> None:
    """Until every vehicle reports its landed state, or `timeout` [s] (those still unknown
    are then logged, and taken for landed)."""
    for _ in range(int(timeout / POLL) + 1):
        unknown = [link.index for link in links if link.telemetry.landed_state == "UNKNOWN"]
        if not unknown:
            return
        await asyncio.sleep(POLL)
    logger.warning("vehicles %s: no landed state within %.1f s: taken for landed", unknown,
                   timeout)


def ground_outside_area(
    scenario: Scenario,
    fleet: FleetState,
    links: Sequence[VehicleSession],
    vehicles: Sequence[VehicleConfig],
) -> None:
    """Keep on the ground every vehicle outside the flight area (`area_check`).

    Raises:
        GcsError: none is left to fly.
    """
    world = scenario.planner.world
    for i, (link, vehicle) in enumerate(zip(links, vehicles)):
        position, _ = fleet.state_of(i)
        height = vehicle.takeoff_height
        start = float(scenario.drones[i].start[2])
        to = start if height is None else float(position[2]) + height
        why = area_check.refusal(world, position, link.telemetry.airborne, to)
        if why is not None:
            fleet.on_outside_area(i, why)
    if not fleet.any_active():
        raise GcsError("every vehicle is outside the flight area ([world]): nothing to fly")


async def take_off(
    i: int, link: VehicleSession, vehicle: VehicleConfig, start: np.ndarray, ground: np.ndarray
) -> None:
    """Arm vehicle i and take it off to its start height if it is on the ground (`ground`: where
    it stands, its home)."""
    if link.telemetry.airborne:
        return
    z_home = float(ground[2]) if np.isfinite(ground[2]) else float(vehicle.offset[2])
    height = vehicle.takeoff_height
    altitude = float(start[2] - z_home) if height is None else height
    logger.info("vehicle %d: on the ground, taking off to %.2f m", i, altitude)
    await link.arm()
    await link.takeoff(max(altitude, 0.5))
