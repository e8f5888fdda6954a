"""`serve`'s start-of-flight check against the fleet file's [world] (gcs/station/area_check.py):
a vehicle outside the flight area does not take off, gets no command and no setpoint, the log
says why, and the others fly round it."""

from __future__ import annotations

import logging

import pytest
from station_fakes import ScriptedPlanner, fake_station, wait_until
from virtual_time import VirtualClock, run_virtual

from gcs.exceptions import GcsError
from gcs.station import area_check
from gcs.vehicles.session import LinkState
from planner.scenarios.scenario import Scenario, parse_scenario
from planner.world import FLEET_GROUND, BoxObstacle, World


def fenced(size: int = 3) -> Scenario:
    """`size` drones 1 m apart along y at 1 m, each to fly 1 m north, in a fence from
    (-1, -1) to (2, size) with a box above the ground at (1.5, 0)."""
    return parse_scenario(
        {
            "name": "fenced",
            "duration": 3.0,
            "planner": {"horizon": 20, "dt": 0.1, "replan_period": 0.5, "min_separation": 0.3},
            "world": {
                "fence": {"min": [-1.0, -1.0], "max": [2.0, float(size)]},
                "obstacles": [{"kind": "box", "min": [1.7, -0.2, 0.6], "max": [1.9, 0.2, 3.0],
                               "margin": 0.2}],
            },
            "drones": [{"start": [0.0, float(i), 1.0], "goal": [1.0, float(i), 1.0]}
                       for i in range(size)],
        },
        ground=FLEET_GROUND,
    )


def test_a_vehicle_outside_the_fence_stays_out_and_the_others_fly(
    caplog: pytest.LogCaptureFixture,
) -> None:
    scenario = fenced()
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner, at={1: [0.0, 4.5, 1.0]})
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 2.0)
            assert fakes[1].state is LinkState.GROUNDED
            assert fakes[1].commands == [] and fakes[1].setpoints == 0
            assert fakes[1].mode == "HOLD"
            assert [fakes[i].state for i in (0, 2)] == [LinkState.OFFBOARD] * 2
            assert all(not r.is_active(1) and r.is_active(0) for r in planner.requests)
            await gcs.finish()
        assert fakes[1].commands == []  # not even a hold at the end: it was never flown
        assert [i for i, _ in gcs.log.outside_area] == [1]

    with caplog.at_level(logging.ERROR):
        run_virtual(main)
    line = next(r.getMessage() for r in caplog.records if "outside the flight area" in
                r.getMessage())
    assert "vehicle 1 is outside the flight area" in line and "does not take off" in line
    assert "not a point inside the fence (it is 1.500 m outside)" in line


def test_a_landed_vehicle_under_an_obstacle_does_not_take_off() -> None:
    scenario = fenced()
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        # vehicle 0 stands on the ground under the box (its take-off would climb into it)
        gcs, fakes = fake_station(scenario, clock, planner, on_ground=(0, 2),
                                  at={0: [1.8, 0.0, 0.0], 2: [0.0, 2.0, 0.0]})
        async with gcs:
            await gcs.start()
            assert fakes[0].state is LinkState.GROUNDED and fakes[0].commands == []
            assert fakes[2].commands[:2] == ["arm", "takeoff 1"]  # the other one does
            await gcs.finish()
        (i, why), = gcs.log.outside_area
        assert i == 0 and "world.obstacles[0]" in why and "take-off" in why

    run_virtual(main)


def test_nothing_to_fly_when_every_vehicle_is_outside() -> None:
    scenario = fenced(2)
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, _ = fake_station(scenario, clock, planner,
                              at={0: [5.0, 0.0, 1.0], 1: [0.0, 1.0, 0.2]})
        async with gcs:
            with pytest.raises(GcsError, match="outside the flight area"):
                await gcs.start()

    run_virtual(main)


def test_the_check_itself() -> None:
    world = fenced().planner.world
    assert world.floor == 0.5  # a fleet file's default: 0.5 m above its ground, z = 0
    assert area_check.refusal(world, [0.0, 0.0, 1.0], True, 1.0) is None
    assert "floor" in (area_check.refusal(world, [0.0, 0.0, 0.2], True, 1.0) or "")
    assert area_check.refusal(world, [0.0, 0.0, 0.0], False, 1.0) is None  # on the ground
    assert "fence" in (area_check.refusal(world, [2.5, 0.0, 0.0], False, 1.0) or "")
    assert "unknown" in (area_check.refusal(world, [float("nan")] * 3, False, 1.0) or "")
    # under the box but only taking off to below it: fine
    low = World(obstacles=(BoxObstacle((1.7, -0.2, 1.6), (1.9, 0.2, 3.0), 0.2),))
    assert area_check.refusal(low, [1.8, 0.0, 0.0], False, 1.0) is None
    assert area_check.refusal(low, [1.8, 0.0, 0.0], False, 1.5) is not None
