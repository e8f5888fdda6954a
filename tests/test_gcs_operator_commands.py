"""An operator's commands on a flying fleet (fake vehicles, virtual time): hold and land take a
vehicle out of the flight and the others plan around it; resume flies a held vehicle again once
it holds still; goals take the zenoh path's checks; nothing is taken outside the flight."""

from __future__ import annotations

import json

import numpy as np
import pytest
from station_fakes import ScriptedPlanner, fake_station, line_scenario, wait_until
from virtual_time import VirtualClock, run_virtual

from gcs.exceptions import OperatorCommandError
from gcs.station.operator.commands import RESUME_SPEED
from gcs.station.operator.goals import parse_goal
from gcs.vehicles.session import LinkState


def test_hold_takes_a_vehicle_out_and_the_others_plan_around_where_it_is() -> None:
    scenario = line_scenario(3)
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 1.0)
            [outcome] = await gcs.commands.run("hold", [1])
            assert outcome.ok and outcome.detail == "hold", outcome
            assert fakes[1].mode == "HOLD" and fakes[1].commands[-1] == "hold"
            sent = fakes[1].setpoints
            rounds = len(planner.requests)
            await wait_until(gcs, 3.0)
            assert fakes[1].setpoints == sent  # no setpoint after the hold
            later = planner.requests[rounds:]
            assert later and all(not r.is_active(1) and r.is_active(0) for r in later)
            # planned around from where it is at each replan (it brakes in HOLD)
            p1, _ = gcs.state_of(1)
            nearest = min(float(np.linalg.norm(o.positions[0] - p1)) for o in later[-1].obstacles)
            assert nearest < 0.05
            assert [f.mode for f in fakes] == ["OFFBOARD", "HOLD", "OFFBOARD"]
            assert gcs.log.operator_commands == [(pytest.approx(1.0, abs=0.05), "hold", 1, "hold")]
            # a landing vehicle too is planned around where it is
            [landed] = await gcs.commands.run("land", [2])
            assert landed.ok and fakes[2].mode == "LAND"
            rounds = len(planner.requests)
            await wait_until(gcs, 4.5)
            later = planner.requests[rounds:]
            assert later and all(not r.is_active(2) and r.is_active(0) for r in later)
            p2, _ = gcs.state_of(2)
            nearest = min(float(np.linalg.norm(o.positions[0] - p2)) for o in later[-1].obstacles)
            assert nearest < 0.05
            await gcs.finish()

    run_virtual(main)


def test_resume_flies_a_held_vehicle_again_once_it_holds_still() -> None:
    scenario = line_scenario(3)
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 1.0)
            await gcs.commands.run("hold", [1])
            [early] = await gcs.commands.run("resume", [1])  # still braking
            assert not early.ok and early.detail.startswith("still moving at ")
            assert f"below {RESUME_SPEED:g} m/s" in early.detail
            await wait_until(gcs, 3.0)
            rounds = len(planner.requests)
            sent = fakes[1].setpoints
            [outcome] = await gcs.commands.run("resume", [1])
            assert outcome.ok and outcome.detail == "offboard", outcome
            assert fakes[1].mode == "OFFBOARD" and fakes[1].state is LinkState.OFFBOARD
            await wait_until(gcs, 5.0)
            assert fakes[1].setpoints > sent + 50  # streamed again, 50 Hz
            later = planner.requests[rounds + 1 :]
            assert later and all(r.is_active(1) and not r.obstacles for r in later)
            assert gcs.fleet.plan_at(1, gcs.time()) is not None
            [twice] = await gcs.commands.run("resume", [1])
            assert not twice.ok
            assert twice.detail == "not held by the operator (offboard): not resumed"
            await gcs.finish()

    run_virtual(main)


def test_a_vehicle_that_refuses_offboard_on_resume_is_held_again() -> None:
    scenario = line_scenario(2)
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 1.0)
            await gcs.commands.run("hold", [0])
            await wait_until(gcs, 3.0)
            fakes[0].refuse_offboard = True
            [outcome] = await gcs.commands.run("resume", [0])
            assert not outcome.ok and "offboard start failed: refused by the test" in outcome.detail
            assert fakes[0].state is LinkState.HOLD and fakes[0].commands[-1] == "hold"
            assert not gcs.active()[0] and 0 in gcs.commands.held
            await gcs.finish()

    run_virtual(main)


def test_hold_all_land_one_only_held_vehicles_resume_then_land_all() -> None:
    scenario = line_scenario(3)
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 1.0)
            outcomes = await gcs.commands.run("hold", gcs.commands.vehicles("all"))
            assert [o.ok for o in outcomes] == [True] * 3
            assert [f.mode for f in fakes] == ["HOLD"] * 3 and not gcs.fleet.any_active()
            [again] = await gcs.commands.run("hold", [2])
            assert again.ok and again.detail == "hold: not commanded"
            [landed] = await gcs.commands.run("land", [0])  # a held vehicle lands
            assert landed.ok and fakes[0].mode == "LAND" and landed.detail == "landing"
            await wait_until(gcs, 3.0)
            outcomes = await gcs.commands.run("resume", [0, 1, 2])
            assert [o.ok for o in outcomes] == [False, True, True]
            assert outcomes[0].detail == "not held by the operator (landing): not resumed"
            assert [f.mode for f in fakes] == ["LAND", "OFFBOARD", "OFFBOARD"]
            outcomes = await gcs.commands.run("land", gcs.commands.vehicles("all"))
            assert [(o.ok, o.detail) for o in outcomes] == [
                (True, "landing: not commanded"), (True, "landing"), (True, "landing")
            ]
            assert [f.mode for f in fakes] == ["LAND"] * 3
            await gcs.finish()

    run_virtual(main)


def test_commands_outside_the_flight_and_malformed_ones_are_refused() -> None:
    scenario = line_scenario(2)
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner)
        async with gcs:
            with pytest.raises(OperatorCommandError, match="the station is idle, not flying"):
                await gcs.commands.run("hold", [0])
            await gcs.start()
            with pytest.raises(OperatorCommandError, match="unknown; expected one of"):
                await gcs.commands.run("explode", [0])
            for bad, message in ((["0"], "vehicle '0': expected an index"),
                                 ([5], "drone 5 is not in this fleet of 2"),
                                 ("some", 'expected "all" or a list')):  # fmt: skip
                with pytest.raises(ValueError, match=message):
                    gcs.commands.vehicles(bad)
            await gcs.finish()
            with pytest.raises(OperatorCommandError, match="the station is done"):
                await gcs.commands.run("resume", [0])
        assert all("hold" not in f.commands[:-1] for f in fakes)

    run_virtual(main)


def test_a_goal_from_the_console_takes_the_checks_of_a_goal_over_zenoh() -> None:
    scenario = line_scenario(3)
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, _ = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            for drone, goal in ((1, [1, 2, "z"]), (3, [1, 2, 3]), (0, [1.0, float("inf"), 0])):
                with pytest.raises(ValueError) as console:
                    gcs.commands.set_goal(drone, goal)
                with pytest.raises(ValueError) as zenoh:
                    parse_goal(f"swarm-gcs/f/goal/{drone}", json.dumps(goal).encode(), 3)
                assert str(zenoh.value).endswith(str(console.value)), (console, zenoh)
            outcome = gcs.commands.set_goal(2, [2.5, 2.0, 1.5])
            assert outcome.ok and outcome.detail == "goal 2.5, 2, 1.5"
            assert gcs.mission.goal(2).tolist() == [2.5, 2.0, 1.5]
            await wait_until(gcs, 1.5)
            assert planner.requests[-1].references[2].tolist() == [2.5, 2.0, 1.5]
            await gcs.finish()

    run_virtual(main)
