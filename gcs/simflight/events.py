"""Scripted events of a simulated flight: a vehicle killed, a goal changed, a vehicle switched
to HOLD by someone else (another GCS speaking raw MAVLink), each at a given station time.

`run_events` plays them against the station and the simulated fleet through two narrow
Protocols, so this module imports neither `gcs.station` nor `sim`.
"""

from __future__ import annotations

import asyncio
import logging
import os
import socket
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy.typing as npt

logger = logging.getLogger(__name__)

PX4_MAIN_AUTO = 4
PX4_SUB_AUTO_LOITER = 3
"""PX4's custom mode of HOLD: main mode AUTO, sub mode LOITER."""
OTHER_GCS_SYSTEM_ID = 250
OTHER_GCS_COMPONENT_ID = 190


@dataclass(frozen=True)
class Kill:
    """At station time t [s], simulated vehicle `drone` goes silent and freezes."""

    t: float
    drone: int


@dataclass(frozen=True)
class SetGoal:
    """At station time t [s], drone `drone` is sent to `goal` [m] (fleet frame)."""

    t: float
    drone: int
    goal: tuple[float, float, float]


@dataclass(frozen=True)
class SwitchToHold:
    """At station time t [s], someone else (a pilot, another GCS) switches vehicle `drone` to
    HOLD with a MAVLink DO_SET_MODE: for the station, the vehicle left offboard by itself."""

    t: float
    drone: int


Event = Kill | SetGoal | SwitchToHold


@dataclass
class EventLog:
    """When each event was played, in station time [s].

    Attributes:
        killed: Drone -> time it was killed.
        switched: Drone -> time it was switched to HOLD.
        goals: (time, drone, goal [m]) of each goal change.
    """

    killed: dict[int, float] = field(default_factory=dict)
    switched: dict[int, float] = field(default_factory=dict)
    goals: list[tuple[float, int, tuple[float, float, float]]] = field(default_factory=list)


class StationControl(Protocol):
    """What the events need of the ground station."""

    def time(self) -> float: ...

    def set_goal(self, i: int, goal: npt.ArrayLike) -> None: ...


class FleetControl(Protocol):
    """What the events need of the simulated fleet."""

    def kill(self, i: int) -> None: ...

    def address(self, i: int) -> tuple[str, int]: ...


def hold_command(system_id: int) -> bytes:
    """A MAVLink 2 COMMAND_LONG DO_SET_MODE (PX4 AUTO.LOITER = HOLD) for `system_id`, sent as
    another GCS (system `OTHER_GCS_SYSTEM_ID`) would."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import common as mavlink2

    mav = mavlink2.MAVLink(None, srcSystem=OTHER_GCS_SYSTEM_ID, srcComponent=OTHER_GCS_COMPONENT_ID)
    msg = mavlink2.MAVLink_command_long_message(
        system_id,
        1,
        mavlink2.MAV_CMD_DO_SET_MODE,
        0,
        float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
        PX4_MAIN_AUTO,
        PX4_SUB_AUTO_LOITER,
        0,
        0,
        0,
        0,
    )
    return bytes(msg.pack(mav))


def send_hold(address: tuple[str, int], system_id: int) -> None:
    """Send `hold_command(system_id)` over UDP to the vehicle listening at `address`."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(hold_command(system_id), address)


async def run_events(
    station: StationControl, fleet: FleetControl, events: Sequence[Event], log: EventLog
) -> None:
    """Play `events` in time order at their station times, recording each in `log`."""
    for event in sorted(events, key=lambda e: e.t):
        delay = event.t - station.time()
        if delay > 0:
            await asyncio.sleep(delay)
        now = station.time()
        if isinstance(event, Kill):
            logger.warning("sim: killing vehicle %d at t=%.2f s", event.drone, now)
            fleet.kill(event.drone)
            log.killed[event.drone] = now
        elif isinstance(event, SwitchToHold):
            logger.warning("sim: switching vehicle %d to HOLD at t=%.2f s", event.drone, now)
            send_hold(fleet.address(event.drone), event.drone + 1)
            log.switched[event.drone] = now
        else:
            station.set_goal(event.drone, event.goal)
            log.goals.append((now, event.drone, event.goal))
