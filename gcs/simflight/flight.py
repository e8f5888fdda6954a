"""A scenario flown in the simulator by the ground station: the one module that composes the
simulator (`sim`), the station (`gcs.station.ground_station`, which builds the planner) and the
results.

On 127.0.0.1 (free ports picked at random): the simulated fleet in a process of its own
(`sim.fleet_process.FleetProcess`, vehicle i hovering at drone i's start: like real vehicles,
it does not share the station's CPU time), with a .tlog recorder on the fleet's second (GCS)
output beside it; in this process, the ground station that connects to every vehicle through
MAVSDK and flies the scenario in real time for `scenario.duration` seconds. Everything is
built through its public constructor and observed through its public state (the station's
log, the fleet's truth).
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import time
from collections.abc import Coroutine, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs.config.station import StationConfig
from gcs.config.vehicles import VehicleConfig
from gcs.console.settings import ConsoleSettings
from gcs.estimation.frames import fleet_to_ned
from gcs.exceptions import GcsError
from gcs.ports import HOST, free_udp_ports
from gcs.results.live_view import LiveView
from gcs.results.tlog import TlogRecorder
from gcs.simflight.events import Event, EventLog, run_events
from gcs.simflight.results import SimFlight, cpu_usage, write_sim_results
from gcs.station.ground_station import GroundStation
from planner.exceptions import PlannerError
from planner.scenarios.scenario import Scenario
from sim.exceptions import SimError
from sim.fleet import Spawn
from sim.fleet_process import FleetProcess
from sim.params import VehicleParams

logger = logging.getLogger(__name__)

FLIGHT_ERRORS = (GcsError, PlannerError, SimError)
"""What a failed flight raises: the station, the planner or the simulator failed."""

SETTLE_AFTER = 0.5
"""[s] Truth recorded after the flight (the vehicles hold) before the simulator stops."""
SIM_ALTITUDE = 2.0
"""[m] Height of the fleet frame's origin above the simulated ground. The seed's scenarios fly
at z = 0, which is the simulator's ground (NED z = 0); each simulated vehicle's local NED origin
is put on the ground `altitude` below the fleet origin (offset (0, 0, -altitude)), so drone i
spawns at NED (x, y, -(z + altitude)) and reports its position relative to that ground."""


async def fly_scenario(
    scenario: Scenario,
    out_dir: str | Path,
    *,
    live: bool = False,
    events: Sequence[Event] | None = None,
    station_config: StationConfig | None = None,
    vehicle_params: VehicleParams | None = None,
    altitude: float = SIM_ALTITUDE,
    hover_thrust: float | None = None,
    base_port: int | None = None,
    console: ConsoleSettings | None = None,
) -> dict[str, Any]:
    """Fly `scenario` in the simulator with the ground station; write the results; return the
    summary (also written to out_dir/summary.json).

    Args:
        scenario: The scenario (its starts are where the simulated vehicles spawn, hovering).
        out_dir: Output directory (created).
        live: Show the live terminal view (rich) while flying.
        events: Scripted kills, HOLD switches and goal changes at given station times.
        station_config: Ground-station settings (default `StationConfig()`, zenoh off).
        vehicle_params: Parameters of every simulated vehicle (default: the sim's).
        altitude: Height [m] of the fleet origin above the simulated ground (`SIM_ALTITUDE`).
        hover_thrust: The hover thrust the station is told (default: the simulator's true one),
            e.g. a wrong one to exercise `station_config.estimate_hover_thrust`.
        base_port: Vehicle i sends to HOST:base_port + i (and a GCS copy to base_port + M);
            default: free ports.
        console: Serve the operator console there while flying (its URL printed at start).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    m = scenario.size
    params = vehicle_params or VehicleParams()
    config = replace(station_config or StationConfig(), zenoh=False)
    told = params.hover_thrust if hover_thrust is None else hover_thrust
    fleet, vehicles, offset = simulated_fleet(scenario, out, params, altitude, told, base_port)
    event_log = EventLog()
    # Whatever fails, everything started so far is stopped (the station first: no setpoints
    # into a stopped simulator), and the planner's worker process with it.
    async with contextlib.AsyncExitStack() as started:
        started.push_async_callback(fleet.stop)
        station = GroundStation(scenario, vehicles, config, fleet="sim", log_dir=out / "agents")
        started.push_async_callback(station.stop)
        if console is not None:
            from gcs.console.server import ConsoleServer, announce  # aiohttp only when asked

            server = ConsoleServer(console, station=station)
            announce(await server.start())
            started.push_async_callback(server.stop)
        logger.info("sim: %d vehicles from %s on, planner and GCS starting", m, vehicles[0].url)
        # the station connects while the simulator starts: it waits for their heartbeats
        await _together(fleet.start(), station.start())
        sim_offset = fleet.sim_time - station.time()  # sim time = station time + sim_offset
        cpu0, wall0 = time.process_time(), time.perf_counter()
        streamer0 = station.streams.cpu_seconds()
        beside: list[Coroutine[Any, Any, None]] = [
            run_events(station, fleet, events or (), event_log)
        ]
        if live:
            beside.append(LiveView(station, scenario).run())
        await _fly_beside(station, scenario.duration, beside)
        cpu_seconds, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        streamer_cpu = station.streams.cpu_seconds() - streamer0
        await station.finish()
        await asyncio.sleep(SETTLE_AFTER)
    # the fleet has stopped (it was started before the station, so it stops after it)
    cpu = cpu_usage(cpu_seconds, wall, fleet.skipped_time, fleet.cpu_fraction, streamer_cpu)
    flight = SimFlight(
        scenario=scenario,
        offset=offset,
        truth_rows=fleet.truth_rows,
        sim_offset=sim_offset,
        goals=station.mission.goals(),
        log=station.log,
        hover_thrust=[round(h, 4) for h in station.hover_thrusts()],
        events=event_log,
        cpu=cpu,
        tlog_packets=[fleet.summaries[0].get(i + 1, 0) for i in range(m)],
    )
    return write_sim_results(flight, out)


def simulated_fleet(
    scenario: Scenario, out: Path, params: VehicleParams, altitude: float, told: float,
    base_port: int | None = None,
) -> tuple[FleetProcess, list[VehicleConfig], np.ndarray]:
    """The simulated fleet (not started: vehicle i hovering at drone i's start, its truth in
    out/truth.csv and a .tlog each), the vehicles' links as the station sees them (hover
    thrust `told`) and their local NED origin in the fleet frame [m] (`altitude` below)."""
    m = scenario.size
    base = free_udp_ports(m + 1) if base_port is None else base_port
    gcs_port = base + m
    offset = np.array([0.0, 0.0, -altitude])
    spawns = []
    for start in scenario.starts():
        n, e, d = (float(c) for c in fleet_to_ned(start, offset))
        spawns.append(Spawn((n, e, d)))
    vehicles = [VehicleConfig(f"udpin://{HOST}:{base + i}", i + 1, offset, told) for i in range(m)]
    recorder = functools.partial(
        TlogRecorder, {i + 1: out / f"vehicle{i}.tlog" for i in range(m)}, gcs_port, HOST
    )
    fleet = FleetProcess(
        spawns, params=params, host=HOST, base_port=base, gcs_port=gcs_port,
        truth_log=out / "truth.csv", companions=[recorder],
    )  # fmt: skip
    return fleet, vehicles, offset


async def _fly_beside(
    station: GroundStation, duration: float, beside: Sequence[Coroutine[Any, Any, None]]
) -> None:
    """`station.fly(duration)` with the `beside` coroutines running as tasks, cancelled (and
    awaited) when the flight ends, however it ends."""
    tasks = [asyncio.create_task(c) for c in beside]
    try:
        await station.fly(duration)
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)


async def _together(*starts: Coroutine[Any, Any, None]) -> None:
    """Await `starts` concurrently; the first to fail cancels the others and is raised."""
    tasks = [asyncio.ensure_future(c) for c in starts]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_EXCEPTION)
    finally:
        for task in tasks:
            task.cancel()
        outcomes = await asyncio.gather(*tasks, return_exceptions=True)
    for outcome in outcomes:
        if isinstance(outcome, BaseException) and not isinstance(outcome, asyncio.CancelledError):
            raise outcome
