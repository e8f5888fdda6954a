"""The flight's figures: 3D paths, minimum separation over time, commanded against actual
acceleration (the seed's figs 1-3).

Each figure is built by a `*_figure` function that returns the matplotlib `Figure` (so a test can
read its axes and lines) and saved by the matching `plot_*`. Figures are made with matplotlib's
object API (`matplotlib.figure.Figure`), never pyplot: no global backend, no window, no display,
and matplotlib is only loaded by whoever draws. Arrays are in the fleet frame (x north, y east,
z up): positions (K, M, 3) [m], accelerations (K, M, 3) [m/s^2], times (K,) [s].
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np
import numpy.typing as npt
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from flightmath.separation import check_positions, min_pairwise_distance, nearest_neighbour_distance
from planner.scenarios.scenario import Scenario

MAX_DIAMONDS = 200
"""Red diamonds drawn per drone at most in trajectories.png (evenly thinned beyond)."""


def trajectories_figure(scenario: Scenario, positions: npt.ArrayLike, delta: float) -> Figure:
    """3D paths: starts as circles, goals as crosses, final positions as stars, and every point
    of a drone closer than delta [m] to another drone as a red diamond (the seed's figs 1, 2)."""
    array = check_positions(positions)
    count, size, _ = array.shape
    fig = Figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    colours = matplotlib.colormaps["tab10" if size <= 10 else "tab20"]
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
        Line2D([], [], ls="", marker="o", mfc="none", mec="k", label="start"),
        Line2D([], [], ls="", marker="x", color="k", label="goal"),
        Line2D([], [], ls="", marker="*", color="k", label="final position"),
        Line2D([], [], ls="", marker="D", color="red", label=f"closer than {delta:g} m"),
    ]
    ax.legend(handles=handles, loc="upper left", fontsize=8)
    spans = np.ptp(array.reshape(-1, 3), axis=0)
    ax.set_box_aspect(np.maximum(spans, 0.25 * max(float(spans.max()), 1e-9)))
    ax.set_xlabel("x north [m]")
    ax.set_ylabel("y east [m]")
    ax.set_zlabel("z up [m]")
    violations = int(close.any(axis=1).sum())
    ax.set_title(f"{scenario.name}: {size} drones, {violations} of {count} samples < delta")
    return fig


def plot_trajectories(
    path: str | Path, scenario: Scenario, positions: npt.ArrayLike, delta: float
) -> None:
    """`trajectories_figure` saved as a PNG."""
    trajectories_figure(scenario, positions, delta).savefig(path, dpi=110, bbox_inches="tight")


def separation_figure(t: npt.ArrayLike, positions: npt.ArrayLike, delta: float) -> Figure:
    """Minimum pairwise distance [m] over time [s], with the delta line."""
    times = np.asarray(t, dtype=float)
    separation = min_pairwise_distance(positions)
    fig = Figure(figsize=(8, 4))
    ax = fig.add_subplot()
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
    return fig


def plot_separation(
    path: str | Path, t: npt.ArrayLike, positions: npt.ArrayLike, delta: float
) -> None:
    """`separation_figure` saved as a PNG."""
    separation_figure(t, positions, delta).savefig(path, dpi=110, bbox_inches="tight")


def acceleration_figure(
    t: npt.ArrayLike,
    commanded: npt.ArrayLike,
    actual: npt.ArrayLike,
    drones: Sequence[int] | None = None,
    t_actual: npt.ArrayLike | None = None,
) -> Figure:
    """Commanded against actual acceleration [m/s^2] per axis (the seed's fig. 3).

    Args:
        t: Sample times of `commanded`, shape (K,) [s].
        commanded: Shape (K, M, 3) [m/s^2].
        actual: Shape (K', M, 3) [m/s^2].
        drones: Which drones get a row of the grid (x, y, z columns); default all.
        t_actual: Sample times of `actual`, shape (K',) [s]; default `t`.
    """
    times = np.asarray(t, dtype=float)
    cmd = check_positions(commanded)
    act = check_positions(actual)
    times_actual = times if t_actual is None else np.asarray(t_actual, dtype=float)
    rows = list(range(cmd.shape[1])) if drones is None else list(drones)
    if not rows:
        raise ValueError("no drone to plot")
    height = 2.2 * len(rows) + 0.6  # [in]
    fig = Figure(figsize=(11, height))
    axes = fig.subplots(len(rows), 3, sharex=True, squeeze=False)
    # Fixed margins, not tight_layout: its measuring of every tick label took a second of a
    # six-row figure's two (sim writes one per flight); 0.5 in below for the t labels.
    fig.subplots_adjust(left=0.07, right=0.99, bottom=0.5 / height, top=1 - 0.15 / height,
                        wspace=0.3, hspace=0.15)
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
    return fig


def plot_acceleration(
    path: str | Path,
    t: npt.ArrayLike,
    commanded: npt.ArrayLike,
    actual: npt.ArrayLike,
    drones: Sequence[int] | None = None,
    t_actual: npt.ArrayLike | None = None,
) -> None:
    """`acceleration_figure` saved as a PNG."""
    acceleration_figure(t, commanded, actual, drones, t_actual).savefig(path, dpi=100)
