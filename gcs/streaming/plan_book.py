"""The plans the vehicles fly: per vehicle, its committed plan, the one staged to take over at
its t0, and where it holds without a plan.

A committed plan is the planner's plan until the next replan, then braking to rest (its
tail), then holding at rest (`Plan.sample` past the horizon): a streamer that gets no new
plan keeps sampling it, and so flies the plan the certificate assumes. The station's fleet
state and the setpoint streamer each hold a book; the station's sends every change
(`BookChange`) to the streamer's (`apply`), so the streamer streams from its own copy while
the station's process is stalled. Times are station times [s]; positions fleet frame [m].
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.protocol.plan import Plan

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Staged:
    """Vehicle `vehicle` flies `plan` from the plan's t0 on."""

    vehicle: int
    plan: Plan


@dataclass(frozen=True)
class Held:
    """Vehicle `vehicle` holds `position` [m] while it has no plan."""

    vehicle: int
    position: tuple[float, float, float]


@dataclass(frozen=True)
class Cleared:
    """Vehicle `vehicle` has no plan any more (it holds)."""

    vehicle: int


BookChange = Staged | Held | Cleared


class PlanBook:
    """Per vehicle: the plan flown, the plan staged, the hold position.

    Args:
        size: Vehicles.
        on_change: Called with every change made through `stage`, `hold` and `clear` (the
            station's book forwards them to the streamer's).
    """

    def __init__(self, size: int, on_change: Callable[[BookChange], None] | None = None) -> None:
        self.plans: list[Plan | None] = [None] * size  # being flown
        self.pending: list[Plan | None] = [None] * size  # staged: flown from their t0 on
        self.holds: list[Array | None] = [None] * size
        self.on_change = on_change

    def _tell(self, change: BookChange) -> None:
        if self.on_change is not None:
            self.on_change(change)

    def stage(self, i: int, plan: Plan, now: float) -> None:
        """Vehicle i flies `plan` from its t0 (at once if that is not after `now` [s])."""
        self._stage(i, plan, now)
        self._tell(Staged(i, plan))

    def _stage(self, i: int, plan: Plan, now: float) -> None:
        if plan.t0 <= now:
            self.plans[i], self.pending[i] = plan, None
        else:
            self.pending[i] = plan

    def hold(self, i: int, position: Array) -> None:
        p = np.array(position, float)
        self.holds[i] = p
        self._tell(Held(i, (float(p[0]), float(p[1]), float(p[2]))))

    def clear(self, i: int) -> None:
        self.plans[i] = self.pending[i] = None
        self._tell(Cleared(i))

    def apply(self, change: BookChange, now: float) -> None:
        """Make a change another book made (without telling anyone)."""
        i = change.vehicle
        if isinstance(change, Staged):
            self._stage(i, change.plan, now)
        elif isinstance(change, Held):
            self.holds[i] = np.array(change.position, float)
        else:
            self.plans[i] = self.pending[i] = None

    def plan_at(self, i: int, t: float) -> Plan | None:
        """The plan vehicle i flies at station time t [s] (a staged plan takes over at its
        t0; None before the start, t < 0: it holds)."""
        staged = self.pending[i]
        if staged is not None and t >= staged.t0:
            self.plans[i], self.pending[i] = staged, None
        return self.plans[i] if t >= 0 else None

    def ahead(self, i: int, t: float) -> Plan | None:
        """The plan vehicle i will fly at station time t [s], without staging anything."""
        staged = self.pending[i]
        return staged if staged is not None and t >= staged.t0 else self.plans[i]

    def flown(self, i: int) -> Plan | None:
        """What vehicle i flies once its staged plan has taken over."""
        staged = self.pending[i]
        return staged if staged is not None else self.plans[i]
