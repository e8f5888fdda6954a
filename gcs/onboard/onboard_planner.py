"""One drone's planner on its companion computer: its agent, planning with the other companions.

`OnboardPlanner` is a `gcs.planning.backends.Planner` for a one-vehicle ground station (the
companion's, `gcs.onboard.companion`). Each request of that station is one round of the fleet,
numbered by time: round k is read at station time k * replan_period (round 0 is the warm-up,
at t0 = 0), so every companion plans round k at the same moment without anyone to start it.
For each round it

1. puts its drone's report (`messages.DroneReport`: the state propagated to the round's t0,
   its reference, the plan it flies) on ``onboard/state/<drone>``;
2. waits at most `GATHER` of the deadline for the other live companions' reports of round k;
3. builds the fleet's request from them: a drone not heard this round is where the plan it
   flies puts it at t0 (its last report's, or its agent's later plan, the report's then kept
   off as an obstacle); one not heard for `lost_timeout` (or no longer planned) is an
   obstacle at its last state; the graph is the scenario's among the live agents; each pair
   keeps the two drones' position uncertainties on top of min_separation;
4. runs its agent's round with the neighbours' agents over zenoh (`AgentHost.plan`, the same
   code as `swarm-gcs agent`), which puts the plan on ``plan/<drone>`` too.

A companion that hears none of the others in a round while it expects them (`_isolated`)
plans nothing: its vehicle flies its committed plan to rest, which is what the others assume
of a drone they do not hear (`gcs.onboard.silent`). To its station the planner answers with
its own plan as drone 0 (the request and plans are in fleet indices).
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
import time
from dataclasses import replace
from typing import Any

import numpy as np
import numpy.typing as npt

from flightmath.log_throttle import Throttle
from gcs.onboard.clock_offsets import ClockOffsets
from gcs.onboard.messages import DroneReport, encode_report, received_report
from gcs.onboard.round_cost import RoundCost
from gcs.onboard.silent import silent_braking
from planner.agents.host import AgentHost
from planner.config import BrakingEnvelope, PlannerConfig
from planner.graph import adjacency as graph_adjacency
from planner.graph import topology
from planner.protocol import wire
from planner.protocol.plan import FleetPlan, Obstacle, Plan, ReplanRequest
from planner.protocol.zenoh_transport import (
    DropLog,
    alive_key,
    note_liveliness,
    plan_key,
    received_plan,
    state_key,
)
from planner.scenarios.scenario import Scenario

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]

GATHER = 0.15
"""Share of the deadline a round waits for the other companions' reports of the same round.
Their clocks are synchronised and their rounds start within milliseconds; a report not there
by then is taken from the drone's last one (the plan it flies tells where it is)."""
ISOLATED_WAIT = 0.5
"""Share of the deadline a round waits for any other companion's report before it takes
itself for cut off (reports late on a loaded CPU are not a cut)."""
BUDGET = 0.9
"""Share of the deadline by which the agent's plan must be done (the rest: its way into the
station's plan book before t0)."""
WARMUP_ROUND = 3.0
"""[s] Each warm-up round's slot (`gcs.station.warmup`: the first plan, from the hovering
states, before the clock starts): round w starts at `warmup_start` + w * WARMUP_ROUND at every
companion, whatever the others' rounds cost."""
WARMUP_ROUNDS = 1
"""Warm-up rounds of every companion: one, given the time to converge as the in-process
planner does (seed_custom's four 1 s rounds had 2, 2, 1 and 5 fallbacks of 5, the same over
agent processes in central execution, and the flight then stood still for 2 s)."""
WARMUP_LEAD = WARMUP_ROUNDS * WARMUP_ROUND + 0.2
"""[s] The warm-up starts this long before the flight's epoch."""


class OnboardPlanner:
    """The planner of drone `drone` of `scenario`, with the other companions over `session`.

    Args:
        session: An open zenoh session (the companion's).
        fleet: Fleet name (the key prefix).
        drone: This companion's drone, a fleet index.
        scenario: The whole fleet's scenario (graph, starts and goals).
        config: The planner settings every companion plans with (the scenario's, widened by
            the tracking margin: `gcs.planning.backends.planned_config`).
        deadline: [s] The station's replan deadline (`deadline_fraction * replan_period`).
        lost_timeout: [s] A drone not reported for this long is planned around as an obstacle.
        lost_coast: [s] ... coasting at its last velocity for this long.
        clock: Monotonic clock [s].
    """

    def __init__(self, session: Any, fleet: str, drone: int, scenario: Scenario,
                 config: PlannerConfig, deadline: float, lost_timeout: float, lost_coast: float,
                 clock: Any = time.monotonic) -> None:
        import zenoh

        self.session = session
        self.fleet = fleet
        self.drone = drone
        self.scenario = scenario
        self.size = scenario.size
        self.config = config
        self.period = scenario.planner.replan_period
        self.deadline = deadline
        self.lost_timeout = lost_timeout
        self.lost_coast = lost_coast
        self.braking: BrakingEnvelope | None = None
        """Its vehicle's failsafe envelope as its adapter measured it (set by the companion
        once connected), reported whatever the certificate's [failsafe] kind."""
        self.uncertainty = 0.0
        """[m] Its vehicle's position uncertainty (`take_uncertainty`), put in its reports."""
        self.clock = clock
        self.host: AgentHost | None = None
        self.drops = DropLog(f"reports to companion {drone}")
        self.offsets = ClockOffsets(f"drone {drone}")
        self.rounds = 0
        # reports of live companions not there when a round's wait ended, summed; flight
        # rounds in which no other companion was heard (so none was planned)
        self.reports_missing = self.isolated_rounds = 0
        # set by the companion, put in its reports: its link state, its station's state and
        # the station's order it follows
        self.link, self.phase = "idle", ""
        self.order: Any = None
        self.warmup_start: float | None = None
        """Monotonic time [s] of the first warm-up round's slot (set by the companion)."""
        self._warmups = 0
        self.last_own: DroneReport | None = None
        """Its drone's report of the last round it planned (as put)."""
        self.cost = RoundCost()
        self.counters = (0, 0)
        """(replans, deadline misses) of the companion's station, put in its reports."""
        self._cond = threading.Condition()
        self._latest: dict[int, tuple[DroneReport, float]] = {}  # drone -> (report, arrival)
        self._round_plans: dict[int, Plan] = {}  # drone -> the latest plan its agent put
        self._alive: set[int] = set()
        self._throttle = Throttle(logger, 5.0, clock)
        self._publisher = session.declare_publisher(
            state_key(fleet, drone), express=True,
            congestion_control=zenoh.CongestionControl.DROP,
        )
        self._reports = session.declare_subscriber(state_key(fleet), self._on_report)
        self._plans = session.declare_subscriber(plan_key(fleet), self._on_plan)
        self._liveliness = session.liveliness().declare_subscriber(
            alive_key(fleet), self._on_alive, history=True)

    # ------------------------------------------------------------------ zenoh's thread
    def _on_report(self, sample: Any) -> None:
        report = received_report(sample, self.fleet, self.size, self.drops)
        if report is None or report.drone == self.drone:
            return
        self.offsets.observe(report.drone, report.sent)
        with self._cond:
            old = self._latest.get(report.drone)
            if old is None or report.round_id >= old[0].round_id or report.round_id < 0:
                self._latest[report.drone] = (report, self.clock())
            self._cond.notify_all()

    def _on_plan(self, sample: Any) -> None:
        report = received_plan(sample, self.fleet, self.size, self.drops)
        if report is None or report.plan.drone == self.drone:
            return
        plan = report.plan
        with self._cond:
            old = self._round_plans.get(plan.drone)
            if old is None or plan.round_id >= old.round_id:
                self._round_plans[plan.drone] = plan

    def _on_alive(self, sample: Any) -> None:
        note_liveliness(sample, self._alive, self._cond)

    # ------------------------------------------------------------------ the Planner protocol
    def take_uncertainty(self, uncertainty: float) -> None:
        """Its vehicle's position uncertainty [m] (gcs.estimation.margin; `UncertaintyTaking`):
        every pair keeps the two drones' on top of min_separation, and its plans keep its own
        inside the flight area, so that both hold on the truth."""
        self.uncertainty = uncertainty
        self.config = replace(self.config, world=self.config.world.shrunk(uncertainty))

    async def start(self) -> None:
        if self.host is None:
            self.host = AgentHost(self.session, self.fleet, [self.drone], block=False)

    async def plan(self, request: ReplanRequest) -> FleetPlan:
        return await asyncio.to_thread(self.plan_blocking, request)

    async def close(self) -> None:
        await asyncio.to_thread(self.close_blocking)

    # ------------------------------------------------------------------ one round
    def round_of(self, t0: float) -> int:
        """The fleet's round whose plans take over at station time `t0` [s] > 0 (rounds
        0 .. WARMUP_ROUNDS - 1 are the warm-up's)."""
        return WARMUP_ROUNDS + int(round((t0 - self.deadline) / self.period))

    def publish(self, report: DroneReport) -> None:
        """Put `report` (also outside the rounds: before the start, after the end)."""
        try:
            payload = encode_report(report, self.fleet, sent=time.time())
            self._publisher.put(payload)
            self.cost.reports += 1
            self.cost.report_bytes += len(payload)
        except Exception as e:  # a closed session: the companion is stopping
            self._throttle.warning("put", "report of drone %d not sent: %s", self.drone, e)

    def heard(self) -> dict[int, DroneReport]:
        """The latest report of each other drone."""
        with self._cond:
            return {j: r for j, (r, _) in self._latest.items()}

    def plan_blocking(self, request: ReplanRequest) -> FleetPlan:
        """Round `round_of(request.t0)` of the fleet for the one-vehicle `request`."""
        if self.host is None:
            raise RuntimeError("OnboardPlanner.start() first")
        tick, cpu = time.perf_counter(), time.thread_time()
        deadline = self.deadline
        if request.t0 <= 0.0 and self._warmups < WARMUP_ROUNDS:  # the warm-up, in its slots
            k, deadline = self._warmups, WARMUP_ROUND
            self._warmups += 1
            if self.warmup_start is not None:
                time.sleep(max(self.warmup_start + k * WARMUP_ROUND - self.clock(), 0.0))
            request = replace(request, iteration_budget=0.7 * WARMUP_ROUND)
        else:
            k = self.round_of(request.t0)
        arrived = self.clock()
        own = self._own_report(request, k)
        self.publish(own)
        self.last_own = own
        reports = self._gather(k, arrived + GATHER * deadline)
        logger.debug("round %d of drone %d: reports gathered in %.1f ms", k, self.drone,
                     1e3 * (self.clock() - arrived))
        if k >= WARMUP_ROUNDS and self._isolated(k, reports):  # or their reports are late
            reports = self._gather(k, arrived + ISOLATED_WAIT * deadline, any_one=True)
        if k >= WARMUP_ROUNDS and self._isolated(k, reports):
            self.isolated_rounds += 1
            self._throttle.warning(
                "isolated", "drone %d heard none of the other companions in round %d (%d such "
                "rounds): no new plan, its vehicle flies its committed plan to rest, as they "
                "assume of a drone they do not hear", self.drone, k, self.isolated_rounds)
            return self._unplanned(request, tick)
        fleet_request = self._fleet_request(request, k, own, reports)
        budget = max(BUDGET * deadline - (self.clock() - arrived), 0.0)
        envelope = wire.RequestEnvelope(fleet_request, self.config, budget)
        plans = self.host.plan(envelope, self.clock())
        self.rounds += 1
        self.cost.count(k >= WARMUP_ROUNDS, time.thread_time() - cpu, time.perf_counter() - tick,
                        self.host.transport)
        mine = plans.get(self.drone)
        stats = self.host.last_stats
        if mine is None:  # not planned (inactive): the station keeps its plan
            return self._unplanned(request, tick)
        span = self.host.agents[self.drone].iteration_span
        return FleetPlan(
            round_id=request.round_id, plans=(replace(mine, drone=0),), iterations=mine.iterations,
            primal_residual=mine.primal_residual, dual_residual=mine.dual_residual,
            fallbacks=(0,) if mine.fallback else (), wall_time=time.perf_counter() - tick,
            min_planned_separation=math.inf, uncertified=() if mine.certified else (0,),
            messages_lost=stats.missing,
            iteration_time=None if span is None else span[1] - span[0],
        )

    def _isolated(self, k: int, reports: dict[int, tuple[DroneReport, float]]) -> bool:
        """True if no other drone was heard in round k while some that plan were expected:
        their liveliness tokens are still here, or this session has lost its router and
        peers (a killed companion's token goes at once, a cut one's only with its lease).
        The others know a silent drone by its plans alone: it keeps flying the last they heard."""
        if self._heard_in(k, reports):
            return False
        expected = {j for j, (r, _) in reports.items() if j != self.drone and r.active}
        with self._cond:
            alive = expected & self._alive
        return bool(expected) and (bool(alive) or not self._connected())

    def _heard_in(self, k: int, reports: dict[int, tuple[DroneReport, float]]) -> bool:
        """True if another drone's report of round k (or later) is among `reports`."""
        return any(j != self.drone and r.round_id >= k for j, (r, _) in reports.items())

    def _connected(self) -> bool:
        """True if the session has a router or a peer."""
        try:
            info = self.session.info
            return bool(list(info.routers_zid())) or bool(list(info.peers_zid()))
        except Exception:  # a closed session: the companion is stopping
            return False

    @staticmethod
    def _unplanned(request: ReplanRequest, tick: float) -> FleetPlan:
        """No plan this round: the companion's station keeps the one it flies."""
        return FleetPlan(round_id=request.round_id, plans=(None,), iterations=0,
                         primal_residual=0.0, dual_residual=0.0, fallbacks=(),
                         wall_time=time.perf_counter() - tick, min_planned_separation=math.inf)

    def _own_report(self, request: ReplanRequest, k: int) -> DroneReport:
        flown = None if request.flown is None else request.flown[0]
        # the certificate's envelope, else the one its adapter measured: either tells the
        # others where its failsafe takes it should this companion go silent
        braking = self.braking if request.braking is None else request.braking[0]
        replans, misses = self.counters
        return DroneReport(
            drone=self.drone, round_id=k, t=request.t0,
            position=np.asarray(request.positions[0], float),
            velocity=np.asarray(request.velocities[0], float),
            reference=np.asarray(request.references[0], float),
            active=request.is_active(0), link=self.link, phase=self.phase,
            flown=None if flown is None else replace(flown, drone=self.drone),
            braking=braking, replans=replans, deadline_misses=misses, order=self.order,
            uncertainty=self.uncertainty,
        )

    def _gather(self, k: int, until: float,
                any_one: bool = False) -> dict[int, tuple[DroneReport, float]]:
        """The latest report of every other drone, once every live companion's report of
        round k is in (any_one: one other drone's) or at `until` (monotonic [s])."""
        with self._cond:
            while True:
                waiting = [j for j in self._alive if j != self.drone and j < self.size
                           and (j not in self._latest or self._latest[j][0].round_id < k)]
                done = self._heard_in(k, self._latest) if any_one else not waiting
                left = until - self.clock()
                if done or left <= 0:
                    break
                self._cond.wait(left)
            if not any_one:
                self.reports_missing += len(waiting)
            return dict(self._latest)

    def _fleet_request(self, request: ReplanRequest, k: int, own: DroneReport,
                       reports: dict[int, tuple[DroneReport, float]]) -> ReplanRequest:
        m, t0, now = self.size, request.t0, self.clock()
        cfg = self.config
        positions = np.full((m, 3), np.nan)
        velocities = np.zeros((m, 3))
        references = self.scenario.goals().astype(float)
        active = np.zeros(m, bool)
        margins = np.zeros(m)  # each drone's position uncertainty [m], its pairs keep on top
        flown: list[Plan | None] = [None] * m
        braking: list[BrakingEnvelope | None] = [self.scenario.failsafe] * m
        obstacles = list(request.obstacles)
        with self._cond:
            alive, round_plans = set(self._alive), dict(self._round_plans)
        for j in range(m):
            if j == self.drone:
                report, fresh = own, True
            elif j in reports:
                report, arrival = reports[j]
                fresh = now - arrival <= self.lost_timeout
            else:
                continue  # never heard: not in this round, nor in its way (it never flew)
            references[j], margins[j] = report.reference, report.uncertainty
            braking[j] = report.braking if report.braking is not None else braking[j]
            plan = report.flown
            later = round_plans.get(j) if j != self.drone and report.round_id < k else None
            if later is not None and report.round_id <= later.round_id < k and (
                    plan is None or later.round_id > plan.round_id):
                # its report of this round is not in, its agent's plan of its last report's
                # round is: it took that over at the round's t0 (unless it came too late:
                # then it flies its report's plan, which is kept off too, as an obstacle)
                if plan is not None and fresh and report.active:
                    obstacles.append(Obstacle(np.array([plan.sample(t0 + i * cfg.dt)[0]
                                                        for i in range(cfg.horizon + 1)])))
                plan = later
            if report.round_id == k or plan is None:
                p, v = report.position, report.velocity
            else:  # where the plan it flies has it at t0
                p, v, _ = plan.sample(t0)
            if fresh and report.active and (j == self.drone or j in alive or plan is not None):
                positions[j], velocities[j], active[j], flown[j] = p, v, True, plan
            else:  # lost, grounded or in its failsafe: an obstacle at its last state
                coast = self.lost_coast if fresh else 0.0
                obstacles.append(Obstacle.constant_velocity(
                    report.position, report.velocity, cfg.horizon, cfg.dt, coast))
                positions[j] = report.position
                envelope = braking[j]
                if not fresh and report.active and envelope is not None:
                    # silent while it flew: where its own failsafe may have taken it
                    later = round_plans.get(j)
                    later = later if later and later.round_id >= report.round_id else None
                    sent = report.t - self.deadline  # its report is put at the round's read
                    paths = silent_braking(report, envelope, sent, sent + self.period + GATHER
                                           * self.deadline, cfg.horizon, cfg.dt, later)
                    obstacles += paths
                    self._throttle.warning(
                        ("silent", j), "drone %d silent for %.1f s while it flew (last report "
                        "round %d, its round's plan %s): planned around at %d points of its "
                        "failsafe's possible paths", j, now - arrival, report.round_id,
                        "known" if later else "not heard", len(paths),
                    )  # fmt: skip
        known = ~np.isnan(positions).any(axis=1)
        positions[~known] = 0.0
        talking = np.array([j == self.drone or j in alive for j in range(m)])
        adj = graph_adjacency(self.scenario.graph, max(k, 0), positions, active)
        adj &= talking[None, :] & talking[:, None]
        components, diameters = topology(adj, active)
        return ReplanRequest(
            round_id=k, t0=t0, positions=positions, velocities=velocities,
            references=references, adjacency=adj, active=active, obstacles=tuple(obstacles),
            flown=tuple(flown), independent=request.independent,
            iteration_budget=request.iteration_budget, components=components,
            diameters=diameters, braking=None if request.braking is None else tuple(braking),
            margins=margins,
        )

    def close_blocking(self) -> None:
        if self.host is not None:
            self.host.close()
            self.host = None
        for obj in (self._liveliness, self._reports, self._plans, self._publisher):
            try:
                obj.undeclare()
            except Exception as e:  # the session may be closed already
                logger.debug("undeclare: %s", e)
