"""The results of a flight in the simulator, from the simulator's truth and the station's log.

`write_sim_results` writes summary.json (the planner summary's keys from the flown truth, plus
the simulator's own keys), trajectories.csv, trajectories.png, separation.png and
acceleration.png. Truth rows are the simulator's (`sim.fleet.TRUTH_COLUMNS`: t, sysid, x, y, z,
vx, vy, vz, ... in each vehicle's local NED); this module reads them without importing `sim`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from gcs.estimation.frames import ned_to_fleet, vector_ned_to_fleet
from gcs.exceptions import GcsError
from gcs.results import plots
from gcs.results import summary as results
from gcs.simflight.events import EventLog
from gcs.tracking.settling import WINDOW as SETTLE_WINDOW
from planner.scenarios.scenario import Scenario

if TYPE_CHECKING:
    from gcs.station.ground_station import StationLog

Array = npt.NDArray[np.float64]

ACCELERATION_PLOT_DRONES = 6
"""At most this many drones in acceleration.png (one row each)."""


@dataclass(frozen=True)
class SimFlight:
    """What a flight in the simulator leaves behind, for `write_sim_results`.

    Attributes:
        scenario: The scenario flown.
        offset: Position [m] of every vehicle's local NED origin in the fleet frame, (3,).
        truth_rows: The simulator's truth rows of the whole flight (NED, sim time [s]).
        sim_offset: Sim time minus station time [s].
        goals: The mission's final goals [m] (fleet frame), (M, 3): a goal may change in flight.
        log: The station's log.
        hover_thrust: The station's final hover thrust of each vehicle, in [0, 1].
        events: When the scripted events were played.
        cpu: CPU over the flight: {"process_fraction_of_one_core" (the station's process),
            "sim_process_fraction_of_one_core", "cores", "sim_skipped_s"}.
        tlog_packets: Packets written to each vehicle's .tlog.
    """

    scenario: Scenario
    offset: Array
    truth_rows: Sequence[Sequence[Any]]
    sim_offset: float
    goals: Array
    log: StationLog
    hover_thrust: list[float]
    events: EventLog
    cpu: dict[str, float | int]
    tlog_packets: list[int]


def cpu_usage(
    cpu_seconds: float, wall_seconds: float, sim_skipped: float, sim_fraction: float,
    streamer_seconds: float = 0.0,
) -> dict[str, Any]:
    """The summary's "cpu" object: the station process's CPU time [s] over wall time [s], its
    setpoint streamer process's (0 when the streamer runs in the station's process), the
    simulator process's (CPU seconds per second), cores, and the simulated time [s] the
    simulator skipped because its loop stalled."""
    return {
        "process_fraction_of_one_core": cpu_seconds / max(wall_seconds, 1e-9),
        "streamer_process_fraction_of_one_core": streamer_seconds / max(wall_seconds, 1e-9),
        "sim_process_fraction_of_one_core": float(sim_fraction),
        "cores": os.cpu_count() or 1,
        "sim_skipped_s": float(sim_skipped),
    }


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
    ned = np.array(
        [[by_time[t][i + 1][2:8] for i in range(size)] for t in times], dtype=float
    ).reshape(len(times), size, 6)
    return np.array(times), ned_to_fleet(ned[..., :3], offset), vector_ned_to_fleet(ned[..., 3:])


def resample_hold(t_src: Sequence[float], values: Sequence[Sequence[float]], t: Array) -> Array:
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


def setpoint_rate(log: StationLog, duration: float, skip: set[int]) -> float | None:
    """The lowest setpoint rate [Hz] over the vehicles not in `skip`: setpoints the station
    sent in station time [0, duration] [s], over `duration`; None when every vehicle is
    skipped."""
    rates = []
    for i, stamps in enumerate(log.setpoint_times):
        if i in skip:
            continue
        t = np.asarray(stamps, float)
        rates.append(np.count_nonzero((t >= 0) & (t <= duration)) / duration)
    return min(rates) if rates else None


def worst_tracking(log: StationLog, skip: set[int]) -> dict[str, Any] | None:
    """Where the fleet was farthest from its plans: the vehicle (not in `skip`), the station
    time [s] and |planned - measured| [m] of that setpoint; None without setpoints. A flight
    that went beyond its tracking margin is looked into from there."""
    best: dict[str, Any] | None = None
    for i, errors in enumerate(log.tracking_errors):
        if i in skip or not errors:
            continue
        k = int(np.argmax(errors))
        if best is None or errors[k] > best["error"]:
            best = {"vehicle": i, "t": float(log.setpoint_times[i][k]),
                    "error": float(errors[k])}
    return best


def steady_state_truth(t: Array, positions: Array, goals: Array, window: float) -> list[float]:
    """Per vehicle, the mean distance [m] of its true position (K, M, 3) from its final goal
    (M, 3) over the last `window` [s] of station times t (K,)."""
    last = t >= t[-1] - window
    d = np.linalg.norm(positions[last] - goals[None], axis=-1).mean(axis=0)
    return [round(float(x), 4) for x in d]


def write_sim_results(flight: SimFlight, out: Path) -> dict[str, Any]:
    """Write the flight's files to `out` (existing) and return the summary."""
    scenario, log, events = flight.scenario, flight.log, flight.events
    m = scenario.size
    t_sim, positions, velocities = truth_arrays(flight.truth_rows, m, flight.offset)
    t = t_sim - flight.sim_offset  # station time
    # up to the first truth sample at or after the end (the state "at duration")
    after = np.flatnonzero(t >= scenario.duration - 1e-6)
    t_end = t[after[0]] if len(after) else scenario.duration
    window = (t >= -1e-6) & (t <= t_end + 1e-9)
    t_w, p_w, v_w = t[window], positions[window], velocities[window]
    if len(t_w) < 2:
        raise GcsError("the simulator recorded no truth during the flight")
    accel = np.gradient(v_w, t_w, axis=0)
    flown = replace(
        scenario,
        drones=tuple(replace(d, goal=flight.goals[i]) for i, d in enumerate(scenario.drones)),
    )
    resumed = {r[0] for r in log.resumed}
    lost_ids = {e.vehicle for e in log.lost} | {f[0] for f in log.failsafes if f[0] not in resumed}
    held = {c[2] for c in log.operator_commands if c[1] in ("hold", "land")}  # by the console
    unflown = lost_ids | set(events.killed) | set(events.switched) | held
    tracking = [e for i in range(m) if i not in lost_ids for e in log.tracking_errors[i]]
    worst = worst_tracking(log, lost_ids)
    lost = []
    for e in log.lost:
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
        "tracking_error": results.stats(tracking),
        "setpoint_rate_hz": setpoint_rate(log, scenario.duration, unflown),
        "setpoint_latency_s": results.stats(log.setpoint_latencies, ("p50", "p99", "max")),
        "deadline_misses": log.deadline_misses,
        "lost_vehicles": lost,
        "failsafes": [list(f) for f in log.failsafes],
        "resumed": [list(r) for r in log.resumed],
        "longest_stall": dict(log.longest_stall),
        "min_planned_separation": log.min_planned_separation,
        "late_plan_time_s": results.stats(log.late_plan_times),
        "goal_changes": [[g[0], g[1], list(g[2])] for g in events.goals],
        "cpu": flight.cpu,
        "tlog_packets": flight.tlog_packets,
        "hover_thrust": flight.hover_thrust,
        "estimation_margin": log.estimation_margin,
        "stalls": log.stalls,
        "beyond_tracking_margin": log.beyond_tracking_margin,
        "margins_widened": log.margins_widened,
        "widest_margin": log.widest_margin,
        "worst_tracking": worst,
        "steady_state_error": log.steady_state_errors(),
        "steady_state_error_truth": steady_state_truth(t_w, p_w, flight.goals, SETTLE_WINDOW),
        "planner_restarts": log.planner_restarts,
        "operator_commands": [list(c) for c in log.operator_commands],
        "goals": flight.goals.tolist(),
        "sim_offset_s": flight.sim_offset,
    }
    summary = results.build_summary(
        flown, t_w, p_w, log.plan_times, log.iterations, log.fallbacks, log.replans, extra,
        uncertified=log.uncertified, messages_lost=log.messages_lost,
    )
    results.write_summary_json(out / "summary.json", summary)
    results.write_trajectories_csv(out / "trajectories.csv", t_w, p_w, v_w, accel)
    delta = scenario.planner.min_separation
    plots.plot_trajectories(out / "trajectories.png", flown, p_w, delta)
    plots.plot_separation(out / "separation.png", t_w, p_w, delta)
    commanded = np.stack(
        [resample_hold(log.setpoint_times[i], log.commanded[i], t_w) for i in range(m)], axis=1
    )
    plots.plot_acceleration(
        out / "acceleration.png",
        t_w,
        commanded,
        accel,
        drones=list(range(min(m, ACCELERATION_PLOT_DRONES))),
    )
    return summary
