"""The whole fleet's planner in one process: what the ground station calls at each replan."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from planner.admm import Agent
from planner.config import PlannerConfig
from planner.plan import FleetPlan, Plan, ReplanRequest
from planner.runner import run_lockstep
from planner.safety import plan_clearance
from planner.transport import InProcessTransport, Transport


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
        )


def min_plan_separation(plans: list[Plan]) -> float:
    """Smallest continuous-time distance [m] between any two plans (inf for fewer than two)."""
    best = float("inf")
    for a in range(len(plans)):
        for b in range(a + 1, len(plans)):
            pa, pb = plans[a], plans[b]
            n = min(pa.horizon, pb.horizon)
            gap = plan_clearance(
                pa.positions[: n + 1], pa.velocities[: n + 1], pa.accelerations[:n],
                pb.positions[: n + 1], pb.velocities[: n + 1], pb.accelerations[:n], pa.dt,
            )
            best = min(best, float(np.min(gap)))
    return best
