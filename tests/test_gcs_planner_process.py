"""The planner worker process: typed messages over the pipe, the same plans as in-process."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gcs.config.station import StationConfig
from gcs.exceptions import GcsError
from gcs.planning.backends import UnbuiltPlanner
from gcs.planning.planner_process import Failed, Planned, ProcessPlanner, Worker, answer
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


async def test_a_worker_spawned_ahead_plans_with_the_configuration_it_is_given_later() -> None:
    """The station spawns the worker while it connects (`UnbuiltPlanner.prepare`) and builds
    the planner once the vehicles' estimation margin is known: the worker plans with the
    configuration sent after its start, not one it was born with."""
    scenario = two_drones()
    request = first_request(scenario)
    wider = dataclasses.replace(scenario.planner, min_separation=0.9)
    worker = Worker()
    planner = ProcessPlanner(wider, worker=worker)
    try:
        await planner.start()
        result = await planner.plan(request)
    finally:
        await planner.close()
    assert not worker.process.is_alive()
    local = FleetPlanner(wider).plan(request)
    for ours, theirs in zip(result.plans, local.plans):
        assert ours is not None and theirs is not None
        assert np.allclose(ours.accelerations, theirs.accelerations, atol=1e-6)


async def test_a_spare_worker_the_station_never_used_is_stopped() -> None:
    """A start that fails before the planner is built (a vehicle that never connects) leaves
    no worker behind: `close` ends the spare; without a process planner there is none."""
    unbuilt = UnbuiltPlanner(StationConfig())
    unbuilt.prepare()
    spare = unbuilt.spare
    assert spare is not None and spare.process.is_alive()
    await unbuilt.close()
    assert unbuilt.spare is None and not spare.process.is_alive()
    assert spare.process.exitcode == 0  # it left at the pipe's end, not terminated
    threaded = UnbuiltPlanner(StationConfig(planner_process=False))
    threaded.prepare()
    assert threaded.spare is None
