"""A scenario flown in the simulator with onboard execution (`swarm-gcs sim --execution onboard`).

On 127.0.0.1: the simulated fleet in a process of its own (`sim.fleet_process.FleetProcess`,
recording the truth and a .tlog per vehicle as for central execution), a zenoh router process
(`swarm-gcs router`, the fleet's network: the companions reach each other through it whatever
happens to the station), one companion process per drone (`gcs.onboard.runner`, each with its
own link to its own simulated vehicle) and, in this process, the supervising station
(`gcs.onboard.supervisor.Supervisor`). The station orders the start once every companion hovers
and waits, and after `scenario.duration` orders hold; the companions then stop.

Scripted events besides the simulator's (`gcs.simflight.events`): `KillCompanion` (a companion
process SIGKILLed, as a crashed companion computer) and `StationOutage` (the station withdrawn
from zenoh for a while, as a dead station or link: its token goes, no orders come).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import multiprocessing
import os
import pickle
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs.config.station import StationConfig
from gcs.exceptions import GcsError
from gcs.onboard.companion import CompanionSpec
from gcs.onboard.messages import MissionOrder
from gcs.onboard.runner import companion_process
from gcs.onboard.supervisor import READY_PHASES, START_LEAD, Supervisor, reattach
from gcs.ports import HOST, free_tcp_port
from gcs.results import summary as results_module
from gcs.simflight.events import Event, EventLog, run_events
from gcs.simflight.flight import SETTLE_AFTER, SIM_ALTITUDE, simulated_fleet
from gcs.simflight.results import SimFlight, cpu_usage, write_sim_results
from gcs.station.log import StationLog
from planner.protocol.zenoh_transport import open_session
from planner.scenarios.scenario import Scenario
from sim.params import VehicleParams

logger = logging.getLogger(__name__)

READY_TIMEOUT = 90.0
"""[s] For every companion to hover and wait for the order."""
STOP_TIMEOUT = 10.0
"""[s] For a companion to exit after the hold order (then SIGTERM, then SIGKILL)."""


@dataclass(frozen=True)
class KillCompanion:
    """At station time t [s], drone `drone`'s companion process is killed (SIGKILL)."""

    t: float
    drone: int


@dataclass(frozen=True)
class StationOutage:
    """From station time t [s], for `duration` [s], the station is gone from zenoh."""

    t: float
    duration: float


@dataclass(frozen=True)
class RestartCompanion:
    """At station time t [s], drone `drone`'s companion process is killed (SIGKILL) and
    `after` [s] later started afresh (a companion computer rebooted, a crashed process
    restarted by its service manager): the new one takes over its vehicle where it holds."""

    t: float
    drone: int
    after: float = 1.0


OnboardEvent = KillCompanion | StationOutage | RestartCompanion


@dataclass
class Played:
    """When the onboard events were played, station time [s]."""

    killed: dict[int, float] = field(default_factory=dict)
    outages: list[list[float]] = field(default_factory=list)
    restarted: dict[int, float] = field(default_factory=dict)


async def fly_onboard(
    scenario: Scenario,
    out_dir: str | Path,
    *,
    events: Sequence[Event] = (),
    onboard_events: Sequence[OnboardEvent] = (),
    station_config: StationConfig | None = None,
    vehicle_params: VehicleParams | None = None,
    altitude: float = SIM_ALTITUDE,
) -> dict[str, Any]:
    """Fly `scenario` in the simulator, each drone flown by its own companion process; write
    the results (as `gcs.simflight.flight.fly_scenario`); return the summary."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    m = scenario.size
    params = vehicle_params or VehicleParams()
    # every companion shares this machine's cores: each streams in its own loop (its planning
    # in a thread), not in one more process (with five companions on two cores their streamer
    # processes cost 16-17 fallback drone-rounds against 5-6 and a goal in 10 s)
    config = replace(station_config or StationConfig(), zenoh=False, execution="onboard",
                     streamer="inprocess")
    fleet, vehicles, _ = simulated_fleet(scenario, out, params, altitude, params.hover_thrust)
    offset = vehicles[0].offset
    endpoint = f"tcp/{HOST}:{free_tcp_port()}"
    connect = (("connect/endpoints", [endpoint]),)
    fleet_name = "sim"
    event_log = EventLog()
    played = Played()
    companions: dict[int, Any] = {}
    results = {i: out / f"companion{i}.pickle" for i in range(m)}
    async with contextlib.AsyncExitStack() as started:
        await fleet.start()
        started.push_async_callback(fleet.stop)
        router = _start_router(endpoint, out / "router.log")
        started.callback(_stop_process, router)
        await _wait_for_port(endpoint)
        ctx = multiprocessing.get_context("spawn")

        def start_companion(i: int) -> None:
            spec = CompanionSpec(scenario, i, vehicles[i], config, fleet_name, None, connect)
            proc = ctx.Process(target=companion_process, name=f"companion-{i}",
                               args=(spec, str(out / f"companion{i}.log"), str(results[i])))
            proc.start()
            companions[i] = proc

        for i in range(m):
            start_companion(i)
        started.push_async_callback(_stop_companions, companions)
        session = open_session(None, dict(connect))
        started.callback(session.close)
        supervisor = Supervisor(session, fleet_name, m)
        started.push_async_callback(supervisor.close)
        logger.info("sim: %d vehicles from %s on, %d companions on zenoh %s", m,
                    vehicles[0].url, m, endpoint)
        await supervisor.wait_for(READY_PHASES, timeout=READY_TIMEOUT)
        first = supervisor.start(START_LEAD)
        await asyncio.sleep(max(-supervisor.time(), 0.0))
        sim_offset = fleet.sim_time - supervisor.time()
        wall0 = time.perf_counter()
        cpu0 = _children_cpu()
        holder = [supervisor]  # the station in office (an outage replaces it)
        tasks = [asyncio.create_task(run_events(supervisor, fleet, events, event_log)),
                 asyncio.create_task(_play(supervisor, companions, onboard_events, session,
                                           fleet_name, m, holder, played, start_companion))]
        try:
            await asyncio.sleep(max(scenario.duration - supervisor.time(), 0.0))
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
        wall = time.perf_counter() - wall0
        supervisor = holder[0]
        goals_reported = supervisor.reports()
        if supervisor.order is None:  # a station back from an outage, not attached yet
            supervisor.attach(MissionOrder(first.epoch, "hold", 0))
        else:
            supervisor.command("hold")
        await asyncio.sleep(SETTLE_AFTER)
        await _stop_companions(companions)
        cpu_seconds = _children_cpu() - cpu0
    logs = [_load(results[i]) for i in range(m)]
    goals = np.array([r.reference if (r := goals_reported.get(i)) is not None else d.goal
                      for i, d in enumerate(scenario.drones)], float)
    cpu = cpu_usage(cpu_seconds, wall, fleet.skipped_time, fleet.cpu_fraction)
    flight = SimFlight(
        scenario=scenario, offset=offset, truth_rows=fleet.truth_rows, sim_offset=sim_offset,
        goals=goals, log=merge_logs(logs, scenario), hover_thrust=[params.hover_thrust] * m,
        events=event_log, cpu=cpu,
        tlog_packets=[fleet.summaries[0].get(i + 1, 0) for i in range(m)],
    )
    summary = write_sim_results(flight, out)
    summary["onboard"] = {
        "killed_companions": {str(i): t for i, t in played.killed.items()},
        "station_outages": played.outages,
        "restarted_companions": {str(i): t for i, t in played.restarted.items()},
        "companion_exit_codes": [companions[i].exitcode for i in range(m)],
    }
    results_module.write_summary_json(out / "summary.json", summary)
    codes = summary["onboard"]["companion_exit_codes"]
    failed = [i for i, code in enumerate(codes) if code != 0 and i not in played.killed]
    # (a restarted companion's exit code is its second process's)
    if failed:
        raise GcsError(f"companions {failed} failed (exit codes {[codes[i] for i in failed]}): "
                       f"see companion<i>.log in {out}; the summary from the truth is written")
    return summary


async def _play(supervisor: Supervisor, companions: dict[int, Any],
                events: Sequence[OnboardEvent], session: Any, fleet: str, size: int,
                holder: list[Supervisor], played: Played,
                start_companion: Callable[[int], None]) -> None:
    """Each event at its time, concurrently (a companion restarted during an outage)."""
    clock = supervisor.time  # the flight's clock: any station's in office reads the same

    async def kill(event: KillCompanion | RestartCompanion) -> None:
        logger.warning("sim: killing companion %d at t=%.2f s", event.drone, clock())
        proc = companions[event.drone]
        if proc.is_alive():
            os.killpg(proc.pid, signal.SIGKILL)  # with its MAVSDK server, as a crash
        await asyncio.to_thread(proc.join, 1.0)
        if isinstance(event, KillCompanion):
            played.killed[event.drone] = clock()
            return
        await asyncio.sleep(event.after)
        logger.warning("sim: companion %d started again at t=%.2f s", event.drone, clock())
        start_companion(event.drone)
        played.restarted[event.drone] = clock()

    async def outage(event: StationOutage) -> None:
        gone = holder[0]
        logger.warning("sim: station gone at t=%.2f s for %.1f s", clock(), event.duration)
        played.outages.append([clock(), event.duration])
        epoch = gone.order.epoch if gone.order is not None else time.time()
        await gone.close()
        await asyncio.sleep(event.duration)
        # a station started afresh: it re-attaches to the flying fleet from its reports
        back = Supervisor(session, fleet, size)
        holder[0] = back
        if await reattach(back) is None:  # nobody flies (all hold): it still orders hold
            back.attach(MissionOrder(epoch, "hold", 0))
        logger.warning("sim: station back at t=%.2f s", clock())

    async def play(event: OnboardEvent) -> None:
        delay = event.t - clock()
        if delay > 0:
            await asyncio.sleep(delay)
        await (outage(event) if isinstance(event, StationOutage) else kill(event))

    tasks = [asyncio.create_task(play(e), name=f"event{k}") for k, e in enumerate(events)]
    try:
        await asyncio.gather(*tasks)
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)


def merge_logs(logs: Sequence[StationLog | None], scenario: Scenario) -> StationLog:
    """One station log of the fleet from its companions' one-vehicle logs (None: a companion
    that left none, killed)."""
    merged = StationLog.for_fleet(scenario.size, scenario.goal_tolerance)
    for i, log in enumerate(logs):
        if log is None:
            continue
        merged.replans = max(merged.replans, log.replans)
        merged.plan_times += log.plan_times
        merged.iterations += log.iterations
        merged.late_plan_times += log.late_plan_times
        for key in ("fallbacks", "uncertified", "messages_lost", "deadline_misses", "stalls",
                    "beyond_tracking_margin", "planner_restarts"):
            setattr(merged, key, getattr(merged, key) + getattr(log, key))
        merged.lost += [replace(e, vehicle=i) for e in log.lost]
        merged.failsafes += [(i, *f[1:]) for f in log.failsafes]
        merged.resumed += [(i, t) for _, t in log.resumed]
        merged.outside_area += [(i, why) for _, why in log.outside_area]
        merged.setpoint_times[i] = log.setpoint_times[0]
        merged.commanded[i] = log.commanded[0]
        merged.tracking_errors[i] = log.tracking_errors[0]
        merged.tracking_offsets[i] = log.tracking_offsets[0]
        merged.settling[i] = log.settling[0]
        merged.setpoint_latencies += log.setpoint_latencies
        for key, value in log.longest_stall.items():
            merged.longest_stall[key] = max(merged.longest_stall.get(key, 0.0), value)
        if not math.isnan(log.estimation_margin):
            merged.estimation_margin = max(0.0 if math.isnan(merged.estimation_margin)
                                           else merged.estimation_margin, log.estimation_margin)
    return merged


def _load(path: Path) -> StationLog | None:
    try:
        return pickle.loads(path.read_bytes())
    except (OSError, pickle.UnpicklingError, EOFError) as e:
        logger.warning("no log from %s: %s", path, e)
        return None


def _start_router(endpoint: str, log_file: Path) -> subprocess.Popen[bytes]:
    with open(log_file, "ab") as err:
        return subprocess.Popen(
            [sys.executable, "-m", "gcs.cli", "router", "--listen", endpoint],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
        )


def _stop_process(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(STOP_TIMEOUT)


async def _wait_for_port(endpoint: str, timeout: float = 10.0) -> None:
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    end = time.monotonic() + timeout
    while True:
        try:
            _, writer = await asyncio.open_connection(host, int(port))
            writer.close()
            return
        except OSError as e:
            if time.monotonic() > end:
                raise GcsError(f"the zenoh router on {endpoint} did not come up in {timeout} s: "
                               f"{e}; see router.log in the run's directory") from e
            await asyncio.sleep(0.05)


async def _stop_companions(companions: dict[int, Any]) -> None:
    """Each companion that has not exited: SIGTERM, then SIGKILL after STOP_TIMEOUT."""
    for proc in companions.values():
        if proc.is_alive():
            proc.terminate()
    end = time.monotonic() + STOP_TIMEOUT
    while any(p.is_alive() for p in companions.values()) and time.monotonic() < end:
        await asyncio.sleep(0.1)
    for proc in companions.values():
        if proc.is_alive():
            logger.warning("companion process %d did not stop: killing it", proc.pid)
            proc.kill()
        proc.join(1.0)


def _children_cpu() -> float:
    """CPU seconds of this process and its waited-for children."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system
