"""The station's side of planner agents over zenoh: publish each request, collect the plans.

`ZenohFleet` is a fleet planner (what `planner.agents.fleet.FleetPlanner` is in one process) whose
agents run elsewhere (`swarm-gcs agent`, planner/agents/host.py): it puts each `ReplanRequest`
on ``swarm-gcs/<fleet>/request`` with the planner settings and the agents' time budget, and
collects the plans from ``plan/<drone>`` until every live agent has answered or the budget
plus `RETURN_MARGIN` is over. A missing plan is None: that vehicle stays on its current plan
(the station's rule for a late plan).

Membership is by liveliness tokens (``alive/agent/<drone>``): an agent that is not alive gets
no edges in the request's graph, so the others plan around its vehicle's committed plan (which
it keeps flying, to rest) without waiting for its messages; an agent that comes back is in the
next request's graph.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs.exceptions import GcsError
from planner.agents.fleet import min_plan_separation
from planner.config import PlannerConfig
from planner.graph import topology
from planner.protocol import wire
from planner.protocol.plan import FleetPlan, Plan, ReplanRequest
from planner.protocol.zenoh_transport import (
    DropLog,
    alive_key,
    note_liveliness,
    open_session,
    plan_key,
    received_plan,
    request_key,
)

logger = logging.getLogger(__name__)

RETURN_MARGIN = 0.1
"""[s] The station waits this long past the agents' budget for their plans to arrive."""
AGENTS_TIMEOUT = 60.0
"""[s] `wait_for_agents` waits this long for the agents' liveliness tokens by default."""


class ZenohFleet:
    """The fleet's planner with its agents over zenoh; a blocking planner (`plan`) and, through
    `start`/`plan_async`/`close`, a `gcs.planning.backends.Planner`.

    Args:
        config: Planner settings, sent to the agents with each request.
        fleet: Fleet name (the key prefix).
        budget: [s] The agents' time for a round, from the request's arrival.
        size: Drones in the fleet (the agents `start` waits for: all of them).
        zenoh_file: The station's zenoh JSON5 config (None: defaults, multicast scouting off).
        zenoh_settings: Settings on top of it, e.g. {"mode": "router", "listen/endpoints": [...]}.
        session: An open session to use instead (the caller's, not closed here).
    """

    def __init__(
        self,
        config: PlannerConfig,
        fleet: str,
        budget: float,
        size: int,
        zenoh_file: str | Path | None = None,
        zenoh_settings: Mapping[str, Any] | None = None,
        session: Any = None,
    ) -> None:
        self.config = config
        self.fleet = fleet
        self.budget = budget
        self.size = size
        self._own_session = session is None
        self.session = open_session(zenoh_file, zenoh_settings) if session is None else session
        self.drops = DropLog(f"plans of fleet {fleet}")
        self.request_bytes = 0
        self._cond = threading.Condition()
        self._alive: set[int] = set()
        self._reports: dict[int, dict[int, wire.PlanReport]] = {}
        self._round: int | None = None
        self._flying: dict[int, Plan] = {}
        self._publisher = self.session.declare_publisher(request_key(fleet), express=True)
        self._plans = self.session.declare_subscriber(plan_key(fleet), self._on_plan)
        self._liveliness = self.session.liveliness().declare_subscriber(
            alive_key(fleet), self._on_alive, history=True
        )

    # ------------------------------------------------------------------ zenoh's thread
    def _on_alive(self, sample: Any) -> None:
        drone, came = note_liveliness(sample, self._alive, self._cond)
        if drone is not None:
            logger.info("agent %d %s", drone, "alive" if came else "gone")

    def _on_plan(self, sample: Any) -> None:
        report = received_plan(sample, self.fleet, self.size, self.drops)
        if report is None:
            return
        with self._cond:
            if self._round is None or report.plan.round_id != self._round:
                late = "stale"
            else:
                late = ""
                self._reports.setdefault(report.plan.round_id, {})[report.plan.drone] = report
                self._cond.notify_all()
        if late:
            self.drops.drop(late, f"plan of drone {report.plan.drone} for round "
                            f"{report.plan.round_id}")

    # ------------------------------------------------------------------ membership
    def alive(self) -> frozenset[int]:
        """The drones whose agents hold a liveliness token now."""
        with self._cond:
            return frozenset(self._alive)

    def wait_for_agents(self, drones: Iterable[int] | None = None,
                        timeout: float = AGENTS_TIMEOUT) -> None:
        """Block until the agents of `drones` (default: all) are alive; GcsError after
        `timeout` [s]."""
        wanted = set(range(self.size) if drones is None else drones)
        end = time.monotonic() + timeout
        with self._cond:
            while not wanted <= self._alive:
                if self.session is None:
                    raise GcsError("the planner's zenoh session was closed while waiting "
                                   "for its agents")
                left = end - time.monotonic()
                if left <= 0:
                    missing = sorted(wanted - self._alive)
                    raise GcsError(
                        f"no planner agent for drones {missing} of fleet {self.fleet!r} within "
                        f"{timeout:g} s; start them with `swarm-gcs agent --fleet {self.fleet} "
                        f"--drones ...` on the same zenoh network"
                    )
                self._cond.wait(min(left, 0.5))  # slices: close_blocking can end the wait

    # ------------------------------------------------------------------ planning
    def plan(self, request: ReplanRequest) -> FleetPlan:
        """Publish `request`, collect the plans by the deadline (blocking)."""
        tick = time.perf_counter()
        if request.flown is None:
            # The plans the vehicles fly: the last one each drone's agent returned.
            flown = tuple(self._flying.get(i) for i in range(request.size))
            request = replace(request, flown=flown)
        alive = self.alive()
        active = np.ones(request.size, bool) if request.active is None else request.active
        dead = np.array([i not in alive for i in range(request.size)])
        adjacency = np.asarray(request.adjacency, bool) & ~dead[None, :] & ~dead[:, None]
        # computed once here, so that no agent needs the whole graph for its stopping rule
        components, diameters = topology(adjacency, active)
        request = replace(request, adjacency=adjacency, components=components,
                          diameters=diameters)
        expected = {i for i in range(request.size) if active[i] and not dead[i]}
        payload = wire.encode_request(
            wire.RequestEnvelope(request, self.config, self.budget), self.fleet
        )
        rid = request.round_id
        with self._cond:
            self._round = rid
            self._reports = {rid: {}}
        self._publisher.put(payload)
        self.request_bytes += len(payload)
        end = time.monotonic() + self.budget + RETURN_MARGIN
        with self._cond:
            while not expected <= set(self._reports[rid]):
                left = end - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(left)
            reports = dict(self._reports.pop(rid))
            self._round = None
        missing = sorted(expected - set(reports))
        if missing:
            logger.warning("round %d: no plan from the agents of %s by the deadline; they "
                           "stay on their current plans", rid, missing)
        ordered: list[Plan | None] = [
            reports[i].plan if i in reports and active[i] else None for i in range(request.size)
        ]
        for i, p in enumerate(ordered):
            if p is not None:
                self._flying[i] = p
        got = [p for p in ordered if p is not None]
        return FleetPlan(
            round_id=rid,
            plans=tuple(ordered),
            iterations=max((p.iterations for p in got), default=0),
            primal_residual=max((p.primal_residual for p in got), default=0.0),
            dual_residual=max((p.dual_residual for p in got), default=0.0),
            fallbacks=tuple(p.drone for p in got if p.fallback),
            wall_time=time.perf_counter() - tick,
            min_planned_separation=min_plan_separation(got),
            uncertified=tuple(p.drone for p in got if not p.certified),
            # what the agents waited for in vain, each message counted by its receiver
            messages_lost=sum(r.missing for r in reports.values()),
            # the longest agent's (their clocks differ: only durations travel)
            iteration_time=max((r.iterating for r in reports.values()), default=None),
        )

    def close_blocking(self) -> None:
        """Undeclare everything; close the session when it is ours (idempotent)."""
        for obj in (self._liveliness, self._plans, self._publisher):
            try:
                obj.undeclare()
            except Exception as e:  # already closed
                logger.debug("undeclare: %s", e)
        if self._own_session and self.session is not None:
            self.session.close()
        with self._cond:
            self.session = None
            self._cond.notify_all()


class AgentsPlanner:
    """A `gcs.planning.backends.Planner` whose agents run over zenoh: `fleet` and, when the station
    spawned them, the agents' processes (stopped by `close`)."""

    def __init__(self, fleet: ZenohFleet, processes: Any = None,
                 timeout: float = AGENTS_TIMEOUT) -> None:
        self.fleet = fleet
        self.processes = processes
        self.timeout = timeout

    async def start(self) -> None:
        if self.processes is not None:
            await asyncio.to_thread(self.processes.start)
        await asyncio.to_thread(self.fleet.wait_for_agents, None, self.timeout)

    async def plan(self, request: ReplanRequest) -> FleetPlan:
        return await asyncio.to_thread(self.fleet.plan, request)

    async def close(self) -> None:
        if self.processes is not None:
            await asyncio.to_thread(self.processes.stop)
        await asyncio.to_thread(self.fleet.close_blocking)
