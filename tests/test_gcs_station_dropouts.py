"""GroundStation on virtual time: a lost vehicle is planned around as an obstacle, a failsafe
is reported and not fought, a vehicle that refuses offboard is flown around."""

from __future__ import annotations

import logging

import numpy as np
from station_fakes import (
    ScriptedPlanner,
    fake_station,
    flown_round,
    line_scenario,
    wait_until,
)
from virtual_time import VirtualClock, run_virtual

from gcs.station.fleet_health import HEALTH_PERIOD, OFFBOARD_CONFIRM_TIMEOUT
from gcs.vehicles.session import LinkState

LOST_TIMEOUT = 1.5  # StationConfig's default [s]
DEADLINE = 0.4  # 0.8 of line_scenario's replan period [s]: a request is read at t0 - this


def test_a_lost_vehicle_is_reported_dropped_and_planned_around_as_an_obstacle() -> None:
    scenario = line_scenario()
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 1.0)
            fakes[1].kill()
            last_p, last_v = gcs.state_of(1)
            await wait_until(gcs, 1.0 + LOST_TIMEOUT + 0.2)
            sent = fakes[1].setpoints
            await wait_until(gcs, 4.0)
            assert fakes[1].setpoints == sent  # nothing more for the lost vehicle
            assert [flown_round(gcs, i) for i in (0, 2)] == [7, 7]  # the others fly on
            await gcs.finish()
        [event] = gcs.log.lost
        assert event.vehicle == 1
        assert LOST_TIMEOUT < event.t - event.last_telemetry < LOST_TIMEOUT + 0.06
        assert 0.98 < event.last_telemetry <= 1.0
        assert np.allclose(event.position, last_p) and np.allclose(event.velocity, last_v)
        assert LinkState.LOST in fakes[1].states
        # its stream stopped once its telemetry was STALE_RELEASE old (no attitude is flown
        # blind), well before it was declared lost
        assert fakes[1].released[0].startswith("no telemetry for 0.5")
        assert fakes[1].released[-1] == "lost"
        assert "hold" not in fakes[1].commands  # not commanded: it may be anywhere
        [request] = [r for r in planner.requests if r.t0 - DEADLINE > event.t][:1]
        assert request.active is not None and list(request.active) == [True, False, True]
        still, coasting = request.obstacles
        assert np.allclose(still.positions, last_p)  # where it was last seen, all horizon
        # moving when lost: also coasting at its last velocity for lost_coast = 1 s
        assert np.linalg.norm(last_v) > 0.1
        assert np.allclose(coasting.positions[0], last_p + last_v * 1.0)
        assert planner.results[request.round_id].plans[1] is None
        assert gcs.log.failsafes == []

    run_virtual(main)


def test_a_failsafe_is_reported_not_fought_and_planned_around() -> None:
    scenario = line_scenario()
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 1.2)
            fakes[2].failsafe("LAND")
            await wait_until(gcs, 1.3)
            assert not gcs.active()[2]
            await wait_until(gcs, 3.0)
            where, _ = gcs.state_of(2)
            await gcs.finish()
        [(vehicle, t, mode, cause)] = gcs.log.failsafes
        assert (vehicle, mode, cause) == (2, "LAND", "other")  # the link was fine: not resumed
        assert 1.2 <= t < 1.2 + 0.02 + 0.05  # within a telemetry sample and a health check
        assert LinkState.FAILSAFE in fakes[2].states and fakes[2].released == ["failsafe"]
        # not fought: never switched back to offboard, nor to hold at the end
        assert fakes[2].commands == ["offboard"] and fakes[2].mode == "LAND"
        assert [f.commands for f in fakes[:2]] == [["offboard", "hold"]] * 2
        after = [r for r in planner.requests if r.t0 - DEADLINE > t]
        assert after and all(r.active is not None and not r.active[2] for r in after)
        # planned around from where it is now (it still reports): the last request's obstacle
        [obstacle] = after[-1].obstacles  # at rest: no coasting copy
        assert np.linalg.norm(obstacle.positions[0] - where) < 0.02
        assert gcs.log.lost == []

    run_virtual(main)


def test_a_vehicle_that_refuses_offboard_is_flown_around() -> None:
    scenario = line_scenario()
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner, refuse_offboard=(0,))
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 1.0)
            await gcs.finish()
        assert list(gcs.active()) == [False, True, True]
        assert fakes[0].released == ["no offboard"]
        request = planner.requests[-1]
        assert request.active is not None and not request.active[0]
        assert np.allclose(request.obstacles[0].positions[0], scenario.drones[0].start, atol=0.02)

    run_virtual(main)


def test_a_vehicle_that_never_reports_offboard_is_a_failsafe_after_the_confirm_timeout() -> None:
    scenario = line_scenario()
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner, ignore_offboard=(1,))
        async with gcs:
            await gcs.start()
            await wait_until(gcs, OFFBOARD_CONFIRM_TIMEOUT - 0.1)
            assert gcs.log.failsafes == [] and gcs.active()[1]  # its heartbeat may be late
            await wait_until(gcs, OFFBOARD_CONFIRM_TIMEOUT + 0.1)
            await gcs.finish()
        [(vehicle, t, mode, cause)] = gcs.log.failsafes
        assert (vehicle, mode, cause) == (1, "HOLD", "other")
        # first seen in offboard at a health check, declared at one after the timeout
        assert OFFBOARD_CONFIRM_TIMEOUT <= t <= OFFBOARD_CONFIRM_TIMEOUT + 2 * HEALTH_PERIOD + 1e-6
        assert fakes[1].released == ["failsafe"]

    run_virtual(main)


def test_a_vehicle_off_its_plan_beyond_the_tracking_margin_is_counted_and_warned(caplog) -> None:
    scenario = line_scenario()
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner, tracking_margin=0.2)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 1.5)
            assert gcs.log.beyond_tracking_margin == 0  # the fakes come within 0.1 m of their plans
            fakes[2].position = fakes[2].position + np.array([0.0, 0.4, 0.0])  # a gust: 0.4 m
            await wait_until(gcs, 3.0)
            await gcs.finish()
        assert gcs.log.beyond_tracking_margin > 0
        assert max(gcs.log.tracking_errors[2]) > 0.39
        assert max(max(gcs.log.tracking_errors[i]) for i in (0, 1)) < 0.2

    with caplog.at_level(logging.WARNING, logger="gcs.streaming.streamer"):
        run_virtual(main)
    warned = [r.getMessage() for r in caplog.records if "tracking margin" in r.getMessage()]
    assert warned and all(m.startswith("vehicle 2 is 0.") for m in warned)
    assert len(warned) == 1  # within 5 s: once for the fleet (the count says how many)
