"""The ground station: flies a fleet of MAVLink vehicles on the planner's trajectories.

It composes the pieces, each in its own module: vehicle sessions from a
`gcs.vehicles.session.SessionFactory`; `fleet_state.FleetState` (states in the fleet frame,
plans flown, drop-outs); `fleet_health.FleetHealth` (declares vehicles lost or in their
failsafe); a `gcs.streaming.host.StreamHost`, the setpoint streamer (attitude + thrust at
`setpoint_rate` from the committed plans, in a process of its own that owns the vehicle links,
`gcs.streaming.process.StreamerProcess`, or in this loop, `LocalStreams`); `recovery.Recovery`
(takes back vehicles whose failsafe the station caused); `replan.Replanner` (the replan loop and
its deadline); `warmup.warm_up` (the first plan, before the clock starts); and what the
operator sees and commands (`operator.publisher.SnapshotPublisher`, `operator.commands`).

A vehicle that sends no telemetry for `lost_timeout` is lost: reported, taken out of the plan
(`active` False) and planned around as an obstacle at its last known position (coasting at its
last velocity for `lost_coast` s). A vehicle that leaves offboard by itself (its failsafe) is
reported and planned around where it is; `recovery` takes it back if the station caused it.

Time: `station.time()` [s] is 0 when every vehicle is in offboard and the flight starts (plans,
missions, logs). `clock` is the event loop's time base (`time.monotonic`, or a test's virtual one).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Awaitable, Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from gcs.config.station import StationConfig
from gcs.config.vehicles import VehicleConfig
from gcs.estimation.margin import estimation_margin
from gcs.exceptions import GcsError
from gcs.planning.backends import (
    BlockingPlanner,
    Planner,
    UnbuiltPlanner,
    UncertaintyTaking,
    as_planner,
    margin_planner,
)
from gcs.station import preflight
from gcs.station.fleet_health import FleetHealth
from gcs.station.fleet_state import FleetState
from gcs.station.goal_watch import watch_goals
from gcs.station.log import LostEvent, StationLog
from gcs.station.operator.commands import OperatorCommands
from gcs.station.operator.publisher import SnapshotPublisher
from gcs.station.recovery import Recovery
from gcs.station.replan import Replanner, replan_ended
from gcs.station.warmup import WARMUP_ROUNDS, warm_up
from gcs.streaming.host import LocalStreams, StreamHost
from gcs.streaming.plan_book import PlanBook
from gcs.streaming.process import StreamerProcess
from gcs.tracking.margins import MarginMonitor, MarginSettings
from gcs.vehicles.session import FLOWN_STATES, LinkState, SessionFactory, VehicleSession
from gcs.vehicles.sessions import MavsdkSessions
from planner.scenarios.mission import Mission
from planner.scenarios.scenario import Scenario

__all__ = ["GroundStation", "LostEvent", "Planner", "StationLog", "routes_of"]

Array = npt.NDArray[np.float64]

logger = logging.getLogger(__name__)

STREAM_BEFORE_OFFBOARD = 0.3
"""[s] Setpoints are streamed this long before asking for offboard (PX4 needs > 2 Hz first)."""
SLOW_SPEED = 0.2
"""[m/s] A drone within tolerance and slower than this has reached its waypoint."""
NOT_STARTED = 1e6
"""[s] Until the flight starts, station time is this far in the past: setpoints hold."""
STARTING_STATES = (LinkState.ARMING, LinkState.TAKING_OFF)
"""States of a vehicle the station is starting: a stop then holds it."""


def routes_of(scenario: Scenario) -> list[list[Array]]:
    """Each drone's waypoints then its goal, fleet frame [m]."""
    return [[*list(d.waypoints), d.goal] for d in scenario.drones]


class GroundStation:
    """Flies `vehicles` through `scenario`'s missions with `planner`.

    Args:
        scenario: Planner and graph settings, the drones' goals and waypoints.
        vehicles: One per drone of the scenario, same order.
        station: Rates, gains, timeouts.
        planner: The fleet planner, awaited (`gcs.planning.backends.Planner`) or blocking (run in a
            thread); default: `gcs.planning.backends.default_planner`, the scenario's `FleetPlanner`
            in a worker process, or agents over zenoh as `station.planners` says.
        clock: Monotonic clock [s], the event loop's time base.
        sessions: Makes the vehicle sessions (default: MAVSDK links).
        fleet: The fleet's name, for the default planner's zenoh keys.
        log_dir: Where the default planner's agent processes log (`planners = "processes"`).
        start_gate: Awaited once the vehicles hover, before the warm-up: returns the clock's
            time [s] at which station time is 0, and so when the flight starts (a companion's
            station, `gcs.onboard.companion`, starts when its supervisor says, in step with
            the others; its replans then fall due at the same station times). None: at once.
        warmup_rounds: With a `start_gate`, the warm-up runs exactly this many rounds (the
            stations that plan together run the same rounds); without, up to WARMUP_ROUNDS,
            until one has no fallback.

    The default planner is built once the vehicles are connected, its separation widened by
    their estimation margin; a planner handed in keeps its own (`UncertaintyTaking`: told it).
    """

    def __init__(
        self,
        scenario: Scenario,
        vehicles: Sequence[VehicleConfig],
        station: StationConfig | None = None,
        *,
        planner: Planner | BlockingPlanner | None = None,
        clock: Callable[[], float] = time.monotonic,
        sessions: SessionFactory | None = None,
        fleet: str = "sim",
        log_dir: str | Path | None = None,
        start_gate: Callable[[], Awaitable[float]] | None = None,
        warmup_rounds: int = WARMUP_ROUNDS,
    ) -> None:
        if len(vehicles) != scenario.size:
            raise GcsError(
                f"{len(vehicles)} vehicles for the {scenario.size} drones of {scenario.name!r}; "
                "give one vehicle per drone"
            )
        self.scenario = scenario
        self.vehicles = tuple(vehicles)
        self.config = cfg = station or StationConfig()
        self.clock = clock
        # the default planner is built once the vehicles have said how well they know where
        # they are (`_build_planner`)
        self._planner_given = planner is not None
        self._fleet_name, self._log_dir = fleet, log_dir
        self.planner: Planner = UnbuiltPlanner(cfg) if planner is None else as_planner(planner)
        self.mission = Mission(routes_of(scenario), tolerance=scenario.goal_tolerance,
                               waypoint_period=scenario.waypoint_period, slow_speed=SLOW_SPEED)
        self.log = StationLog.for_fleet(scenario.size, scenario.goal_tolerance)
        if sessions is None:
            sessions = (
                StreamerProcess(cfg, self.log) if cfg.streamer == "process"
                else MavsdkSessions(cfg)
            )  # fmt: skip
        self.sessions: SessionFactory = sessions
        self.links: list[VehicleSession] = [
            self.sessions.create(i, v, clock) for i, v in enumerate(self.vehicles)
        ]
        self.t_start: float | None = None
        self.streams: StreamHost
        if isinstance(sessions, StreamerProcess):
            if clock is not time.monotonic:
                raise GcsError("the streamer process runs on time.monotonic: give that clock")
            self.streams = sessions
            book = PlanBook(scenario.size, sessions.on_book_change)
        else:
            book = PlanBook(scenario.size)
            self.streams = LocalStreams(self.links, self.vehicles, cfg, book, self.log, clock)
        self.fleet = FleetState(
            self.links, self.vehicles, self.log, self.time, scenario.planner.horizon,
            scenario.planner.dt, cfg.lost_coast, self.streams.state_of, book,
        )  # fmt: skip
        self.health = FleetHealth(
            self.links, cfg.lost_timeout, clock, self.fleet.on_lost, self._on_failsafe
        )
        self.recovery = Recovery(
            self.links, self.fleet, lambda i: self.streams.board.gaps(i), self.log, clock,
            self.time, cfg.resume_after_failsafe, lambda: self.health.last_stall,
        )  # fmt: skip
        self.margins = (MarginMonitor(scenario.size, MarginSettings(cfg.tracking_margin), clock)
                        if cfg.widen_tracking_margin else None)
        self.replanner = Replanner(
            scenario, self.fleet, self.mission, self.planner, cfg.deadline_fraction, self.log,
            clock, self.time, self.margins,
        )  # fmt: skip
        self.recovery.on_resumed = lambda i: self.replanner.forget_costs()
        self.snapshots = SnapshotPublisher(self, fleet)  # published from `connect` on
        self.commands = OperatorCommands(self)
        self._tasks: list[asyncio.Task[Any]] = []  # snapshots, health, recovery, replan loop
        self._health: asyncio.Task[None] | None = None
        self._publisher: asyncio.Task[None] | None = None
        self._recovery: asyncio.Task[None] | None = None
        self._replan: asyncio.Task[None] | None = None
        self._state = "idle"
        self._start_gate = start_gate
        self._warmup_rounds = warmup_rounds
        if start_gate is not None:  # the companions' rounds are numbered by station time
            self.replanner.aligned = True

    # --- state -------------------------------------------------------------------------------

    def _set_state(self, state: str) -> None:
        if state != self._state:
            logger.info("station: %s -> %s", self._state, state)
            self._state = state

    @property
    def state(self) -> str:
        return self._state

    @property
    def size(self) -> int:
        return self.scenario.size

    @property
    def last_plan_time(self) -> float:
        """Wall time of the last replan that made its deadline [s] (NaN before)."""
        return self.replanner.last_plan_time

    def time(self) -> float:
        """Station time [s]: 0 at the start of the flight (negative before)."""
        if self.t_start is None:
            return -math.inf
        return self.clock() - self.t_start

    def active(self) -> npt.NDArray[np.bool_]:
        """Which vehicles the planner still flies, shape (M,) bool."""
        return self.fleet.active()

    def state_of(self, i: int) -> tuple[Array, Array]:
        """Vehicle i's latest position [m] and velocity [m/s], fleet frame (NaN without data)."""
        return self.fleet.state_of(i)

    def states(self) -> tuple[Array, Array]:
        """All positions [m] and velocities [m/s], fleet frame, shape (M, 3) each."""
        return self.fleet.states()

    def set_goal(self, i: int, goal: npt.ArrayLike) -> None:
        """Send drone i to `goal` [m] (fleet frame) from the next replan on."""
        self.mission.set_goal(i, goal, t=max(self.time(), 0.0))

    def _goal_of(self, i: int) -> Array | None:
        """Vehicle i's final goal [m] when it is its target (None: a waypoint is)."""
        return self.mission.goal(i) if self.mission.remaining(i) == 0 else None

    def _on_failsafe(self, session: VehicleSession, mode: str) -> None:
        """Vehicle `session` left offboard for `mode`: who caused it decides whether it is
        resumed once the link is back (`gcs.station.recovery`)."""
        self.fleet.on_failsafe(session, mode, self.recovery.on_failsafe(session, mode))

    def longest_stall(self) -> dict[str, float]:
        """[s] the longest pause so far of this station's loop and of the setpoint streamer."""
        return {"station": self.health.longest_stall, "streamer": self.streams.longest_stall()}

    def hover_thrusts(self) -> list[float]:
        """Each vehicle's hover thrust (estimate) now."""
        return self.streams.hover_thrusts()

    # --- flight sequence ---------------------------------------------------------------------

    def _spawn(self, coro: Any, name: str) -> asyncio.Task[Any]:
        task = asyncio.create_task(coro, name=name)
        self._tasks.append(task)
        return task

    async def connect(self) -> None:
        """Connect every vehicle (in parallel), then watch their health."""
        self._set_state("connecting")
        if isinstance(self.planner, UnbuiltPlanner):
            self.planner.prepare()  # its worker imports the planner while the vehicles connect
        self._publisher = self._spawn(self.snapshots.run(), "snapshots")
        results = await asyncio.gather(
            *(link.connect() for link in self.links), return_exceptions=True
        )
        errors = [r for r in results if isinstance(r, BaseException)]
        if errors:
            for e in errors:
                logger.error("%s", e)
            raise errors[0]
        self.streams.run()  # states on the board from now on
        await self.streams.published()  # the connected vehicles' states, before any check
        self._health = self._spawn(self.health.run(), "fleet-health")

    def _build_planner(self) -> None:
        """The estimation margin from the connected vehicles, and the default planner with it."""
        margin = estimation_margin(
            [link.telemetry.position_accuracy for link in self.links],
            self.config.position_uncertainty,
        )
        self.log.estimation_margin = margin.margin
        if self._planner_given:  # an onboard planner applies it per drone
            if isinstance(self.planner, UncertaintyTaking):
                self.planner.take_uncertainty(margin.margin)
                logger.info("%s: applied by the planner handed in", margin.describe())
            else:
                logger.info("%s: not applied (the planner was handed in)", margin.describe())
            return
        unbuilt = self.planner if isinstance(self.planner, UnbuiltPlanner) else None
        self.planner = margin_planner(self.scenario, self.config, margin, self._fleet_name,
                                      self._log_dir, unbuilt)
        self.replanner.planner = self.planner

    async def start(self) -> None:
        """Connect, take off where needed, stream setpoints, warm up the planner, enter
        offboard, start replanning."""
        await self.connect()
        await preflight.landed_states_known(self.links)
        preflight.ground_outside_area(self.scenario, self.fleet, self.links, self.vehicles)
        self._build_planner()
        self._set_state("preparing")
        # the planner (a worker process) starts while the vehicles take off
        flying = [i for i in range(self.size) if self.fleet.active()[i]]
        await asyncio.gather(self.planner.start(), *(
            preflight.take_off(i, self.links[i], self.vehicles[i], self.scenario.drones[i].start,
                               self.fleet.state_of(i)[0]) for i in flying
        ))  # fmt: skip
        self.fleet.hold_here()
        self._set_state("streaming")
        self.t_start = self.clock() + NOT_STARTED  # setpoints hold position until the start
        self.streams.set_start(self.t_start)
        self.streams.start_streams()
        self.mission.start(0.0)
        await asyncio.sleep(STREAM_BEFORE_OFFBOARD)
        epoch = None
        if self._start_gate is not None:
            self._set_state("waiting")
            epoch = await self._start_gate()
        # in step with other stations: every warm-up round, whatever its fallbacks
        first, request, elapsed = await warm_up(self.replanner, self._warmup_rounds,
                                                early=epoch is None)
        switched = await asyncio.gather(
            *(link.start_offboard() for link in self.links if link.state is not
              LinkState.GROUNDED), return_exceptions=True
        )
        started = [i for i, link in enumerate(self.links) if link.state is not LinkState.GROUNDED]
        for i, outcome in zip(started, switched):
            if isinstance(outcome, BaseException):
                self.fleet.on_no_offboard(i, outcome)  # not fought: the others fly around it
        if not self.fleet.any_active():
            raise GcsError("no vehicle entered offboard: nothing to fly")
        self.t_start = self.clock() if epoch is None else epoch
        self.streams.set_start(self.t_start)
        self.replanner.install(first, request, elapsed)
        self._set_state("flying")
        self._replan = self._spawn(self.replanner.run(first=1), "replan")
        self._replan.add_done_callback(replan_ended)
        self._recovery = self._spawn(self.recovery.run(), "recovery")
        self._spawn(watch_goals(self.log.settling, self.time, self.fleet.state_of, self._goal_of),
                    "goal-watch")  # fmt: skip

    async def fly(self, duration: float | None) -> None:
        """Fly for `duration` [s] of station time (None: until cancelled).

        Raises:
            GcsError: the replan loop ended with an error (the planner is gone for good); the
                caller holds the fleet (`finish`).
        """
        waiting = asyncio.ensure_future(
            asyncio.Event().wait()
            if duration is None
            else asyncio.sleep(max(0.0, duration - self.time()))
        )
        watched: set[asyncio.Future[Any]] = {waiting}
        if self._replan is not None:
            watched.add(self._replan)
        try:
            await asyncio.wait(watched, return_when=asyncio.FIRST_COMPLETED)
        finally:
            waiting.cancel()
        replan = self._replan
        if replan is not None and replan.done() and not replan.cancelled():
            error = replan.exception()
            if error is not None:
                if isinstance(error, GcsError):
                    raise error
                raise GcsError(f"the replan loop failed: {error!r}") from error

    async def _cancel(self, tasks: list[asyncio.Task[Any]]) -> None:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        for task in tasks:
            self._tasks.remove(task)

    async def finish(self, land: bool | None = None) -> None:
        """End the flight: every vehicle still flown holds (or lands)."""
        land = self.config.land_at_end if land is None else land
        self._set_state("finishing")
        self.log.longest_stall = self.longest_stall()
        if self._recovery is not None:  # no vehicle is taken back while the flight ends
            await self._cancel([self._recovery])
            self._recovery = None
        # vehicles still arming or taking off are stopped too (a stop during the start)
        flown = [link for link in self.links if link.state in FLOWN_STATES + STARTING_STATES]
        for link in flown:
            link.end()
        await self.streams.stop_streams()
        # the health task stays: a vehicle lost while it holds or lands is still reported
        # (and the snapshots with it)
        await self._cancel([t for t in self._tasks if t not in (self._health, self._publisher)])

        async def end(link: VehicleSession) -> None:
            try:
                await (link.land() if land else link.hold())
            except GcsError as e:
                logger.error("%s", e)

        await asyncio.gather(*(end(link) for link in flown))
        self._set_state("done")

    async def stop(self) -> None:
        """Cancel every task, close every session and the planner (idempotent)."""
        await self.streams.stop_streams()
        await self._cancel(list(self._tasks))
        await self.replanner.settle()
        await asyncio.gather(*(link.stop() for link in self.links), return_exceptions=True)
        await asyncio.gather(self.streams.stop(), self.planner.close())  # two processes' ends
        self.sessions.close()
        self._set_state("stopped")

    async def __aenter__(self) -> GroundStation:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()
