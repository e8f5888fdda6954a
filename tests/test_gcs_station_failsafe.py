"""The station fails safe: a stalled loop stops the offboard streams (watchdog thread), a stall
is not taken for lost vehicles, a dead planner is restarted or the fleet holds, a stop during
takeoff holds, repeating log lines are rate-limited."""

from __future__ import annotations

import asyncio
import logging
import os
import signal
import time

import numpy as np
import pytest
from station_fakes import (
    FakeVehicle,
    ScriptedPlanner,
    fake_station,
    line_scenario,
    wait_until,
)
from virtual_time import VirtualClock, run_virtual

from flightmath.log_throttle import Throttle
from gcs.config.vehicles import VehicleConfig
from gcs.exceptions import PlannerUnavailableError
from gcs.planning.planner_process import RESTARTS, ProcessPlanner
from gcs.station.fleet_health import FleetHealth
from gcs.vehicles.session import LinkState
from planner.protocol.plan import FleetPlan, ReplanRequest


def test_a_blocked_loop_stops_the_offboard_streams_from_the_watchdog_thread() -> None:
    """Real time: the loop blocks for 1 s; the watchdog (0.3 s) releases every vehicle while
    the loop is still blocked, so MAVSDK stops re-sending the stale setpoint."""
    scenario = line_scenario(2)
    planner = ScriptedPlanner(scenario.planner)

    async def main() -> None:
        gcs, fakes = fake_station(
            scenario, time.monotonic, planner, stall_timeout=0.3  # type: ignore[arg-type]
        )
        async with gcs:
            await gcs.start()
            await asyncio.sleep(0.5)
            assert all(f.released == [] for f in fakes)
            time.sleep(1.0)  # noqa: ASYNC251 - the stall under test
            released = [list(f.released) for f in fakes]  # read before the loop runs again
            await gcs.finish()
        stalled = "setpoint streamer stalled for 0."
        assert all(len(r) == 1 and r[0].startswith(stalled) for r in released)
        assert gcs.log.stalls == 1

    asyncio.run(main())


class _Session:
    """Just enough of a session for the health check."""

    def __init__(self) -> None:
        self.index = 0
        self.state = LinkState.OFFBOARD
        from gcs.vehicles.session import Telemetry

        self.telemetry = Telemetry(flight_mode="OFFBOARD", last_update=0.0)

    def set_state(self, state: LinkState, reason: str = "") -> None:
        self.state = state


def test_a_stall_of_the_station_is_not_taken_for_a_lost_vehicle() -> None:
    """After a 2 s stall of the loop the first health check sees 2 s of silence, but the
    telemetry is only queued: no vehicle is declared lost for it, for STALL_GRACE (the
    setpoint streamer's process, frozen with the station, catches up meanwhile)."""
    session = _Session()
    lost: list[float] = []
    health = FleetHealth([session], 1.5, lambda: 0.0, lambda s, t: lost.append(t), print)  # type: ignore[list-item]
    health.check(0.0)
    health.check(0.05)
    health.check(2.05)  # the loop was blocked from 0.05 to 2.05 s
    assert lost == [] and session.state is LinkState.OFFBOARD and health.stalls == 1
    health.check(2.1)  # the queued samples not read yet: within the grace
    assert lost == []
    session.telemetry.last_update = 2.06  # the queued samples are read
    health.check(2.15)
    assert lost == []
    for k in range(1, 40):  # a real silence is still found: checks every 50 ms to 4.1 s
        health.check(2.15 + 0.05 * k)
    assert lost and session.state is LinkState.LOST


class _DyingPlanner(ScriptedPlanner):
    """Its worker is gone for good from round `dies_at` on."""

    def __init__(self, *args: object, dies_at: int, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.dies_at = dies_at

    async def plan(self, request: ReplanRequest) -> FleetPlan:
        if request.round_id >= self.dies_at:
            raise PlannerUnavailableError("the worker exited with code -9 after 3 restarts")
        return await super().plan(request)


def test_a_planner_that_cannot_be_restarted_ends_the_flight_and_the_fleet_holds() -> None:
    scenario = line_scenario()
    planner = _DyingPlanner(scenario.planner, dies_at=8)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            with pytest.raises(PlannerUnavailableError, match="holding the fleet"):
                await gcs.fly(30.0)
            assert gcs.time() < 5.0  # not the whole 30 s
            await gcs.finish()
        assert all(f.commands[-1] == "hold" and f.mode == "HOLD" for f in fakes)

    run_virtual(main)


def test_a_stop_during_takeoff_holds_the_vehicles_taking_off() -> None:
    """SIGTERM while vehicle 1 takes off: `serve` cancels the start and finishes; the vehicle
    taking off is commanded to hold (it was not: the log said so all the same)."""
    scenario = line_scenario(2)
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner, on_ground=(1,))
        async with gcs:
            starting = asyncio.ensure_future(gcs.start())
            await asyncio.sleep(1.0)
            assert fakes[1].state is LinkState.TAKING_OFF
            starting.cancel()
            await asyncio.gather(starting, return_exceptions=True)
            await gcs.finish()
        assert fakes[1].commands[-1] == "hold" and fakes[1].mode == "HOLD"

    run_virtual(main)


def test_a_killed_planner_worker_is_restarted_then_given_up() -> None:
    scenario = line_scenario(2)
    planner = ProcessPlanner(scenario.planner)
    fakes_cfg = [VehicleConfig("fake://0", 1), VehicleConfig("fake://1", 2)]
    assert len(fakes_cfg) == scenario.size

    def request(round_id: int) -> ReplanRequest:
        starts = scenario.starts()
        return ReplanRequest(
            round_id=round_id,
            t0=0.0,
            positions=starts,
            velocities=np.zeros_like(starts),
            references=np.array([d.goal for d in scenario.drones]),
            adjacency=~np.eye(2, dtype=bool),
        )

    async def main() -> None:
        try:
            await planner.start()
            assert (await planner.plan(request(0))).round_id == 0
            os.kill(planner._process.pid, signal.SIGKILL)
            planner._process.join(5.0)
            assert (await planner.plan(request(1))).round_id == 1  # a new worker
            assert planner.restarts == 1
            planner.restarts = RESTARTS
            os.kill(planner._process.pid, signal.SIGKILL)
            planner._process.join(5.0)
            with pytest.raises(PlannerUnavailableError, match="exited with code -9"):
                await planner.plan(request(2))
        finally:
            await planner.close()

    asyncio.run(main())


def test_repeating_log_lines_are_rate_limited(caplog: pytest.LogCaptureFixture) -> None:
    now = [0.0]
    throttle = Throttle(logging.getLogger("test.throttle"), 5.0, lambda: now[0])
    with caplog.at_level(logging.INFO, logger="test.throttle"):
        for k in range(200):  # 20 a second for 10 s
            now[0] = k * 0.05
            throttle.warning("back", "vehicle %d: telemetry is back", 1)
    assert caplog.messages == [
        "vehicle 1: telemetry is back",
        "vehicle 1: telemetry is back (99 more like this in the last 5 s)",
    ]


def test_replan_failures_are_logged_once_per_period(caplog: pytest.LogCaptureFixture) -> None:
    scenario = line_scenario()
    planner = ScriptedPlanner(scenario.planner, failures=tuple(range(3, 40)))

    async def main(clock: VirtualClock) -> None:
        gcs, _ = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 10.0)
            await gcs.finish()

    with caplog.at_level(logging.ERROR, logger="gcs.station.replan"):
        run_virtual(main)
    failed = [m for m in caplog.messages if "failed" in m]
    assert 2 <= len(failed) <= 3  # ~18 failures in 10 s, one line per 5 s


def test_fake_vehicle_reports_on_ground() -> None:
    """The fakes' landed state (used above) is what the station reads for 'airborne'."""
    scenario = line_scenario(1)
    fake = FakeVehicle(0, VehicleConfig("fake://0", 1), lambda: 0.0, scenario.drones[0].start,
                       on_ground=True)  # fmt: skip
    fake._report()
    assert not fake.telemetry.airborne
