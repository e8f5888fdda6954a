"""The replan loop and its deadline rule.

Every `replan_period` the loop reads the states, builds a `ReplanRequest` (fleet frame, states
propagated to t0 = t_read + deadline, see `FleetState.read`) and awaits the planner until t0,
the deadline (`deadline_fraction * replan_period`). Plans that arrive in time are staged and
take over at t0. A plan that misses its deadline is never flown: every vehicle stays on its
previous plan, the miss is counted, and when the late plan does arrive its wall time is logged
and it is dropped. The next request names the plans really flown (`ReplanRequest.flown`), so
the planner warm starts and falls back from those rather than from the dropped one. While a
late plan is still being computed, the replans that fall due are skipped (and counted as
misses): the planner takes one request at a time.
"""

from __future__ import annotations

import asyncio
import collections
import dataclasses
import logging
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from flightmath.log_throttle import Throttle
from gcs.exceptions import PlannerUnavailableError
from gcs.planning.backends import Planner
from gcs.station.fleet_state import FleetState
from gcs.station.log import StationLog
from gcs.tracking.margins import MarginMonitor
from gcs.vehicles.session import VehicleSession
from planner.config import BrakingEnvelope
from planner.graph import adjacency
from planner.protocol.plan import FleetPlan, Plan, ReplanRequest
from planner.scenarios.mission import Mission
from planner.scenarios.scenario import Scenario

Array = npt.NDArray[np.float64]

logger = logging.getLogger(__name__)

STOP_WAIT = 5.0
"""[s] `settle` waits this long for a replan in progress before giving up on it."""
LOG_PERIOD = 5.0
"""[s] A repeating replan message (miss, skip, failure, late plan) is logged once per this."""
ITERATION_SHARE = 0.5
"""The share of the deadline the agents may spend iterating (`ReplanRequest.iteration_budget`)
before the station has measured what a round costs besides its iterations."""
FINISH_BY = 0.75
"""The share of the deadline by which a round should be done: the iteration budget is this
share less the largest fixed cost (round trip, start, certificate) of the last
`COST_MEMORY` rounds. A 24-drone round's fixed cost is 0.15-0.5 s on two shared cores; a
50-drone round's grows from 0.15 s to 0.26 s within a round or two as the fleet starts to
interact, and at 0.85 `sim` of a random 50-drone fleet missed 1-3 deadlines in two of three
runs (0 misses in four of five at 0.75)."""
STALL_COST = 2.0
"""A round whose fixed cost is more than this many deadlines spanned a stall: not learnt."""
MIN_SHARE = 0.1
"""The least share of the deadline given to the iterations, whatever the fixed cost."""
COST_MEMORY = 3


REQUEST_FIELDS = frozenset(f.name for f in dataclasses.fields(ReplanRequest))


def planner_envelopes(sessions: Sequence[VehicleSession]) -> tuple[BrakingEnvelope | None, ...]:
    """Each vehicle's braking envelope as the planner takes it, in fleet order, from its
    autopilot adapter (learnt from its HEARTBEAT, `VehicleSession.braking`; None for a vehicle
    whose failsafe is not known)."""
    return tuple(
        None if b is None else BrakingEnvelope(b.delay, b.horizontal, b.vertical, b.jerk, b.spread)
        for b in (s.braking for s in sessions)
    )


class Replanner:
    """Builds the requests, runs the replan loop, stages the plans that make their deadline.

    Args:
        scenario: The graph and the planner's timing (replan_period, horizon, dt).
        fleet: States, plans, drop-outs.
        mission: The references.
        planner: Awaited for each request.
        deadline_fraction: A replan must be done within this fraction of replan_period.
        log: Where replans, misses and plan statistics are recorded.
        clock: Monotonic clock [s] (plan wall times are measured on it).
        time: Station time [s].
        margins: Widens each vehicle's margin from its measured tracking (None: never).
    """

    def __init__(
        self,
        scenario: Scenario,
        fleet: FleetState,
        mission: Mission,
        planner: Planner,
        deadline_fraction: float,
        log: StationLog,
        clock: Callable[[], float],
        time: Callable[[], float],
        margins: MarginMonitor | None = None,
    ) -> None:
        self.scenario = scenario
        self.margins = margins
        self.fleet = fleet
        self.mission = mission
        self.planner = planner
        self.period = scenario.planner.replan_period
        self.deadline = deadline_fraction * self.period
        self.log = log
        self.clock = clock
        self.time = time
        self.last_plan_time = float("nan")
        self.planning: asyncio.Task[FleetPlan] | None = None
        self._round = 0
        self._throttle = Throttle(logger, LOG_PERIOD, clock)
        self._fixed_costs: collections.deque[float] = collections.deque(maxlen=COST_MEMORY)
        self.aligned = False
        """Read the states as of the due time k * replan_period rather than now (a few ms
        later): stations that plan together then give their rounds the same t0."""

    def build_request(
        self, t_read: float, lead: float = 0.0, flown: tuple[Plan | None, ...] | None = None
    ) -> ReplanRequest:
        """A request from the states read now (station time `t_read` [s]), for plans that take
        over at t0 = t_read + lead [s]; `flown` (default: what the fleet flies by then) is the
        planner's warm start and fallback."""
        positions, velocities = self.fleet.read(t_read, lead)
        active = self.fleet.active()
        t0 = t_read + lead
        self.mission.update(t_read, positions, velocities)
        request = ReplanRequest(
            round_id=self._round,
            t0=t0,
            positions=positions,
            velocities=velocities,
            references=self.mission.targets(),
            adjacency=adjacency(self.scenario.graph, self._round, positions, active),
            active=active,
            obstacles=tuple(self.fleet.obstacles_at(t0)),
            flown=self.fleet.flown() if flown is None else flown,
            independent=self.scenario.graph.kind == "none",
            iteration_budget=self.iteration_budget(),
            braking=self.braking(),
            margins=self.tracking_margins(),
        )
        self._round += 1
        return request

    def braking(self) -> tuple[BrakingEnvelope | None, ...] | None:
        """What each vehicle's own failsafe does when its setpoints stop, for the planner's
        certificate (`ReplanRequest.braking`). None while the scenario's (or fleet file's)
        [failsafe] kind is "none", the default: the certificate then assumes the plans are
        flown. Otherwise each vehicle's envelope as its autopilot adapter measured it
        (`VehicleSession.braking`), the file's for a vehicle whose adapter knows none."""
        envelope = self.scenario.failsafe
        if envelope is None:
            return None
        measured = planner_envelopes(self.fleet.sessions)
        return tuple(envelope if m is None else m for m in measured)

    def tracking_margins(self) -> Array | None:
        """Each vehicle's margin [m] on top of the tracking margin for the next request, from
        its tracking since the last (`ReplanRequest.margins`; None: none widened)."""
        if self.margins is None:
            return None
        out = self.margins.margins(self.log.setpoint_times, self.log.tracking_offsets,
                                   self._round)
        self.log.margins_widened = self.margins.widened
        self.log.widest_margin = self.margins.widest
        return out

    def iteration_budget(self) -> float:
        """[s] the agents may iterate in the next round so that it is done by FINISH_BY of
        the deadline, from the fixed cost of the last rounds (ITERATION_SHARE before any)."""
        if not self._fixed_costs:
            return ITERATION_SHARE * self.deadline
        budget = FINISH_BY * self.deadline - max(self._fixed_costs)
        return max(budget, MIN_SHARE * self.deadline)

    def _learn_cost(self, result: FleetPlan, elapsed: float) -> None:
        if result.iteration_time is None:
            return
        fixed = max(elapsed - result.iteration_time, 0.0)
        if fixed > STALL_COST * self.deadline:
            # a round that spanned a stall of the station (its planner frozen with it) says
            # nothing of the next one's cost: learnt, it would leave the next rounds almost
            # no iterations (seen after a frozen station: 24 fallbacks a round, no progress)
            return
        self._fixed_costs.append(fixed)

    def forget_costs(self) -> None:
        """Start the iteration budget afresh (the fleet changed: vehicles taken back after a
        failsafe plan from rest, the rounds before say nothing of theirs)."""
        self._fixed_costs.clear()

    async def plan(self, request: ReplanRequest) -> tuple[FleetPlan, float]:
        """The plans of `request`, however long they take, and that time [s]."""
        started = self.clock()
        self.log.replans += 1
        self.planning = asyncio.ensure_future(self.planner.plan(request))
        result = await asyncio.shield(self.planning)
        return result, self.clock() - started

    def install(self, result: FleetPlan, request: ReplanRequest, elapsed: float) -> None:
        """Stage `result` (each vehicle switches at its plan's t0) and log it."""
        self.fleet.stage(result.plans)
        self.log.planner_restarts = getattr(self.planner, "restarts", 0)
        self._learn_cost(result, elapsed)
        self.last_plan_time = elapsed
        self.log.plan_times.append(elapsed)
        self.log.iterations.append(int(result.iterations))
        self.log.fallbacks += len(result.fallbacks)
        self.log.uncertified += len(result.uncertified)
        self.log.messages_lost += result.messages_lost
        self.log.min_planned_separation = min(
            self.log.min_planned_separation, result.min_planned_separation
        )
        if result.uncertified:
            logger.error("replan %d: no certified plan for %s: flying the largest margin",
                         request.round_id, result.uncertified)
        elif result.fallbacks:
            logger.info("replan %d: fallback plans for %s", request.round_id, result.fallbacks)
        logger.debug(
            "replan %d at t=%.2f: %.1f ms, %d iterations, planned separation %.3f m",
            request.round_id,
            request.t0,
            elapsed * 1e3,
            result.iterations,
            result.min_planned_separation,
        )

    async def run(self, first: int = 0) -> None:
        """Replan at station times k * replan_period for k = first, first + 1, ..."""
        period = self.period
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
            if self.fleet.any_active():
                await self.replan_once(t_k)

    async def replan_once(self, t_k: float) -> None:
        """One replan due at station time t_k [s], under the deadline rule."""
        if self.planning is not None and not self.planning.done():
            self.log.replans += 1
            self.log.deadline_misses += 1
            self._throttle.warning(
                "skip", "replan at t=%.2f s skipped: the previous one is still running", t_k
            )
            return
        request = self.build_request(t_k if self.aligned else self.time(), lead=self.deadline)
        started = self.clock()
        self.log.replans += 1
        self.planning = planning = asyncio.ensure_future(self.planner.plan(request))
        # the plans take over at request.t0: they must be there before
        remaining = request.t0 - self.time()
        done, _ = await asyncio.wait({planning}, timeout=max(remaining, 0.0))
        elapsed = self.clock() - started
        if not done:
            self.log.deadline_misses += 1
            self._throttle.warning(
                "miss",
                "replan %d missed its deadline (%.0f ms > %.0f ms): flying the previous plans",
                request.round_id,
                elapsed * 1e3,
                self.deadline * 1e3,
            )
            planning.add_done_callback(self._late_plan)
            return
        try:
            result = planning.result()
        except PlannerUnavailableError:
            raise  # no planner any more: the loop ends and the station holds the fleet
        except Exception as e:
            self.log.deadline_misses += 1
            self._throttle.error(
                "failed", "replan %d failed: flying the previous plans: %s", request.round_id, e
            )
            return
        self.install(result, request, elapsed)

    def _late_plan(self, task: asyncio.Future[FleetPlan]) -> None:
        """A plan that missed its deadline arrives: logged and dropped, never flown."""
        if task.cancelled() or task.exception() is not None:
            return
        late = task.result()
        self._learn_cost(late, late.wall_time)  # its round trip is unknown: at least this
        self.log.late_plan_times.append(late.wall_time)
        self._throttle.info(
            "late", "late plan %d (%.0f ms) dropped", late.round_id, late.wall_time * 1e3
        )

    async def settle(self) -> None:
        """Wait (up to `STOP_WAIT`) for a replan in progress, so the planner can be closed."""
        if self.planning is None:
            return
        try:
            await asyncio.wait_for(asyncio.shield(self.planning), STOP_WAIT)
        except BaseException:  # a late or failed plan is of no use any more
            pass
        self.planning = None


def replan_ended(task: asyncio.Task[None]) -> None:
    """Done callback of the replan loop's task: a failure is logged, never silent."""
    if not task.cancelled() and task.exception() is not None:
        logger.error(
            "replan loop failed: the vehicles fly their last plans to rest",
            exc_info=task.exception(),
        )
