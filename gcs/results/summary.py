"""Results of a flight: the summary.json contract, the CSV and the run directory.

Every array is in the fleet frame (x north, y east, z up): positions (K, M, 3) in [m],
velocities in [m/s], accelerations in [m/s^2], sample times (K,) in [s], for K samples of M drones.
Used by `swarm-gcs plan` (ideal plant) and `swarm-gcs sim` (simulated vehicles). The plots are in
`gcs.results.plots`, the separation metrics in `flightmath.separation` (re-exported here for the
importers that still name `gcs.results`).
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from flightmath.separation import (
    VIOLATION_TOLERANCE,
    check_positions,
    count_violations,
    min_pairwise_distance,
    min_separation_between_samples,
)
from gcs.results import progress
from planner.scenarios.scenario import Scenario

__all__ = [
    "CSV_COLUMNS",
    "Summary",
    "build_summary",
    "count_violations",
    "default_run_dir",
    "make_summary",
    "min_pairwise_distance",
    "stats",
    "write_summary_json",
    "write_trajectories_csv",
]

Array = npt.NDArray[np.float64]

CSV_COLUMNS = ("t", "drone", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az")


# --------------------------------------------------------------------------------------------
# Summary


@dataclass
class Summary:
    """The summary.json contract (the issue's keys), plus whatever `extra` the caller adds.

    Attributes:
        scenario: Scenario name.
        drones: Number of drones.
        duration: Flown time in [s].
        min_separation: Minimum pairwise distance over the executed motion in [m], between
            samples too (each drone's motion between two samples a straight segment: the
            same grid for every graph kind; None with fewer than two drones).
        min_separation_required: delta in [m].
        violations: Pair-samples closer than delta by more than VIOLATION_TOLERANCE (1e-6 m):
            a pair resting exactly at delta is not one.
        goal_error: Final distance of each drone to its goal in [m].
        reached: Whether each drone ended within the scenario's goal_tolerance.
        replans: Number of replans of the fleet.
        plan_time_s: Wall time of one fleet replan in [s]: {"p50", "p99", "max"}.
        admm_iterations: ADMM iterations per replan: {"mean", "max"}.
        fallbacks: Drone-rounds that flew a fallback (a shortened plan or the committed tail).
        uncertified: Drone-rounds flown without a certificate (see planner Plan.certified).
        messages_lost: Messages between the planner's agents that were lost.
        off_path: Per drone, its largest distance [m] from its start-waypoints-goal path.
        rounds_stuck: Per drone, the replan periods it spent without moving 5 cm, short of
            its goal and away from its waypoints (gcs/results/progress.py).
        area_excess: The flown samples' worst excess [m] over the flight area (floor, ceiling,
            fence, obstacles grown by their margins; <= 0 inside; None when unbounded).
        speed_excess: The worst excess [m/s] over the world's speed limits (None without).
        extra: More keys merged at the top level (e.g. the simulator's tracking error).
    """

    scenario: str
    drones: int
    duration: float
    min_separation: float | None
    min_separation_required: float
    violations: int
    goal_error: list[float]
    reached: list[bool]
    replans: int
    plan_time_s: dict[str, float | None]
    admm_iterations: dict[str, float | None]
    fallbacks: int
    uncertified: int = 0
    messages_lost: int = 0
    off_path: list[float] = field(default_factory=list)
    rounds_stuck: list[int] = field(default_factory=list)
    area_excess: float | None = None
    speed_excess: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The flat JSON object: the contract keys, then the extra ones."""
        data = asdict(self)
        extra = data.pop("extra")
        data.update(extra)
        return data

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent, default=_json_default)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def stats(
    values: Sequence[float], keys: Sequence[str] = ("p50", "max")
) -> dict[str, float | None]:
    """The named statistics ("p50", "p99", "max", "mean") of `values`; None each when empty."""
    array = np.asarray(values, dtype=float)
    if array.size == 0:
        return dict.fromkeys(keys)
    compute = {
        "p50": lambda: np.percentile(array, 50),
        "p99": lambda: np.percentile(array, 99),
        "max": lambda: array.max(),
        "mean": lambda: array.mean(),
    }
    return {key: float(compute[key]()) for key in keys}


def make_summary(
    scenario: Scenario,
    t: npt.ArrayLike,
    positions: npt.ArrayLike,
    plan_times_s: Sequence[float],
    iterations: Sequence[int],
    fallbacks: int,
    replans: int,
    extra: Mapping[str, Any] | None = None,
    uncertified: int = 0,
    messages_lost: int = 0,
) -> Summary:
    """The `Summary` of a flight; see `build_summary`."""
    array = check_positions(positions)
    times = np.asarray(t, dtype=float)
    if times.shape != (array.shape[0],):
        raise ValueError(f"t must have shape ({array.shape[0]},), got {times.shape}")
    delta = scenario.planner.min_separation
    separation = min_separation_between_samples(array) if array.shape[1] >= 2 else None
    goal_error = np.linalg.norm(array[-1] - scenario.goals(), axis=1)
    paths = [np.vstack([d.start, d.waypoints.reshape(-1, 3), d.goal]) for d in scenario.drones]
    world = scenario.planner.world
    return Summary(
        scenario=scenario.name,
        drones=int(array.shape[1]),
        duration=float(times[-1] - times[0]) if times.size else 0.0,
        min_separation=separation,
        min_separation_required=float(delta),
        violations=count_violations(array, delta, VIOLATION_TOLERANCE),
        goal_error=[float(e) for e in goal_error],
        reached=[bool(e <= scenario.goal_tolerance) for e in goal_error],
        replans=int(replans),
        plan_time_s=stats(plan_times_s, ("p50", "p99", "max")),
        admm_iterations=stats([float(i) for i in iterations], ("mean", "max")),
        fallbacks=int(fallbacks),
        uncertified=int(uncertified),
        messages_lost=int(messages_lost),
        off_path=progress.off_path(paths, array),
        rounds_stuck=progress.rounds_stuck(times, array, paths, scenario.planner.replan_period,
                                           scenario.goal_tolerance),
        area_excess=progress.area_excess(world, array),
        speed_excess=progress.speed_excess(world, times, array),
        extra=dict(extra or {}),
    )


def build_summary(
    scenario: Scenario,
    t: npt.ArrayLike,
    positions: npt.ArrayLike,
    plan_times_s: Sequence[float],
    iterations: Sequence[int],
    fallbacks: int,
    replans: int,
    extra: Mapping[str, Any] | None = None,
    uncertified: int = 0,
    messages_lost: int = 0,
) -> dict[str, Any]:
    """The summary.json object of a flight.

    Args:
        scenario: The flown scenario (name, delta, goals, goal_tolerance).
        t: Sample times, shape (K,) [s].
        positions: Executed positions, shape (K, M, 3) [m].
        plan_times_s: Wall time of each fleet replan in [s].
        iterations: ADMM iterations of each replan.
        fallbacks: Number of fallback plans flown.
        replans: Number of replans.
        extra: Keys merged at the top level (they may not replace the contract's keys).
        uncertified: Drone-rounds flown without a certificate.
        messages_lost: Messages between the planner's agents that were lost.

    Returns:
        scenario, drones, duration, min_separation, min_separation_required, violations,
        goal_error, reached, replans, plan_time_s {p50, p99, max}, admm_iterations {mean, max},
        fallbacks, uncertified, messages_lost, off_path, rounds_stuck, area_excess,
        speed_excess, then the extra keys.
    """
    summary = make_summary(
        scenario, t, positions, plan_times_s, iterations, fallbacks, replans, extra,
        uncertified, messages_lost,
    )
    clash = set(summary.extra) & {f for f in Summary.__dataclass_fields__ if f != "extra"}
    if clash:
        raise ValueError(f"extra keys {sorted(clash)} would replace summary.json contract keys")
    return summary.to_dict()


def shown(value: float | None, digits: int = 3, scale: float = 1.0) -> str:
    """A summary value for the tables: `value * scale` to `digits` decimals, "-" where nothing
    was measured (None: e.g. every vehicle left the flight)."""
    return "-" if value is None else f"{value * scale:.{digits}f}"


def write_summary_json(path: str | Path, summary: Mapping[str, Any]) -> None:
    Path(path).write_text(
        json.dumps(summary, indent=2, default=_json_default) + "\n", encoding="utf-8"
    )


# --------------------------------------------------------------------------------------------
# CSV


def write_trajectories_csv(
    path: str | Path,
    t: npt.ArrayLike,
    positions: npt.ArrayLike,
    velocities: npt.ArrayLike,
    accelerations: npt.ArrayLike,
) -> None:
    """Write t,drone,x,y,z,vx,vy,vz,ax,ay,az: one row per sample per drone, sample-major.

    Args:
        path: The CSV file.
        t: Shape (K,) [s].
        positions: Shape (K, M, 3) [m].
        velocities: Shape (K, M, 3) [m/s].
        accelerations: Shape (K, M, 3) [m/s^2].
    """
    p = check_positions(positions)
    v = np.asarray(velocities, dtype=float)
    a = np.asarray(accelerations, dtype=float)
    times = np.asarray(t, dtype=float)
    count, size, _ = p.shape
    if v.shape != p.shape or a.shape != p.shape or times.shape != (count,):
        raise ValueError(
            f"shapes differ: t {times.shape}, positions {p.shape}, velocities {v.shape}, "
            f"accelerations {a.shape}"
        )
    rows = np.empty((count * size, 11))
    rows[:, 0] = np.repeat(times, size)
    rows[:, 1] = np.tile(np.arange(size), count)
    rows[:, 2:5] = p.reshape(-1, 3)
    rows[:, 5:8] = v.reshape(-1, 3)
    rows[:, 8:11] = a.reshape(-1, 3)
    np.savetxt(
        path,
        rows,
        fmt=["%.6f", "%d"] + ["%.6f"] * 9,
        delimiter=",",
        header=",".join(CSV_COLUMNS),
        comments="",
    )


# --------------------------------------------------------------------------------------------
# Run directory


def default_run_dir(
    scenario_name: str, root: str | Path = "runs", now: datetime | None = None
) -> Path:
    """runs/<name>-<YYYYmmdd-HHMMSS>/ (not created); unsafe characters of the name become '_'."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", scenario_name).strip("._") or "scenario"
    stamp = (now or datetime.now()).strftime("%Y%m%d-%H%M%S")
    return Path(root) / f"{safe}-{stamp}"
