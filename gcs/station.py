"""The ground station: flies a fleet of MAVLink vehicles on the planner's trajectories.

Per vehicle a `VehicleLink` and a setpoint task (attitude + thrust at `setpoint_rate`, default
50 Hz); for the fleet one replan task that, every `replan_period`, reads the states at that
moment, builds a `ReplanRequest` (fleet frame) and runs `FleetPlanner.plan` off the event
loop (a worker process by default, see gcs.planner_process) with a deadline
(`deadline_fraction * replan_period`). The new plans take over at the deadline, t0 = t_read +
deadline, from the read states propagated along the current plans to t0 (latency compensation:
the reference does not jump when a plan that took 0.8 s to compute takes over). A replan that
misses its deadline leaves every vehicle on its previous plan; the miss is counted and logged,
the late result is not flown and the planner forgets it (`_late_plan`).

A vehicle that sends no telemetry for `lost_timeout` is lost: reported, taken out of the plan
(`active` False) and planned around as an obstacle at its last known position (and, for
`lost_coast` seconds, coasting at its last velocity). A vehicle that leaves offboard by itself
(its failsafe) is reported, no longer sent setpoints and not switched back; the others plan
around its current position.

Time: `station.time()` [s] is 0 when every vehicle is in offboard and the flight starts; plans,
missions and logs use it.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from gcs.exceptions import GcsError
from gcs.fleet_config import StationConfig, VehicleConfig
from gcs.frames import ned_to_fleet, vector_ned_to_fleet
from gcs.link import LinkState, MavsdkHub, VehicleLink
from gcs.mission import Mission
from gcs.setpoints import FeedbackGains, HoverThrustEstimator, compute_setpoint
from planner.graph import adjacency
from planner.plan import FleetPlan, Obstacle, Plan, ReplanRequest
from planner.scenario import Scenario

Array = npt.NDArray[np.float64]

logger = logging.getLogger(__name__)

STREAM_BEFORE_OFFBOARD = 0.3
"""[s] Setpoints are streamed this long before asking for offboard (PX4 needs > 2 Hz first)."""
WARMUP_ROUNDS = 4
"""Plans computed from the hovering states before the flight starts, until one has no fallback."""
SLOW_SPEED = 0.2
"""[m/s] A drone within tolerance and slower than this has reached its waypoint."""


class Planner(Protocol):
    """What the station needs of a planner (planner.fleet.FleetPlanner)."""

    def plan(self, request: ReplanRequest) -> FleetPlan: ...


@dataclass(frozen=True)
class LostEvent:
    """A vehicle declared lost.

    Attributes:
        vehicle: Its index.
        t: Station time of the declaration [s].
        last_telemetry: Station time of its last telemetry [s].
        position: Last known position, fleet frame [m].
        velocity: Last known velocity, fleet frame [m/s].
    """

    vehicle: int
    t: float
    last_telemetry: float
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]


@dataclass
class StationLog:
    """What happened during a flight (for summaries and tests).

    Attributes:
        replans: Replans attempted.
        plan_times: Wall time of each replan that made its deadline [s].
        iterations: ADMM iterations of each of those replans.
        fallbacks: Drones flying a fallback plan, summed over replans.
        deadline_misses: Replans that missed their deadline (or were skipped because the
            previous one was still running).
        min_planned_separation: Smallest planned separation over the replans [m].
        lost: Vehicles declared lost.
        failsafes: (vehicle, station time [s], mode) of vehicles that left offboard.
        setpoint_times: Per vehicle, station times of the setpoints sent [s].
        commanded: Per vehicle, commanded accelerations (fleet frame) [m/s^2], one per setpoint.
        tracking_errors: Per vehicle, |p_ref - p| at each setpoint [m].
        late_plan_times: Planner wall time of the replans that missed their deadline [s].
    """

    replans: int = 0
    plan_times: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    fallbacks: int = 0
    deadline_misses: int = 0
    min_planned_separation: float = math.inf
    lost: list[LostEvent] = field(default_factory=list)
    failsafes: list[tuple[int, float, str]] = field(default_factory=list)
    setpoint_times: list[list[float]] = field(default_factory=list)
    commanded: list[list[tuple[float, float, float]]] = field(default_factory=list)
    tracking_errors: list[list[float]] = field(default_factory=list)
    late_plan_times: list[float] = field(default_factory=list)


def routes_of(scenario: Scenario) -> list[list[Array]]:
    """Each drone's waypoints then its goal, fleet frame [m]."""
    return [[*list(d.waypoints), d.goal] for d in scenario.drones]


class GroundStation:
    """Flies `vehicles` through `scenario`'s missions with `planner`.

    Args:
        scenario: Planner and graph settings, the drones' goals and waypoints.
        vehicles: One per drone of the scenario, same order.
        station: Rates, gains, timeouts.
        planner: The fleet planner (default: `planner.fleet.FleetPlanner(scenario.planner)`).
        clock: Monotonic clock [s].
    """

    def __init__(
        self,
        scenario: Scenario,
        vehicles: Sequence[VehicleConfig],
        station: StationConfig | None = None,
        *,
        planner: Planner | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if len(vehicles) != scenario.size:
            raise GcsError(
                f"{len(vehicles)} vehicles for the {scenario.size} drones of {scenario.name!r}; "
                "give one vehicle per drone"
            )
        self.scenario = scenario
        self.vehicles = tuple(vehicles)
        self.config = station or StationConfig()
        self.clock = clock
        if planner is None:
            # Real vehicles deviate from their plans: the planner keeps (and certifies) the
            # tracking margin on top of min_separation, so the flown motion keeps the latter.
            planned = replace(
                scenario.planner,
                min_separation=scenario.planner.min_separation + self.config.tracking_margin,
            )
            if self.config.planner_process:
                from gcs.planner_process import ProcessPlanner

                planner = ProcessPlanner(planned)
            else:
                from planner.fleet import FleetPlanner

                planner = FleetPlanner(planned)
        self.planner = planner
        self.gains = FeedbackGains(
            kp=self.config.kp,
            kd=self.config.kd,
            max_acc=self.config.max_acc,
            max_tilt=math.radians(self.config.max_tilt),
        )
        self.mission = Mission(
            routes_of(scenario),
            tolerance=scenario.goal_tolerance,
            waypoint_period=scenario.waypoint_period,
            slow_speed=SLOW_SPEED,
        )
        m = scenario.size
        self.hub = MavsdkHub() if self.config.shared_mavsdk else None
        self.links = [
            VehicleLink(
                i,
                v.url,
                v.system_id,
                lost_timeout=self.config.lost_timeout,
                connect_timeout=self.config.connect_timeout,
                clock=clock,
                on_lost=self._on_lost,
                on_failsafe=self._on_failsafe,
                hub=self.hub,
            )
            for i, v in enumerate(self.vehicles)
        ]
        self.hover = [HoverThrustEstimator(v.hover_thrust) for v in self.vehicles]
        self.plans: list[Plan | None] = [None] * m
        self.hold_positions: list[Array | None] = [None] * m
        self.log = StationLog(
            setpoint_times=[[] for _ in range(m)],
            commanded=[[] for _ in range(m)],
            tracking_errors=[[] for _ in range(m)],
        )
        self.last_plan_time = math.nan
        self.t_start: float | None = None
        self._active = np.ones(m, dtype=bool)
        self.pending: list[Plan | None] = [None] * m
        # vehicles out of the plan: last position [m], velocity [m/s], time [s] of that state
        self._dropped: dict[int, tuple[Array, Array, float]] = {}
        self._tasks: list[asyncio.Task[Any]] = []
        self._setpoint_tasks: list[asyncio.Task[None]] = []
        self._planning: asyncio.Task[FleetPlan] | None = None
        self._round = 0
        self._state = "idle"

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

    def time(self) -> float:
        """Station time [s]: 0 at the start of the flight (negative before)."""
        if self.t_start is None:
            return -math.inf
        return self.clock() - self.t_start

    def active(self) -> Array:
        """Which vehicles the planner still flies, shape (M,) bool."""
        return self._active.copy()

    def state_of(self, i: int) -> tuple[Array, Array]:
        """Vehicle i's latest position [m] and velocity [m/s], fleet frame (NaN without data)."""
        tel = self.links[i].telemetry
        offset = self.vehicles[i].offset
        return ned_to_fleet(tel.position_ned, offset), vector_ned_to_fleet(tel.velocity_ned)

    def states(self) -> tuple[Array, Array]:
        """All positions [m] and velocities [m/s], fleet frame, shape (M, 3) each."""
        pairs = [self.state_of(i) for i in range(self.size)]
        return np.array([p for p, _ in pairs]), np.array([v for _, v in pairs])

    def set_goal(self, i: int, goal: npt.ArrayLike) -> None:
        """Send drone i to `goal` [m] (fleet frame) from the next replan on."""
        self.mission.set_goal(i, goal, t=max(self.time(), 0.0))

    # --- flight sequence ---------------------------------------------------------------------

    async def connect(self) -> None:
        """Connect every vehicle (in parallel)."""
        self._set_state("connecting")
        results = await asyncio.gather(
            *(link.connect() for link in self.links), return_exceptions=True
        )
        errors = [r for r in results if isinstance(r, BaseException)]
        if errors:
            for e in errors:
                logger.error("%s", e)
            raise errors[0]

    async def _prepare(self, i: int) -> None:
        """Arm and take off to the drone's start height if it is on the ground."""
        link = self.links[i]
        if link.airborne:
            return
        start = self.scenario.drones[i].start
        altitude = float(start[2] - self.vehicles[i].offset[2])
        logger.info("vehicle %d: on the ground, taking off to %.2f m", i, altitude)
        await link.arm()
        await link.takeoff(max(altitude, 0.5))

    async def start(self) -> None:
        """Connect, take off where needed, stream setpoints, enter offboard, start planning."""
        wait_ready = getattr(self.planner, "wait_ready", None)
        if wait_ready is not None:  # the planner process starts while the vehicles connect
            await asyncio.gather(self.connect(), asyncio.to_thread(wait_ready))
        else:
            await self.connect()
        self._set_state("preparing")
        await asyncio.gather(*(self._prepare(i) for i in range(self.size)))
        positions, _ = self.states()
        self.hold_positions = [p.copy() for p in positions]
        self._set_state("streaming")
        self.t_start = self.clock() + 1e6  # setpoints hold position until the real start
        self._setpoint_tasks = [
            asyncio.create_task(self._stream_safely(i), name=f"setpoints{i}")
            for i in range(self.size)
        ]
        self._tasks.extend(self._setpoint_tasks)
        # The first plan, from the hovering states, before the clock starts: t = 0 is when
        # every vehicle is in offboard with a plan to fly. A cold planner is at its slowest and
        # may only return fallbacks (hold) on its first round; as the vehicles are at rest it
        # is re-run from the same states (warm) up to WARMUP_ROUNDS times, so the first replan
        # in flight is a warm one and makes its deadline.
        self.mission.start(0.0)
        await asyncio.sleep(STREAM_BEFORE_OFFBOARD)
        for warmup in range(WARMUP_ROUNDS):
            first = self.build_request(0.0)
            started = time.perf_counter()
            self._planning = asyncio.create_task(asyncio.to_thread(self.planner.plan, first))
            pending = await asyncio.shield(self._planning)
            elapsed = time.perf_counter() - started
            self.log.replans += 1
            if not pending.fallbacks:
                break
            logger.info(
                "warm-up plan %d: fallbacks for %d drones, planning again",
                warmup,
                len(pending.fallbacks),
            )
        switched = await asyncio.gather(
            *(link.start_offboard() for link in self.links), return_exceptions=True
        )
        for i, outcome in enumerate(switched):
            if isinstance(outcome, BaseException):
                # Not fought: it stays in its own mode, and the others fly around it.
                logger.error("vehicle %d did not enter offboard (%s): planned around", i, outcome)
                p, v = self.state_of(i)
                self._active[i] = False
                self.links[i].release("no offboard")
                if np.all(np.isfinite(p)):
                    self._dropped[i] = (p.copy(), v.copy(), self.time())
        if not self._active.any():
            raise GcsError("no vehicle entered offboard: nothing to fly")
        self.t_start = self.clock()
        self._install(pending, first, elapsed)
        self._set_state("flying")
        replan = asyncio.create_task(self._replan_loop(first=1), name="replan")
        replan.add_done_callback(self._replan_ended)
        self._tasks.append(replan)

    async def fly(self, duration: float | None) -> None:
        """Fly for `duration` [s] of station time (None: until cancelled)."""
        if duration is None:
            await asyncio.Event().wait()
        else:
            await asyncio.sleep(max(0.0, duration - self.time()))

    async def finish(self, land: bool | None = None) -> None:
        """End the flight: every vehicle still flown holds (or lands)."""
        land = self.config.land_at_end if land is None else land
        self._set_state("finishing")
        flown = [
            link
            for link in self.links
            if link.state in (LinkState.OFFBOARD, LinkState.STREAMING, LinkState.CONNECTED)
        ]
        for link in flown:
            link.end()
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()

        async def end(link: VehicleLink) -> None:
            try:
                await (link.land() if land else link.hold())
            except GcsError as e:
                logger.error("%s", e)

        await asyncio.gather(*(end(link) for link in flown))
        self._set_state("done")

    async def stop(self) -> None:
        """Cancel every task and close every link (idempotent)."""
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()
        if self._planning is not None:
            try:
                await asyncio.wait_for(asyncio.shield(self._planning), 5.0)
            except BaseException:  # a late or failed plan is of no use any more
                pass
            self._planning = None
        await asyncio.gather(*(link.stop() for link in self.links), return_exceptions=True)
        if self.hub is not None:
            self.hub.close()
        close = getattr(self.planner, "close", None)
        if close is not None:
            await asyncio.to_thread(close)
        self._set_state("stopped")

    async def __aenter__(self) -> GroundStation:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    # --- setpoints ---------------------------------------------------------------------------

    async def _stream(self, i: int) -> None:
        """Vehicle i's setpoint task: one attitude + thrust setpoint every 1/setpoint_rate s."""
        link = self.links[i]
        period = 1.0 / self.config.setpoint_rate
        hover = self.hover[i]
        estimate = self.config.estimate_hover_thrust
        times = self.log.setpoint_times[i]
        commanded = self.log.commanded[i]
        errors = self.log.tracking_errors[i]
        next_tick = self.clock()
        while link.state in (LinkState.CONNECTED, LinkState.STREAMING, LinkState.OFFBOARD):
            t = self.time()
            p, v = self.state_of(i)
            if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
                held = self.hold_positions[i]
                p = held if held is not None else np.zeros(3)
                v = np.zeros(3)
            if estimate:
                hover.observe(link.telemetry.position_time, v)
            staged = self.pending[i]
            if staged is not None and t >= staged.t0:
                self.plans[i], self.pending[i] = staged, None
            plan = self.plans[i] if t >= 0 else None
            sp = compute_setpoint(
                plan, t, p, v, hover.value, self.gains, hold_position=self.hold_positions[i]
            )
            if link.send_attitude(sp.roll, sp.pitch, sp.yaw, sp.thrust):
                if estimate:
                    hover.command(self.clock(), sp.thrust)
                if t >= 0:
                    times.append(t)
                    a = sp.acceleration
                    commanded.append((float(a[0]), float(a[1]), float(a[2])))
                    errors.append(float(np.linalg.norm(sp.reference - p)))
            next_tick += period
            delay = next_tick - self.clock()
            if delay < -period:  # fell behind: skip the missed ticks instead of bursting
                next_tick = self.clock()
                delay = 0.0
            await asyncio.sleep(max(delay, 0.0))
        logger.info("vehicle %d: setpoint stream ended (%s)", i, link.state.value)

    async def _stream_safely(self, i: int) -> None:
        """The setpoint stream of vehicle i; should it fail, the vehicle is put in hold, not
        left on the last setpoint (which MAVSDK would keep re-sending)."""
        try:
            await self._stream(i)
        except asyncio.CancelledError:
            raise
        except Exception:
            logger.exception("vehicle %d: setpoint stream failed: holding it", i)
            self._active[i] = False
            try:
                await self.links[i].hold()
            except Exception:
                logger.exception("vehicle %d: hold after a failed stream failed too", i)

    def _replan_ended(self, task: asyncio.Task[None]) -> None:
        if not task.cancelled() and task.exception() is not None:
            logger.error(
                "replan loop failed: the vehicles fly their last plans to rest",
                exc_info=task.exception(),
            )

    # --- planning ----------------------------------------------------------------------------

    def _obstacles_at(self, t0: float) -> list[Obstacle]:
        """The vehicles that dropped out, as obstacles over the horizon starting at t0 [s]:
        each at its last known position, and (when it was moving) coasting at its last
        velocity for `lost_coast` seconds from its last telemetry."""
        cfg = self.scenario.planner
        obstacles: list[Obstacle] = []
        for p, v, t_last in self._dropped.values():
            obstacles.append(Obstacle.constant_velocity(p, v, cfg.horizon, cfg.dt, 0.0))
            coast = self.config.lost_coast
            if float(np.linalg.norm(v)) > 0.05 and coast > 0:
                elapsed = max(t0 - t_last, 0.0)
                start = p + v * min(elapsed, coast)
                remaining = max(coast - elapsed, 0.0)
                obstacles.append(
                    Obstacle.constant_velocity(start, v, cfg.horizon, cfg.dt, remaining)
                )
        return obstacles

    def build_request(self, t_read: float, lead: float = 0.0) -> ReplanRequest:
        """A replan request from the states read now (station time `t_read` [s]), for plans
        that take over at t0 = t_read + lead.

        Latency compensation: the planner needs up to `lead` [s] (the deadline), during which
        the vehicles keep flying their current plans. Each state is propagated along its
        current plan over `lead` (keeping its measured tracking offset), so the new plan starts
        where the vehicle will be when it takes over and the reference does not jump.
        """
        positions, velocities = self.states()
        t0 = t_read + lead
        for i, link in enumerate(self.links):
            if link.state is LinkState.FAILSAFE and np.all(np.isfinite(positions[i])):
                # still reporting: planned around from where it is now
                self._dropped[i] = (positions[i].copy(), velocities[i].copy(), t_read)
        for i in range(self.size):
            finite = bool(np.all(np.isfinite(positions[i])) and np.all(np.isfinite(velocities[i])))
            if i in self._dropped or not finite:
                self._active[i] = self._active[i] and finite and i not in self._dropped
                if not finite:
                    held = self.hold_positions[i]
                    positions[i] = held if held is not None else 0.0
                    velocities[i] = 0.0
                continue
            if lead > 0:
                plan = self.plans[i]
                if plan is None:
                    positions[i] = positions[i] + velocities[i] * lead
                else:
                    p_now, v_now, _ = plan.sample(t_read)
                    p_then, v_then, _ = plan.sample(t0)
                    positions[i] = positions[i] + (p_then - p_now)
                    velocities[i] = velocities[i] + (v_then - v_now)
        self.mission.update(t_read, positions, velocities)
        adj = adjacency(self.scenario.graph, self._round, positions)
        request = ReplanRequest(
            round_id=self._round,
            t0=t0,
            positions=positions,
            velocities=velocities,
            references=self.mission.targets(),
            adjacency=adj,
            active=self._active.copy(),
            obstacles=tuple(self._obstacles_at(t0)),
            # What each vehicle flies when the new plans take over: the planner's warm start
            # and fallback, whatever happened to late replans.
            flown=tuple(
                pending if pending is not None else plan
                for pending, plan in zip(self.pending, self.plans)
            ),
        )
        self._round += 1
        return request

    async def _replan_loop(self, first: int = 0) -> None:
        period = self.scenario.planner.replan_period
        deadline = self.config.deadline_fraction * period
        k = first
        while True:
            t_k = k * period
            delay = t_k - self.time()
            if delay > 0:
                await asyncio.sleep(delay)
            elif delay < -period:  # fell behind by a whole period: skip to the current one
                k = int(self.time() // period)
                continue
            k += 1
            if not self._active.any():
                continue
            self.log.replans += 1
            if self._planning is not None and not self._planning.done():
                self.log.deadline_misses += 1
                logger.warning("replan at t=%.2f s skipped: the previous one is still running", t_k)
                continue
            t_read = self.time()
            request = self.build_request(t_read, lead=deadline)
            started = time.perf_counter()
            self._planning = asyncio.create_task(asyncio.to_thread(self.planner.plan, request))
            # the plans take over at request.t0: they must be there before
            remaining = request.t0 - self.time()
            done, _ = await asyncio.wait({self._planning}, timeout=max(remaining, 0.0))
            elapsed = time.perf_counter() - started
            if not done:
                self.log.deadline_misses += 1
                logger.warning(
                    "replan %d missed its deadline (%.0f ms > %.0f ms): flying the previous plans",
                    request.round_id,
                    elapsed * 1e3,
                    deadline * 1e3,
                )
                self._planning.add_done_callback(self._late_plan)
                continue
            try:
                result = self._planning.result()
            except Exception:
                self.log.deadline_misses += 1
                logger.exception("replan %d failed: flying the previous plans", request.round_id)
                continue
            self._install(result, request, elapsed)

    def _late_plan(self, task: asyncio.Task[FleetPlan]) -> None:
        """A plan that missed its deadline is never flown: it is logged and dropped. The next
        request names the plans really flown (`ReplanRequest.flown`), so the planner warm starts
        and falls back from those."""
        if task.cancelled() or task.exception() is not None:
            return
        late = task.result()
        self.log.late_plan_times.append(late.wall_time)
        logger.info("late plan %d (%.0f ms) dropped", late.round_id, late.wall_time * 1e3)

    def _install(self, result: FleetPlan, request: ReplanRequest, elapsed: float) -> None:
        """Stage the new plans: each setpoint task switches to its plan at the plan's t0."""
        for i, plan in enumerate(result.plans):
            if plan is not None and self._active[i]:
                if plan.t0 <= self.time():
                    self.plans[i] = plan
                    self.pending[i] = None
                else:
                    self.pending[i] = plan
        self.last_plan_time = elapsed
        self.log.plan_times.append(elapsed)
        self.log.iterations.append(int(result.iterations))
        self.log.fallbacks += len(result.fallbacks)
        self.log.min_planned_separation = min(
            self.log.min_planned_separation, result.min_planned_separation
        )
        if result.fallbacks:
            logger.warning("replan %d: fallback plans for %s", request.round_id, result.fallbacks)
        logger.debug(
            "replan %d at t=%.2f: %.1f ms, %d iterations, planned separation %.3f m",
            request.round_id,
            request.t0,
            elapsed * 1e3,
            result.iterations,
            result.min_planned_separation,
        )

    # --- vehicles that drop out --------------------------------------------------------------

    def _on_lost(self, link: VehicleLink) -> None:
        i = link.index
        now = self.time()
        silence = link.silence()
        p, v = self.state_of(i)
        self._active[i] = False
        self.plans[i] = self.pending[i] = None
        self._dropped[i] = (p.copy(), v.copy(), now - silence)
        event = LostEvent(i, now, now - silence, (p[0], p[1], p[2]), (v[0], v[1], v[2]))
        self.log.lost.append(event)
        logger.error(
            "vehicle %d LOST at t=%.2f s (no telemetry for %.2f s); last position %s: "
            "planning around it",
            i,
            now,
            silence,
            np.round(p, 3).tolist(),
        )
        link.release("lost")

    def _on_failsafe(self, link: VehicleLink, mode: str) -> None:
        i = link.index
        self._active[i] = False
        self.plans[i] = self.pending[i] = None
        self.log.failsafes.append((i, self.time(), mode))
        logger.error(
            "vehicle %d left offboard for %s at t=%.2f s (its failsafe): not fought, "
            "planning around it",
            i,
            mode,
            self.time(),
        )
        link.release("failsafe")
