"""What the station needs of a planner, and the planners it builds by default.

The station awaits `Planner.plan`; a blocking planner (`planner.fleet.FleetPlanner`) runs in a
thread (`InThread`), `gcs.planner_process.ProcessPlanner` in a worker process. Tests hand in
async fakes whose lateness is measured on the event loop's (virtual) clock.
"""

from __future__ import annotations

import asyncio
import inspect
from dataclasses import replace
from typing import Protocol

from gcs.fleet_config import StationConfig
from planner.plan import FleetPlan, ReplanRequest
from planner.scenario import Scenario


class Planner(Protocol):
    """A fleet planner the station can await."""

    async def start(self) -> None:
        """Return once the planner can plan (a worker process has started)."""

    async def plan(self, request: ReplanRequest) -> FleetPlan:
        """The plans of `request`; one request at a time."""

    async def close(self) -> None:
        """Release the planner (after its last plan has returned)."""


class BlockingPlanner(Protocol):
    """A planner whose `plan` blocks (planner.fleet.FleetPlanner)."""

    def plan(self, request: ReplanRequest) -> FleetPlan: ...


class InThread:
    """A blocking planner run in a thread, off the event loop."""

    def __init__(self, planner: BlockingPlanner) -> None:
        self.planner = planner

    async def start(self) -> None:
        return None

    async def plan(self, request: ReplanRequest) -> FleetPlan:
        return await asyncio.to_thread(self.planner.plan, request)

    async def close(self) -> None:
        return None


def as_planner(planner: Planner | BlockingPlanner) -> Planner:
    """`planner` itself when its `plan` is a coroutine function, else run in a thread."""
    if inspect.iscoroutinefunction(planner.plan):
        return planner  # type: ignore[return-value]
    return InThread(planner)  # type: ignore[arg-type]


def default_planner(scenario: Scenario, station: StationConfig) -> Planner:
    """The scenario's planner, in a worker process unless `station.planner_process` is off.

    Real vehicles deviate from their plans: the planner keeps (and certifies) the tracking
    margin on top of min_separation, so the flown motion keeps the latter. The agents'
    messages are lost as the scenario's [network] says.
    """
    planned = replace(
        scenario.planner,
        min_separation=scenario.planner.min_separation + station.tracking_margin,
    )
    if station.planner_process:
        from gcs.planner_process import ProcessPlanner

        return ProcessPlanner(planned, scenario.network)
    from planner.fleet import FleetPlanner
    from planner.transport import network_transport

    return InThread(FleetPlanner(planned, network_transport(scenario.network)))
