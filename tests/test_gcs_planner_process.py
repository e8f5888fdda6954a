"""The planner worker process: typed messages over the pipe, the same plans as in-process."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gcs.exceptions import GcsError
from gcs.planning.planner_process import Failed, Planned, ProcessPlanner, answer
from planner.agents.fleet import FleetPlanner
from planner.graph import adjacency
from planner.protocol.plan import ReplanRequest
from planner.scenarios.scenario import Scenario, parse_scenario


def two_drones() -> Scenario:
    return parse_scenario(
        {
            "name": "pair",
            "duration": 2.0,
            "planner": {"horizon": 10, "dt": 0.1, "replan_period": 0.5},
            "drones": [
                {"start": [0.0, 0.0, 1.0], "goal": [1.0, 0.0, 1.0]},
                {"start": [0.0, 1.0, 1.0], "goal": [1.0, 1.0, 1.0]},
            ],
        }
    )


def first_request(scenario: Scenario) -> ReplanRequest:
    starts = scenario.starts()
    return ReplanRequest(
        round_id=0,
        t0=0.0,
        positions=starts,
        velocities=np.zeros_like(starts),
        references=scenario.goals(),
        adjacency=adjacency(scenario.graph, 0, starts),
    )


def test_answer_wraps_plans_and_failures() -> None:
    scenario = two_drones()
    request = first_request(scenario)
    reply = answer(FleetPlanner(scenario.planner), request)
    assert isinstance(reply, Planned) and reply.result.round_id == 0
    broken = dataclasses.replace(request, flown=(None,))  # one flown plan for two drones
    failed = answer(FleetPlanner(scenario.planner), broken)
    assert isinstance(failed, Failed) and failed.error.startswith("IndexError")


async def test_the_worker_plans_as_in_process_and_reports_failures() -> None:
    scenario = two_drones()
    request = first_request(scenario)
    planner = ProcessPlanner(scenario.planner)
    try:
        await planner.start()
        result = await planner.plan(request)
        with pytest.raises(GcsError, match="the planner failed: IndexError"):
            await planner.plan(dataclasses.replace(request, flown=(None,)))
    finally:
        await planner.close()
    local = FleetPlanner(scenario.planner).plan(request)
    assert result.round_id == 0 and len(result.plans) == 2
    for ours, theirs in zip(result.plans, local.plans):
        assert ours is not None and theirs is not None
        assert np.allclose(ours.accelerations, theirs.accelerations, atol=1e-6)
