"""The whole fleet's planner in one process: what the ground station calls at each replan."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from planner.agents.agent import Agent
from planner.agents.runner import run_lockstep
from planner.config import PlannerConfig
from planner.protocol.plan import FleetPlan, Plan, ReplanRequest
from planner.protocol.transport import InProcessTransport, Transport
from planner.safety.continuous import clearance


class FleetPlanner:
    """Runs one agent per active drone, in lock step over an in-process transport.

    Agents persist between calls: each keeps its last flown plan, the next round's warm start
    and fallback.
    """

    def __init__(self, config: PlannerConfig, transport: Transport | None = None) -> None:
        self.config = config
        self.transport: Transport = transport or InProcessTransport()
        self.agents: dict[int, Agent] = {}

    def plan(self, request: ReplanRequest) -> FleetPlan:
        """Plan every active drone of `request`; synchronous and CPU-bound."""
        tick = time.perf_counter()
        active = [i for i in range(request.size) if request.is_active(i)]
        for i in active:
            if i not in self.agents:
                self.agents[i] = Agent(i, self.config)
        agents = {i: self.agents[i] for i in active}
        if request.flown is None:
            # The committed plans every agent must know: in one process, the agents' own.
            committed = tuple(
                self.agents[i].previous if i in self.agents else None for i in range(request.size)
            )
            request = dataclasses.replace(request, flown=committed)
        lost_before = getattr(self.transport, "dropped", 0)
        plans = run_lockstep(agents, request, self.transport)
        forget = getattr(self.transport, "forget_round", None)
        if forget is not None:
            forget(request.round_id)
        wall = time.perf_counter() - tick
        spans = [s for a in agents.values() if (s := a.iteration_span) is not None]
        iterating = max(s[1] for s in spans) - min(s[0] for s in spans) if spans else 0.0
        ordered: list[Plan | None] = [plans.get(i) for i in range(request.size)]
        flown = [p for p in ordered if p is not None]
        return FleetPlan(
            round_id=request.round_id,
            plans=tuple(ordered),
            iterations=max((p.iterations for p in flown), default=0),
            primal_residual=max((p.primal_residual for p in flown), default=0.0),
            dual_residual=max((p.dual_residual for p in flown), default=0.0),
            fallbacks=tuple(p.drone for p in flown if p.fallback),
            wall_time=wall,
            min_planned_separation=min_plan_separation(flown),
            uncertified=tuple(p.drone for p in flown if not p.certified),
            messages_lost=getattr(self.transport, "dropped", 0) - lost_before,
            iteration_time=iterating,
        )


def min_plan_separation(plans: list[Plan], chunk: int = 4096) -> float:
    """Smallest continuous-time distance [m] between any two plans (inf for fewer than two),
    over their common steps; all pairs as arrays, `chunk` pairs at a time."""
    if len(plans) < 2:
        return float("inf")
    n = min(p.horizon for p in plans)
    P = np.stack([p.positions[:n] for p in plans])
    V = np.stack([p.velocities[:n] for p in plans])
    A = np.stack([p.accelerations[:n] for p in plans])
    lo, hi = np.triu_indices(len(plans), k=1)
    best = float("inf")
    for s in range(0, lo.size, chunk):
        a, b = lo[s:s + chunk], hi[s:s + chunk]
        gap = clearance(P[a] - P[b], V[a] - V[b], A[a] - A[b], plans[0].dt)
        best = min(best, float(gap.min()))
    return best
