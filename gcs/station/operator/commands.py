"""An operator's commands to the flying fleet: hold, land, resume, a new goal; one outcome per
vehicle (a fleet command never stops at the first vehicle that refuses).

- **hold** / **land**: the vehicle is taken out of the flight as a failsafe one is (no more
  setpoints, planned around from where it is at each replan, `FleetState.set_aside`), then
  commanded HOLD (PX4: offboard stopped, so it brakes and holds) or LAND. Vehicles in every
  flown state are taken; a held one can still be landed.
- **resume**: a vehicle the operator held, slower than `RESUME_SPEED`, is flown again: it holds
  where it is (`FleetState.rejoin`), its setpoint stream restarts, and after
  `RESUME_STREAM_LEAD` it is switched back to offboard; the next replan plans it from its
  measured state (its committed motion is braking from it, as at the start), while the others
  planned around it where it stood. A vehicle that refuses offboard is held again. A vehicle
  in its failsafe, lost, landing or held by someone else is never resumed (not fought).
- **goal**: the same checks and the same path as a goal put over zenoh
  (`gcs.station.operator.goals`), then `GroundStation.set_goal`.

Commands are taken only while the station flies (`OperatorCommandError` otherwise). Each
outcome is logged and recorded in `StationLog.operator_commands`.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from gcs.exceptions import GcsError, OperatorCommandError
from gcs.station.operator.goals import apply_goal, check_drone, check_goal
from gcs.vehicles.session import FLOWN_STATES, LinkState

if TYPE_CHECKING:
    from gcs.station.ground_station import GroundStation

logger = logging.getLogger(__name__)

RESUME_SPEED = 0.2
"""[m/s] A held vehicle is resumed only below this speed (braking from it takes 2 cm at 1 m/s^2),
so that the others, which planned around it where it stood, stay clear of it."""
RESUME_STREAM_LEAD = 0.3
"""[s] Setpoints are streamed this long before offboard is asked for again (as at the start)."""
FLEET_COMMANDS = ("hold", "land", "resume")


@dataclass(frozen=True)
class Outcome:
    """What one vehicle did with a command: `ok`, and the new state or why not."""

    vehicle: int
    ok: bool
    detail: str

    def as_dict(self) -> dict[str, Any]:
        return {"vehicle": self.vehicle, "ok": self.ok, "detail": self.detail}


class OperatorCommands:
    """The operator's commands to `station`'s vehicles."""

    def __init__(self, station: GroundStation) -> None:
        self.station = station
        self.held: set[int] = set()
        """Vehicles the operator holds (the ones `resume` may fly again)."""

    def _check_flying(self, command: str) -> None:
        state = self.station.state
        if state != "flying":
            raise OperatorCommandError(
                command,
                f"the station is {state}, not flying: commands are taken during the flight "
                "(stop `serve` or `sim` with Ctrl-C to hold the fleet)",
            )

    def vehicles(self, which: str | Sequence[object]) -> list[int]:
        """The vehicle indices `which` names: "all", or a list of indices (ValueError)."""
        if which == "all":
            return list(range(self.station.size))
        if isinstance(which, str) or not isinstance(which, Sequence):
            raise ValueError('expected "all" or a list of vehicle indices')
        ids = []
        for v in which:
            if not isinstance(v, int) or isinstance(v, bool):
                raise ValueError(f"vehicle {v!r}: expected an index")
            ids.append(check_drone(v, self.station.size))
        return ids

    async def run(self, command: str, vehicles: Sequence[int]) -> list[Outcome]:
        """Carry out `command` ("hold", "land" or "resume") for each of `vehicles` at once."""
        if command not in FLEET_COMMANDS:
            raise OperatorCommandError(command, f"unknown; expected one of {FLEET_COMMANDS}")
        self._check_flying(command)
        action = {"hold": self.hold, "land": self.land, "resume": self.resume}[command]
        outcomes = list(await asyncio.gather(*(action(i) for i in vehicles)))
        t = self.station.time()
        for o in outcomes:
            self.station.log.operator_commands.append((t, command, o.vehicle, o.detail))
            (logger.warning if o.ok else logger.error)(
                "operator %s: vehicle %d: %s", command, o.vehicle, o.detail
            )
        return outcomes

    async def _take_out(self, i: int, land: bool) -> Outcome:
        link = self.station.links[i]
        if link.state in FLOWN_STATES:
            self.station.fleet.set_aside(i)
            link.end()
        elif not (land and link.state is LinkState.HOLD and i in self.held):
            already = link.state is (LinkState.LANDING if land else LinkState.HOLD)
            return Outcome(i, already, f"{link.state.value}: not commanded")
        try:
            if land:
                self.held.discard(i)
                await link.land()
            else:
                self.held.add(i)
                await link.hold()
        except GcsError as e:
            return Outcome(i, False, str(e))
        return Outcome(i, True, link.state.value)

    async def hold(self, i: int) -> Outcome:
        return await self._take_out(i, land=False)

    async def land(self, i: int) -> Outcome:
        return await self._take_out(i, land=True)

    async def resume(self, i: int) -> Outcome:
        station = self.station
        link = station.links[i]
        if i not in self.held or link.state is not LinkState.HOLD:
            return Outcome(i, False, f"not held by the operator ({link.state.value}): not resumed")
        p, v = station.fleet.state_of(i)
        speed = float(np.linalg.norm(v))
        if not (np.all(np.isfinite(p)) and math.isfinite(speed)):
            return Outcome(i, False, "no position: not resumed")
        if speed > RESUME_SPEED:
            return Outcome(i, False, f"still moving at {speed:.2f} m/s: resume it once it holds "
                           f"still (below {RESUME_SPEED:g} m/s)")  # fmt: skip
        self.held.discard(i)
        station.fleet.rejoin(i)
        link.set_state(LinkState.CONNECTED, "resumed by the operator")
        station.streams.restart(i)
        await asyncio.sleep(RESUME_STREAM_LEAD)
        if link.state is not LinkState.STREAMING:  # held, lost or ended meanwhile
            return Outcome(i, False, f"{link.state.value} before offboard: not resumed")
        try:
            await link.start_offboard()
        except GcsError as e:
            taken = await self.hold(i)
            return Outcome(i, False, f"{e}; {taken.detail}")
        return Outcome(i, True, link.state.value)

    def set_goal(self, drone: object, goal: object) -> Outcome:
        """Send `drone` to `goal` ([x, y, z] [m], fleet frame) from the next replan, checked as
        a goal over zenoh is (ValueError saying what is wrong)."""
        if not isinstance(drone, int) or isinstance(drone, bool):
            raise ValueError(f"drone {drone!r}: expected an index")
        i = check_drone(drone, self.station.size)
        target = check_goal(goal)
        if self.station.state in ("finishing", "done", "stopped"):
            raise OperatorCommandError("goal", f"the station is {self.station.state}")
        refused = apply_goal(self.station.set_goal, i, target)
        detail = refused or "goal " + ", ".join(f"{c:g}" for c in target)
        t = max(self.station.time(), 0.0)
        self.station.log.operator_commands.append((t, "goal", i, detail))
        return Outcome(i, refused is None, detail)
