"""Results of a flight: separation metrics, the summary.json contract, the CSV and the plots.

Every array is in the fleet frame (x north, y east, z up): positions (K, M, 3) in [m],
velocities in [m/s], accelerations in [m/s^2], sample times (K,) in [s], for K samples of M drones.
Used by `swarm-gcs plan` (ideal plant) and `swarm-gcs sim` (simulated vehicles).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only: never open a window, never need a display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402

from planner.scenario import Scenario  # noqa: E402

Array = npt.NDArray[np.float64]

CHUNK_BYTES = 32 * 1024 * 1024
"""Memory bound of one chunk of pairwise distances (M=24, K=20000 is about 130 MB at once)."""

MAX_DIAMONDS = 200
"""Red diamonds drawn per drone at most in trajectories.png (evenly thinned beyond)."""

CSV_COLUMNS = ("t", "drone", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az")


# --------------------------------------------------------------------------------------------
# Separation


def _check_positions(positions: npt.ArrayLike) -> Array:
    array = np.asarray(positions, dtype=float)
    if array.ndim != 3 or array.shape[2] != 3:
        raise ValueError(f"positions must have shape (K, M, 3), got {array.shape}")
    return array


def _pair_distance_chunks(positions: Array) -> Iterator[tuple[slice, Array]]:
    """Yield (samples, distances) with distances (k, P) for the P = M(M-1)/2 pairs i < j."""
    count, size, _ = positions.shape
    i, j = np.triu_indices(size, k=1)
    per_sample = max(1, i.size * 3 * 8)
    step = max(1, CHUNK_BYTES // per_sample)
    for begin in range(0, count, step):
        chunk = positions[begin : begin + step]
        diff = chunk[:, i, :] - chunk[:, j, :]
        yield slice(begin, begin + chunk.shape[0]), np.sqrt(np.einsum("kpc,kpc->kp", diff, diff))


def min_pairwise_distance(positions: npt.ArrayLike) -> Array:
    """Smallest distance between two drones at each sample.

    Args:
        positions: Shape (K, M, 3) [m].

    Returns:
        Shape (K,) [m]; inf everywhere when M < 2.
    """
    array = _check_positions(positions)
    result = np.full(array.shape[0], np.inf)
    if array.shape[1] < 2:
        return result
    for samples, distances in _pair_distance_chunks(array):
        result[samples] = distances.min(axis=1)
    return result


def count_violations(positions: npt.ArrayLike, delta: float) -> int:
    """Number of (pair, sample) combinations closer than delta [m]."""
    array = _check_positions(positions)
    if array.shape[1] < 2:
        return 0
    return int(sum(int(np.count_nonzero(d < delta)) for _, d in _pair_distance_chunks(array)))


def nearest_neighbour_distance(positions: npt.ArrayLike) -> Array:
    """Distance from each drone to its closest other drone, shape (K, M) [m] (inf if M < 2)."""
    array = _check_positions(positions)
    count, size, _ = array.shape
    result = np.full((count, size), np.inf)
    if size < 2:
        return result
    i, j = np.triu_indices(size, k=1)
    pairs_of = [np.flatnonzero((i == m) | (j == m)) for m in range(size)]
    for samples, distances in _pair_distance_chunks(array):
        for m, pairs in enumerate(pairs_of):
            result[samples, m] = distances[:, pairs].min(axis=1)
    return result


# --------------------------------------------------------------------------------------------
# Summary


@dataclass
class Summary:
    """The summary.json contract (the issue's keys), plus whatever `extra` the caller adds.

    Attributes:
        scenario: Scenario name.
        drones: Number of drones.
        duration: Flown time in [s].
        min_separation: Minimum pairwise distance over the executed motion in [m]
            (None with fewer than two drones).
        min_separation_required: delta in [m].
        violations: Pair-samples closer than delta.
        goal_error: Final distance of each drone to its goal in [m].
        reached: Whether each drone ended within the scenario's goal_tolerance.
        replans: Number of replans of the fleet.
        plan_time_s: Wall time of one fleet replan in [s]: {"p50", "p99", "max"}.
        admm_iterations: ADMM iterations per replan: {"mean", "max"}.
        fallbacks: Number of plans that were a previous plan's tail.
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


def _stats(values: Sequence[float], keys: Sequence[str]) -> dict[str, float | None]:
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
) -> Summary:
    """The `Summary` of a flight; see `build_summary`."""
    array = _check_positions(positions)
    times = np.asarray(t, dtype=float)
    if times.shape != (array.shape[0],):
        raise ValueError(f"t must have shape ({array.shape[0]},), got {times.shape}")
    delta = scenario.planner.min_separation
    separation = float(min_pairwise_distance(array).min()) if array.shape[1] >= 2 else None
    goal_error = np.linalg.norm(array[-1] - scenario.goals(), axis=1)
    return Summary(
        scenario=scenario.name,
        drones=int(array.shape[1]),
        duration=float(times[-1] - times[0]) if times.size else 0.0,
        min_separation=separation,
        min_separation_required=float(delta),
        violations=count_violations(array, delta),
        goal_error=[float(e) for e in goal_error],
        reached=[bool(e <= scenario.goal_tolerance) for e in goal_error],
        replans=int(replans),
        plan_time_s=_stats(plan_times_s, ("p50", "p99", "max")),
        admm_iterations=_stats([float(i) for i in iterations], ("mean", "max")),
        fallbacks=int(fallbacks),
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

    Returns:
        scenario, drones, duration, min_separation, min_separation_required, violations,
        goal_error, reached, replans, plan_time_s {p50, p99, max}, admm_iterations {mean, max},
        fallbacks, then the extra keys.
    """
    summary = make_summary(
        scenario, t, positions, plan_times_s, iterations, fallbacks, replans, extra
    )
    clash = set(summary.extra) & {f for f in Summary.__dataclass_fields__ if f != "extra"}
    if clash:
        raise ValueError(f"extra keys {sorted(clash)} would replace summary.json contract keys")
    return summary.to_dict()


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
    p = _check_positions(positions)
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
# Plots


def plot_trajectories(
    path: str | Path, scenario: Scenario, positions: npt.ArrayLike, delta: float
) -> None:
    """3D paths: starts as circles, goals as crosses, final positions as stars, and every point
    of a drone closer than delta [m] to another drone as a red diamond (the seed's figs 1, 2)."""
    array = _check_positions(positions)
    count, size, _ = array.shape
    fig = plt.figure(figsize=(8, 7))
    try:
        ax = fig.add_subplot(projection="3d")
        colours = plt.get_cmap("tab10" if size <= 10 else "tab20")
        goals = scenario.goals()
        close = nearest_neighbour_distance(array) < delta
        for m in range(size):
            colour = colours(m % colours.N)
            path_m = array[:, m, :]
            ax.plot(path_m[:, 0], path_m[:, 1], path_m[:, 2], color=colour, lw=1.2)
            ax.scatter(*path_m[0], marker="o", s=40, facecolors="none", edgecolors=[colour])
            ax.scatter(*goals[m], marker="x", s=50, color=colour)
            ax.scatter(*path_m[-1], marker="*", s=80, color=colour)
            waypoints = scenario.drones[m].waypoints if m < scenario.size else np.zeros((0, 3))
            if len(waypoints):
                ax.scatter(*waypoints.T, marker="s", s=15, color=colour)
            if close[:, m].any():
                points = path_m[close[:, m]]
                stride = max(1, len(points) // MAX_DIAMONDS)  # dense samples would hide the path
                ax.scatter(*points[::stride].T, marker="D", s=10, color="red", depthshade=False)
        handles = [
            plt.Line2D([], [], ls="", marker="o", mfc="none", mec="k", label="start"),
            plt.Line2D([], [], ls="", marker="x", color="k", label="goal"),
            plt.Line2D([], [], ls="", marker="*", color="k", label="final position"),
            plt.Line2D([], [], ls="", marker="D", color="red", label=f"closer than {delta:g} m"),
        ]
        ax.legend(handles=handles, loc="upper left", fontsize=8)
        spans = np.ptp(array.reshape(-1, 3), axis=0)
        ax.set_box_aspect(np.maximum(spans, 0.25 * max(float(spans.max()), 1e-9)))
        ax.set_xlabel("x north [m]")
        ax.set_ylabel("y east [m]")
        ax.set_zlabel("z up [m]")
        violations = int(close.any(axis=1).sum())
        ax.set_title(f"{scenario.name}: {size} drones, {violations} of {count} samples < delta")
        fig.savefig(path, dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)


def plot_separation(
    path: str | Path, t: npt.ArrayLike, positions: npt.ArrayLike, delta: float
) -> None:
    """Minimum pairwise distance [m] over time [s], with the delta line."""
    times = np.asarray(t, dtype=float)
    separation = min_pairwise_distance(positions)
    fig, ax = plt.subplots(figsize=(8, 4))
    try:
        ax.plot(times, separation, lw=1.2, label="min pairwise distance")
        ax.axhline(delta, color="red", ls="--", lw=1.0, label=f"delta = {delta:g} m")
        below = separation < delta
        if below.any():
            ax.fill_between(
                times, separation, delta, where=below, color="red", alpha=0.3, label="violation"
            )
        if np.isfinite(separation).any():
            low = float(np.nanmin(separation[np.isfinite(separation)]))
            ax.set_title(f"minimum separation {low:.3f} m (required {delta:g} m)")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("distance [m]")
        ax.set_ylim(bottom=0.0)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
        fig.savefig(path, dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)


def plot_acceleration(
    path: str | Path,
    t: npt.ArrayLike,
    commanded: npt.ArrayLike,
    actual: npt.ArrayLike,
    drones: Sequence[int] | None = None,
    t_actual: npt.ArrayLike | None = None,
) -> None:
    """Commanded against actual acceleration [m/s^2] per axis (the seed's fig. 3).

    Args:
        path: The PNG file.
        t: Sample times of `commanded`, shape (K,) [s].
        commanded: Shape (K, M, 3) [m/s^2].
        actual: Shape (K', M, 3) [m/s^2].
        drones: Which drones get a row of the grid (x, y, z columns); default all.
        t_actual: Sample times of `actual`, shape (K',) [s]; default `t`.
    """
    times = np.asarray(t, dtype=float)
    cmd = _check_positions(commanded)
    act = _check_positions(actual)
    times_actual = times if t_actual is None else np.asarray(t_actual, dtype=float)
    rows = list(range(cmd.shape[1])) if drones is None else list(drones)
    if not rows:
        raise ValueError("no drone to plot")
    fig, axes = plt.subplots(
        len(rows), 3, figsize=(11, 2.2 * len(rows) + 0.6), sharex=True, squeeze=False
    )
    try:
        for r, m in enumerate(rows):
            for c, axis in enumerate("xyz"):
                ax = axes[r][c]
                ax.plot(times, cmd[:, m, c], lw=1.0, label="commanded")
                ax.plot(times_actual, act[:, m, c], lw=1.0, ls="--", label="actual")
                ax.set_ylabel(f"drone {m} a{axis} [m/s²]", fontsize=8)
                ax.grid(True, alpha=0.3)
        for c in range(3):
            axes[-1][c].set_xlabel("t [s]")
        axes[0][0].legend(loc="upper right", fontsize=7)
        fig.tight_layout()
        fig.savefig(path, dpi=100)
    finally:
        plt.close(fig)


# --------------------------------------------------------------------------------------------
# Run directory


def default_run_dir(
    scenario_name: str, root: str | Path = "runs", now: datetime | None = None
) -> Path:
    """runs/<name>-<YYYYmmdd-HHMMSS>/ (not created); unsafe characters of the name become '_'."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", scenario_name).strip("._") or "scenario"
    stamp = (now or datetime.now()).strftime("%Y%m%d-%H%M%S")
    return Path(root) / f"{safe}-{stamp}"
