"""The MPC loop on the ideal plant: replan every `replan_period` from the current state.

The ideal plant is the planning model itself in continuous time (a double integrator driven by
the planned accelerations, held over each step), so what is flown is exactly what was planned;
no MAVLink is involved. `swarm-gcs plan` and the tests use it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from planner.agents.fleet import FleetPlanner
from planner.graph import adjacency
from planner.protocol.plan import FleetPlan, Plan, ReplanRequest
from planner.protocol.transport import Transport, network_transport
from planner.scenarios.mission import Mission
from planner.scenarios.scenario import Scenario

Array = npt.NDArray[np.float64]

SAMPLES_PER_STEP = 10


class FleetPlanning(Protocol):
    """A blocking fleet planner: `planner.agents.fleet.FleetPlanner`, or agents elsewhere."""

    def plan(self, request: ReplanRequest) -> FleetPlan: ...


@dataclass(frozen=True)
class IdealFlight:
    """The executed motion of a scenario on the ideal plant.

    Attributes:
        t: Sample times (K,) [s], SAMPLES_PER_STEP per planning step, t[0] = 0.
        positions: (K, M, 3) [m]; velocities (K, M, 3) [m/s]; accelerations (K, M, 3)
            [m/s^2], the command held at each sample.
        fleet_plans: One FleetPlan per replan.
    """

    t: Array
    positions: Array
    velocities: Array
    accelerations: Array
    fleet_plans: tuple[FleetPlan, ...]


def fly_ideal(
    scenario: Scenario,
    progress: Callable[[int, int], None] | None = None,
    transport: Transport | None = None,
    planner: FleetPlanning | None = None,
) -> IdealFlight:
    """Fly `scenario` on the ideal plant with the distributed planner, its messages carried by
    `transport` (default: in process, losing them as the scenario's [network] says), or with
    `planner` (e.g. agents over zenoh). A drone without a plan keeps flying its last one."""
    cfg = scenario.planner
    m = scenario.size
    if planner is None:
        planner = FleetPlanner(cfg, transport or network_transport(scenario.network))
    flying: list[Plan | None] = [None] * m
    mission = Mission.from_scenario(scenario)
    n_replans = max(1, math.ceil(scenario.duration / cfg.replan_period - 1e-9))
    pos = scenario.starts().astype(float)
    vel = np.zeros((m, 3))
    h = cfg.dt / SAMPLES_PER_STEP
    n_samples = int(round(scenario.duration / h)) + 1
    t_all = np.arange(n_samples, dtype=np.float64) * h
    P = np.zeros((n_samples, m, 3))
    V = np.zeros((n_samples, m, 3))
    A = np.zeros((n_samples, m, 3))
    fleet_plans = []
    for r in range(n_replans):
        t0 = r * cfg.replan_period
        mission.update(t0, pos, vel)
        request = ReplanRequest(
            round_id=r,
            t0=t0,
            positions=pos.copy(),
            velocities=vel.copy(),
            references=mission.targets(),
            adjacency=adjacency(scenario.graph, r, pos),
            independent=scenario.graph.kind == "none",
            braking=None if scenario.failsafe is None else (scenario.failsafe,) * m,
        )
        fp = planner.plan(request)
        fleet_plans.append(fp)
        t1 = min(t0 + cfg.replan_period, scenario.duration)
        lo = int(round(t0 / h))
        hi = int(round(t1 / h)) if r < n_replans - 1 else n_samples - 1
        for i, plan in enumerate(fp.plans):
            flying[i] = plan or flying[i]
        for s in range(lo, hi + 1):
            for i, plan in enumerate(flying):
                if plan is None:  # no plan yet: holds where it starts
                    P[s, i], V[s, i], A[s, i] = pos[i], 0.0, 0.0
                else:
                    P[s, i], V[s, i], A[s, i] = plan.sample(t_all[s])
        pos, vel = P[hi].copy(), V[hi].copy()
        if progress is not None:
            progress(r + 1, n_replans)
    return IdealFlight(t_all, P, V, A, tuple(fleet_plans))
