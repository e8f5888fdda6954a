"""What the station needs of a planner, and the planners it builds by default.

The station awaits `Planner.plan`; a blocking planner (`planner.agents.fleet.FleetPlanner`) runs in
a thread (`InThread`), `gcs.planning.planner_process.ProcessPlanner` in a worker process, and
`gcs.planning.zenoh_planner.AgentsPlanner` talks to agent processes over zenoh (`[station]
planners`). Tests hand in async fakes whose lateness is measured on the event loop's (virtual)
clock.
"""

from __future__ import annotations

import asyncio
import inspect
import logging
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

from gcs.config.station import StationConfig
from gcs.estimation.margin import EstimationMargin
from gcs.exceptions import GcsError
from planner.config import PlannerConfig
from planner.protocol.plan import FleetPlan, ReplanRequest
from planner.scenarios.scenario import Scenario

if TYPE_CHECKING:
    from gcs.planning.planner_process import Worker

logger = logging.getLogger(__name__)


class Planner(Protocol):
    """A fleet planner the station can await."""

    async def start(self) -> None:
        """Return once the planner can plan (a worker process has started)."""

    async def plan(self, request: ReplanRequest) -> FleetPlan:
        """The plans of `request`; one request at a time."""

    async def close(self) -> None:
        """Release the planner (after its last plan has returned)."""


@runtime_checkable
class UncertaintyTaking(Protocol):
    """A planner handed to the station that applies the vehicles' estimation margin itself
    (gcs.onboard.onboard_planner: one drone's, which its pairs keep on top of the others')."""

    def take_uncertainty(self, uncertainty: float) -> None:
        """Its vehicle's position uncertainty [m] (`EstimationMargin.margin` of one vehicle),
        before `start`."""


class BlockingPlanner(Protocol):
    """A planner whose `plan` blocks (planner.agents.fleet.FleetPlanner)."""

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


class UnbuiltPlanner:
    """Stands in for the default planner until `GroundStation.start` builds it; `prepare`
    spawns the worker process of a default planner that will have one, ahead of the build
    (`spare`, handed to `margin_planner`)."""

    def __init__(self, station: StationConfig | None = None) -> None:
        self._station = station
        self.spare: Worker | None = None

    def prepare(self) -> None:
        station = self._station
        if station is not None and station.planners == "inprocess" and station.planner_process:
            from gcs.planning.planner_process import Worker

            self.spare = self.spare or Worker()

    async def start(self) -> None:
        return None

    async def plan(self, request: ReplanRequest) -> FleetPlan:
        raise GcsError("the planner is built by GroundStation.start(): call it first")

    async def close(self) -> None:
        """Stop the spare worker (a start that failed before the build)."""
        if self.spare is not None:
            await asyncio.to_thread(self.spare.close)
            self.spare = None


def as_planner(planner: Planner | BlockingPlanner) -> Planner:
    """`planner` itself when its `plan` is a coroutine function, else run in a thread."""
    if inspect.iscoroutinefunction(planner.plan):
        return planner  # type: ignore[return-value]
    return InThread(planner)  # type: ignore[arg-type]


def agents_budget(scenario: Scenario, station: StationConfig) -> float:
    """[s] The agents' time per round: the station's deadline less the plans' way back."""
    from gcs.planning.zenoh_planner import RETURN_MARGIN

    deadline = station.deadline_fraction * scenario.planner.replan_period
    return max(deadline - 2 * RETURN_MARGIN, 0.5 * deadline)


def planned_config(scenario: Scenario, station: StationConfig) -> PlannerConfig:
    """The scenario's planner settings as the station plans with them: min_separation [m]
    widened by the station's tracking margin, and the flight area shrunk by it (floor up,
    ceiling down, fence in, obstacles' margins out: `World.shrunk`), so that the vehicles,
    within that margin of their plans, keep both."""
    margin = station.tracking_margin
    return replace(
        scenario.planner,
        min_separation=scenario.planner.min_separation + margin,
        world=scenario.planner.world.shrunk(margin),
    )


def default_planner(
    scenario: Scenario, station: StationConfig, fleet: str = "sim",
    log_dir: str | Path | None = None, worker: Worker | None = None,
) -> Planner:
    """The scenario's planner where `station.planners` says: in a worker process (or a thread,
    without `station.planner_process`), in one agent process per drone over zenoh on loopback
    (their logs in `log_dir`), or in external agents of fleet `fleet` over zenoh.

    Real vehicles deviate from their plans: the planner keeps (and certifies) the tracking
    margin on top of min_separation, so the flown motion keeps the latter. The agents'
    messages are lost as the scenario's [network] says. `worker`: a worker process spawned
    ahead for the first (`UnbuiltPlanner.prepare`).
    """
    planned = planned_config(scenario, station)
    if station.planners in ("processes", "zenoh"):
        from gcs.planning.agent_processes import loopback_fleet
        from gcs.planning.zenoh_planner import AgentsPlanner, ZenohFleet

        budget = agents_budget(scenario, station)
        if station.planners == "processes":
            zfleet, processes = loopback_fleet(planned, fleet, scenario.size, budget, log_dir)
            return AgentsPlanner(zfleet, processes)
        settings: dict[str, object] = {}
        if not station.planners_zenoh:
            settings = {"mode": "router", "listen/endpoints": [station.planners_listen]}
        zfleet = ZenohFleet(planned, fleet, budget, scenario.size,
                            station.planners_zenoh or None, settings)
        return AgentsPlanner(zfleet, None, timeout=float("inf"))
    if station.planner_process:
        from gcs.planning.planner_process import ProcessPlanner

        return ProcessPlanner(planned, scenario.network, worker)
    from planner.agents.fleet import FleetPlanner
    from planner.protocol.transport import network_transport

    return InThread(FleetPlanner(planned, network_transport(scenario.network)))


def margin_planner(
    scenario: Scenario, station: StationConfig, margin: EstimationMargin, fleet: str = "sim",
    log_dir: str | Path | None = None, unbuilt: UnbuiltPlanner | None = None,
) -> Planner:
    """`default_planner` with the station's tracking margin widened by the vehicles' estimation
    margin [m] (what they say of how well they know where they are), logged; with the worker
    `unbuilt` spawned ahead, if any (taken from it)."""
    separation = scenario.planner.min_separation
    logger.info(
        "%s: planned separation %.2f m = min_separation %.2f + tracking %.2f + %.2f",
        margin.describe(), separation + station.tracking_margin + margin.margin, separation,
        station.tracking_margin, margin.margin,
    )
    widened = replace(station, tracking_margin=station.tracking_margin + margin.margin)
    worker = None
    if unbuilt is not None:
        worker, unbuilt.spare = unbuilt.spare, None
    return default_planner(scenario, widened, fleet, log_dir, worker)
