"""`swarm-gcs sim SCENARIO [--out DIR] [--set KEY=VALUE ...]`: the fleet flown in the simulator.

Starts, in this process and on 127.0.0.1 (free ports picked at random): the simulated fleet
(`sim.fleet.SimFleet`, vehicle i hovering at drone i's start, NED = (x, y, -z)), a .tlog
recorder on the fleet's second (GCS) output, and the ground station (`gcs.station`) that
connects to every vehicle through MAVSDK and flies the scenario with the planner, in real time
for `scenario.duration` seconds. Then it writes to DIR (default runs/<name>-<timestamp>/):

- summary.json: the planner summary's keys computed from the simulator's truth, plus
  tracking_error [m] {"p50", "max"} (|planned - flown| at each setpoint), setpoint_rate_hz
  (the lowest over the vehicles still flown, counted at the vehicle: SET_ATTITUDE_TARGET
  messages it decoded during the flight), deadline_misses, lost_vehicles, cpu;
- truth.csv (the simulator's truth log, NED), trajectories.csv (fleet frame);
- trajectories.png, separation.png (from the flown truth), acceleration.png (commanded
  against actual acceleration per axis, the seed's fig. 3);
- vehicle<i>.tlog per vehicle (pymavlink / MAVExplorer).

Exit codes: 0 flown, 1 the flight failed, 2 the scenario (or an override) is invalid.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import math
import random
import socket
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from gcs.exceptions import GcsError
from gcs.fleet_config import StationConfig, VehicleConfig
from gcs.frames import fleet_to_ned, ned_to_fleet
from planner.exceptions import PlannerError, ScenarioError
from planner.scenario import Scenario

Array = npt.NDArray[np.float64]

logger = logging.getLogger(__name__)

EXIT_OK = 0
EXIT_FLIGHT_ERROR = 1
EXIT_SCENARIO_ERROR = 2
HOST = "127.0.0.1"
SETTLE_AFTER = 0.5
"""[s] Truth recorded after the flight (the vehicles hold) before the simulator stops."""
SIM_ALTITUDE = 2.0
"""[m] Height of the fleet frame's origin above the simulated ground. The seed's scenarios fly
at z = 0, which is the simulator's ground (NED z = 0); each simulated vehicle's local NED origin
is put on the ground `altitude` below the fleet origin (offset (0, 0, -altitude)), so drone i
spawns at NED (x, y, -(z + altitude)) and reports its position relative to that ground."""
ACCELERATION_PLOT_DRONES = 6
"""At most this many drones in acceleration.png (one row each)."""


# --- scripted events ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Kill:
    """At station time t [s], simulated vehicle `drone` goes silent and freezes."""

    t: float
    drone: int


@dataclass(frozen=True)
class SetGoal:
    """At station time t [s], drone `drone` is sent to `goal` [m] (fleet frame)."""

    t: float
    drone: int
    goal: tuple[float, float, float]


@dataclass(frozen=True)
class SwitchToHold:
    """At station time t [s], someone else (a pilot, another GCS) switches vehicle `drone` to
    HOLD with a MAVLink DO_SET_MODE: for the station, the vehicle left offboard by itself."""

    t: float
    drone: int


Event = Kill | SetGoal | SwitchToHold

PX4_MAIN_AUTO = 4
PX4_SUB_AUTO_LOITER = 3
OTHER_GCS_SYSTEM_ID = 250


def _send_hold(address: tuple[str, int], system_id: int) -> None:
    """A DO_SET_MODE (PX4 AUTO.LOITER = HOLD) from another GCS to the vehicle at `address`."""
    import os

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import common as mavlink2

    mav = mavlink2.MAVLink(None, srcSystem=OTHER_GCS_SYSTEM_ID, srcComponent=190)
    msg = mavlink2.MAVLink_command_long_message(
        system_id,
        1,
        mavlink2.MAV_CMD_DO_SET_MODE,
        0,
        float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
        PX4_MAIN_AUTO,
        PX4_SUB_AUTO_LOITER,
        0,
        0,
        0,
        0,
    )
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(bytes(msg.pack(mav)), address)


@dataclass
class _EventLog:
    killed: dict[int, float] = field(default_factory=dict)
    switched: dict[int, float] = field(default_factory=dict)
    goals: list[tuple[float, int, tuple[float, float, float]]] = field(default_factory=list)


# --- ports -------------------------------------------------------------------------------------


def free_udp_ports(count: int, host: str = HOST, attempts: int = 50) -> int:
    """A base port such that base .. base + count - 1 are free UDP ports on `host`."""
    rng = random.Random()
    for _ in range(attempts):
        base = rng.randrange(20000, 60000 - count)
        sockets = []
        try:
            for port in range(base, base + count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sockets.append(s)
                s.bind((host, port))
        except OSError:
            continue
        finally:
            for s in sockets:
                s.close()
        return base
    raise GcsError(f"no {count} consecutive free UDP ports on {host} after {attempts} tries")


# --- the flight --------------------------------------------------------------------------------


async def fly_scenario(
    scenario: Scenario,
    out_dir: str | Path,
    *,
    live: bool = False,
    events: Sequence[Event] | None = None,
    station_config: StationConfig | None = None,
    vehicle_params: Any = None,
    altitude: float = SIM_ALTITUDE,
    hover_thrust: float | None = None,
) -> dict[str, Any]:
    """Fly `scenario` in the simulator with the ground station; write the results; return the
    summary (also written to out_dir/summary.json).

    Args:
        scenario: The scenario (its starts are where the simulated vehicles spawn, hovering).
        out_dir: Output directory (created).
        live: Show the live terminal view (rich) while flying.
        events: Scripted kills and goal changes at given station times.
        station_config: Ground-station settings (default `StationConfig()`, zenoh off).
        vehicle_params: `sim.params.VehicleParams` for every vehicle (default: the sim's).
        altitude: Height [m] of the fleet origin above the simulated ground (`SIM_ALTITUDE`).
        hover_thrust: The hover thrust the station is told (default: the simulator's true one),
            e.g. a wrong one to exercise `station_config.estimate_hover_thrust`.
    """
    from gcs.station import GroundStation
    from gcs.tlog import TlogRecorder
    from sim.fleet import SimFleet, Spawn
    from sim.params import VehicleParams

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    m = scenario.size
    params = vehicle_params or VehicleParams()
    config = replace(station_config or StationConfig(), zenoh=False)
    base = free_udp_ports(m + 1)
    gcs_port = base + m
    offset = np.array([0.0, 0.0, -altitude])
    spawns = []
    for start in scenario.starts():
        n, e, d = (float(c) for c in fleet_to_ned(start, offset))
        spawns.append(Spawn((n, e, d)))
    vehicles = [
        VehicleConfig(
            f"udpin://{HOST}:{base + i}",
            i + 1,
            offset,
            params.hover_thrust if hover_thrust is None else hover_thrust,
        )
        for i in range(m)
    ]
    fleet = SimFleet(
        spawns,
        params=params,
        host=HOST,
        base_port=base,
        gcs_port=gcs_port,
        truth_log=out / "truth.csv",
        truth_memory=None,  # the summary is computed from every row of the flight
    )
    recorder = TlogRecorder({i + 1: out / f"vehicle{i}.tlog" for i in range(m)}, gcs_port, HOST)
    received = _count_setpoints(fleet)
    event_log = _EventLog()
    # Whatever fails, everything started so far is stopped (the station first: no setpoints
    # into a stopped simulator), and the planner's worker process with it.
    async with contextlib.AsyncExitStack() as started:
        await recorder.start()
        started.push_async_callback(recorder.stop)
        await fleet.start()
        started.push_async_callback(fleet.stop)
        station = GroundStation(scenario, vehicles, config)
        started.push_async_callback(station.stop)
        logger.info("sim: %d vehicles on %s:%d.., planner and GCS starting", m, HOST, base)
        await station.start()
        sim_offset = fleet.sim_time - station.time()  # sim time = station time + sim_offset
        cpu0, wall0 = time.process_time(), time.perf_counter()
        tasks = [asyncio.create_task(_run_events(station, fleet, events or (), event_log))]
        if live:
            tasks.append(asyncio.create_task(_live_view(station, scenario)))
        try:
            await station.fly(scenario.duration)
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
        cpu = (time.process_time() - cpu0) / max(time.perf_counter() - wall0, 1e-9)
        await station.finish()
        await asyncio.sleep(SETTLE_AFTER)
    summary = _results(
        scenario, station, fleet, received, sim_offset, event_log, out, cpu, recorder, offset
    )
    return summary


def _count_setpoints(fleet: Any) -> list[list[float]]:
    """Per vehicle, the sim times of the SET_ATTITUDE_TARGET messages it decoded."""
    times: list[list[float]] = []
    for vehicle in fleet.vehicles:
        stamps: list[float] = []
        times.append(stamps)
        original = vehicle.link.on_message

        def counting(
            msg: Any,
            addr: Any,
            _orig: Any = original,
            _stamps: list[float] = stamps,
            _v: Any = vehicle,
        ) -> None:
            if msg.get_type() == "SET_ATTITUDE_TARGET":
                _stamps.append(_v.time)
            _orig(msg, addr)

        vehicle.link.on_message = counting
    return times


async def _run_events(station: Any, fleet: Any, events: Sequence[Event], log: _EventLog) -> None:
    for event in sorted(events, key=lambda e: e.t):
        delay = event.t - station.time()
        if delay > 0:
            await asyncio.sleep(delay)
        if isinstance(event, Kill):
            logger.warning("sim: killing vehicle %d at t=%.2f s", event.drone, station.time())
            fleet.kill(event.drone)
            log.killed[event.drone] = station.time()
        elif isinstance(event, SwitchToHold):
            logger.warning(
                "sim: switching vehicle %d to HOLD at t=%.2f s", event.drone, station.time()
            )
            _send_hold(fleet.address(event.drone), event.drone + 1)
            log.switched[event.drone] = station.time()
        else:
            station.set_goal(event.drone, event.goal)
            log.goals.append((station.time(), event.drone, event.goal))


async def _live_view(station: Any, scenario: Scenario) -> None:
    from rich.console import Group
    from rich.live import Live
    from rich.markup import escape
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
    from rich.table import Table

    from gcs.results import min_pairwise_distance

    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed:.1f}/{task.total:.1f} s"),
        TimeRemainingColumn(),
    )
    bar = progress.add_task(scenario.name, total=scenario.duration)
    min_sep = math.inf

    def render() -> Group:
        nonlocal min_sep
        positions, _ = station.states()
        goals = station.mission.goals()
        alive = np.all(np.isfinite(positions), axis=1) & station.active()
        if alive.sum() >= 2:
            min_sep = min(min_sep, float(min_pairwise_distance(positions[alive][None])[0]))
        t = max(station.time(), 0.0)
        table = Table(
            title=f"{scenario.name}: t = {t:5.1f} s   min separation so far "
            f"{min_sep:.3f} m (delta {scenario.planner.min_separation:g})   replan "
            f"{station.last_plan_time * 1e3:.1f} ms   misses "
            f"{station.log.deadline_misses}"
        )
        for column in ("drone", "x [m]", "y [m]", "z [m]", "to goal [m]", "mode", "link"):
            table.add_column(escape(column), justify="right")
        for i, link in enumerate(station.links):
            p = positions[i]
            d = float(np.linalg.norm(p - goals[i])) if np.all(np.isfinite(p)) else math.nan
            table.add_row(
                str(i),
                f"{p[0]:6.2f}",
                f"{p[1]:6.2f}",
                f"{p[2]:6.2f}",
                f"{d:6.3f}",
                link.telemetry.flight_mode,
                link.state.value,
            )
        progress.update(bar, completed=min(t, scenario.duration))
        return Group(table, progress)

    with Live(render(), refresh_per_second=4, transient=False) as view:
        while True:
            await asyncio.sleep(0.25)
            view.update(render())


# --- results -----------------------------------------------------------------------------------


def truth_arrays(
    rows: Sequence[Sequence[Any]], size: int, offset: npt.ArrayLike = (0.0, 0.0, 0.0)
) -> tuple[Array, Array, Array]:
    """Sim times (K,) [s], positions and velocities (K, M, 3) in the fleet frame from truth rows
    (t, sysid, x, y, z, vx, vy, vz, ... in NED, every vehicle's origin at `offset` [m] in the
    fleet frame); only times with a row for every vehicle."""
    by_time: dict[float, dict[int, Sequence[Any]]] = {}
    for row in rows:
        by_time.setdefault(float(row[0]), {})[int(row[1])] = row
    times = sorted(t for t, group in by_time.items() if len(group) == size)
    pos = np.empty((len(times), size, 3))
    vel = np.empty((len(times), size, 3))
    flip = np.array([1.0, 1.0, -1.0])
    for k, t in enumerate(times):
        group = by_time[t]
        for i in range(size):
            r = group[i + 1]
            pos[k, i] = ned_to_fleet(np.array(r[2:5], float), offset)
            vel[k, i] = np.array(r[5:8], float) * flip
    return np.array(times), pos, vel


def _resample_hold(t_src: Sequence[float], values: Sequence[Sequence[float]], t: Array) -> Array:
    """Zero-order hold of (t_src, values (K, 3)) at times t; zeros before the first sample."""
    out = np.zeros((len(t), 3))
    if not len(t_src):
        return out
    ts = np.asarray(t_src, float)
    vs = np.asarray(values, float)
    idx = np.searchsorted(ts, t, side="right") - 1
    ok = idx >= 0
    out[ok] = vs[idx[ok]]
    return out


def _stats(values: Sequence[float]) -> dict[str, float | None]:
    if not len(values):
        return {"p50": None, "max": None}
    arr = np.asarray(values, float)
    return {"p50": float(np.percentile(arr, 50)), "max": float(arr.max())}


def _results(
    scenario: Scenario,
    station: Any,
    fleet: Any,
    received: list[list[float]],
    sim_offset: float,
    events: _EventLog,
    out: Path,
    cpu: float,
    recorder: Any,
    offset: Array,
) -> dict[str, Any]:
    from gcs import results

    m = scenario.size
    t_sim, positions, velocities = truth_arrays(list(fleet.truth_rows), m, offset)
    t = t_sim - sim_offset  # station time
    # up to the first truth sample at or after the end (the state "at duration")
    after = np.flatnonzero(t >= scenario.duration - 1e-6)
    t_end = t[after[0]] if len(after) else scenario.duration
    window = (t >= -1e-6) & (t <= t_end + 1e-9)
    t_w, p_w, v_w = t[window], positions[window], velocities[window]
    if len(t_w) < 2:
        raise GcsError("the simulator recorded no truth during the flight")
    accel = np.gradient(v_w, t_w, axis=0)
    # the goals flown are the mission's final ones (a goal may have changed in flight)
    goals = station.mission.goals()
    flown = replace(
        scenario,
        drones=tuple(replace(d, goal=goals[i]) for i, d in enumerate(scenario.drones)),
    )
    lost_ids = {e.vehicle for e in station.log.lost} | {f[0] for f in station.log.failsafes}
    rates = []
    for i in range(m):
        if i in lost_ids or i in events.killed or i in events.switched:
            continue
        stamps = np.asarray(received[i]) - sim_offset
        inside = np.count_nonzero((stamps >= 0) & (stamps <= scenario.duration))
        rates.append(inside / scenario.duration)
    tracking = [e for i in range(m) if i not in lost_ids for e in station.log.tracking_errors[i]]
    lost = []
    for e in station.log.lost:
        killed = events.killed.get(e.vehicle)
        lost.append(
            {
                "vehicle": e.vehicle,
                "t": e.t,
                "last_telemetry_t": e.last_telemetry,
                "position": list(e.position),
                "killed_t": killed,
                "detection_s": None if killed is None else e.t - killed,
            }
        )
    extra = {
        "tracking_error": _stats(tracking),
        "setpoint_rate_hz": min(rates) if rates else None,
        "deadline_misses": station.log.deadline_misses,
        "lost_vehicles": lost,
        "failsafes": [list(f) for f in station.log.failsafes],
        "min_planned_separation": station.log.min_planned_separation,
        "late_plan_time_s": _stats(station.log.late_plan_times),
        "goal_changes": [[g[0], g[1], list(g[2])] for g in events.goals],
        "cpu": {
            "process_fraction_of_one_core": cpu,
            "cores": _cpu_count(),
            "sim_skipped_s": float(getattr(fleet, "skipped_time", 0.0)),
        },
        "tlog_packets": [recorder.packets(i + 1) for i in range(m)],
        "hover_thrust": [round(h.value, 4) for h in station.hover],
    }
    summary = results.build_summary(
        flown,
        t_w,
        p_w,
        station.log.plan_times,
        station.log.iterations,
        station.log.fallbacks,
        station.log.replans,
        extra,
    )
    results.write_summary_json(out / "summary.json", summary)
    results.write_trajectories_csv(out / "trajectories.csv", t_w, p_w, v_w, accel)
    delta = scenario.planner.min_separation
    results.plot_trajectories(out / "trajectories.png", flown, p_w, delta)
    results.plot_separation(out / "separation.png", t_w, p_w, delta)
    commanded = np.stack(
        [
            _resample_hold(station.log.setpoint_times[i], station.log.commanded[i], t_w)
            for i in range(m)
        ],
        axis=1,
    )
    results.plot_acceleration(
        out / "acceleration.png",
        t_w,
        commanded,
        accel,
        drones=list(range(min(m, ACCELERATION_PLOT_DRONES))),
    )
    return summary


def _cpu_count() -> int:
    import os

    return os.cpu_count() or 1


# --- command line ------------------------------------------------------------------------------


def configure(parser: argparse.ArgumentParser) -> None:
    from gcs.plan_cli import configure as scenario_arguments

    scenario_arguments(parser)  # SCENARIO, --out, --set: the same as `swarm-gcs plan`
    parser.add_argument(
        "--no-live", action="store_true", help="no live terminal view (for logs and CI)"
    )


def run(args: argparse.Namespace) -> int:
    from planner.scenario import load_scenario

    try:
        scenario = load_scenario(args.scenario, overrides=args.overrides)
    except ScenarioError as e:
        print(f"swarm-gcs sim: error: {e}", file=sys.stderr)
        return EXIT_SCENARIO_ERROR
    from gcs.results import default_run_dir

    out = args.out or default_run_dir(scenario.name)
    live = not getattr(args, "no_live", False) and sys.stdout.isatty()
    from sim.exceptions import SimError

    try:
        summary = asyncio.run(fly_scenario(scenario, out, live=live))
    except (GcsError, PlannerError, SimError) as e:
        print(f"swarm-gcs sim: error: {e}", file=sys.stderr)
        return EXIT_FLIGHT_ERROR
    _print_summary(summary, out)
    return EXIT_OK


def _print_summary(summary: dict[str, Any], out: Path) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    table = Table(title=f"{summary['scenario']}: flown in the simulator")
    table.add_column("metric")
    table.add_column("value", justify="right")
    rows = [
        ("drones", summary["drones"]),
        ("min separation [m]", f"{summary['min_separation']:.3f}"),
        ("required [m]", summary["min_separation_required"]),
        ("violations", summary["violations"]),
        ("max goal error [m]", f"{max(summary['goal_error']):.3f}"),
        ("reached", f"{sum(summary['reached'])}/{summary['drones']}"),
        ("setpoint rate [Hz]", f"{summary['setpoint_rate_hz']:.1f}"),
        (
            "tracking error p50/max [m]",
            f"{summary['tracking_error']['p50']:.3f}/{summary['tracking_error']['max']:.3f}",
        ),
        ("replans / deadline misses", f"{summary['replans']} / {summary['deadline_misses']}"),
        (
            "plan time p50/max [ms]",
            f"{summary['plan_time_s']['p50'] * 1e3:.1f}/{summary['plan_time_s']['max'] * 1e3:.1f}",
        ),
        ("lost vehicles", len(summary["lost_vehicles"])),
    ]
    for name, value in rows:
        table.add_row(escape(name), str(value))
    console = Console()
    console.print(table)
    console.print(f"results in {out}")
