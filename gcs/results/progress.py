"""Per-drone progress of a flight, and how it kept to the flight area (summary.json's
`off_path`, `rounds_stuck`, `area_excess`, `speed_excess`).

Positions are (K, M, 3) [m] in the fleet frame at sample times t (K,) [s].
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from planner.world import World

Array = npt.NDArray[np.float64]

STUCK_MOVE = 0.05
"""[m] A drone that moved less than this over a replan period, short of its goal and away from
its waypoints, was stuck that round."""


def path_distance(path: Array, points: Array) -> Array:
    """Distance [m] of points (K, 3) from the polyline `path` (L, 3) (start, waypoints, goal)."""
    path = np.asarray(path, float).reshape(-1, 3)
    if len(path) == 1:
        return np.asarray(np.linalg.norm(points - path[0], axis=-1))
    best = np.full(points.shape[0], np.inf)
    for a, b in zip(path[:-1], path[1:]):
        e = b - a
        s = np.clip((points - a) @ e / max(float(e @ e), 1e-18), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - (a + s[:, None] * e), axis=-1))
    return best


def off_path(paths: Sequence[Array], positions: Array) -> list[float]:
    """Each drone's largest distance [m] from its start-waypoints-goal path."""
    return [float(path_distance(path, positions[:, i]).max()) if positions.shape[0] else 0.0
            for i, path in enumerate(paths)]


def rounds_stuck(
    t: Array, positions: Array, paths: Sequence[Array], period: float, tolerance: float,
) -> list[int]:
    """Per drone, the replan periods [period s each] over which it moved less than STUCK_MOVE
    while farther than `tolerance` [m] from its goal and from each of its waypoints."""
    t = np.asarray(t, float)
    if t.size < 2 or period <= 0:
        return [0] * positions.shape[1]
    marks = np.arange(t[0], t[-1] + 1e-9, period)
    index = np.clip(np.searchsorted(t, marks), 0, t.size - 1)
    at = positions[index]  # (R, M, 3)
    out = []
    for i, path in enumerate(paths):
        targets = np.asarray(path, float).reshape(-1, 3)[1:]
        moved = np.linalg.norm(np.diff(at[:, i], axis=0), axis=-1)
        away = np.linalg.norm(at[:-1, i, None] - targets[None], axis=-1).min(axis=1) > tolerance
        out.append(int(np.count_nonzero((moved < STUCK_MOVE) & away)))
    return out


def area_excess(world: World, positions: Array) -> float | None:
    """The flown samples' worst excess [m] over the flight area: beyond the floor, ceiling or
    fence, or within an obstacle's margin (<= 0: inside throughout); None when unbounded."""
    if not (math.isfinite(world.floor) or math.isfinite(world.ceiling) or world.fence
            or world.obstacles):
        return None
    worst = -math.inf
    area = world.area_excess(positions)
    if area.size:
        worst = max(worst, float(area.max()))
    if world.obstacles:
        worst = max(worst, float((-world.obstacle_clearance(positions)).max()))
    return worst


def speed_excess(world: World, t: Array, positions: Array) -> float | None:
    """The flown motion's worst excess [m/s] over the speed limits (<= 0: within them), from
    the positions' differences; None without limits."""
    if not world.limits_speed or positions.shape[0] < 2:
        return None
    v = np.diff(positions, axis=0) / np.diff(np.asarray(t, float))[:, None, None]
    excess = np.stack([
        np.linalg.norm(v[..., :2], axis=-1) - world.max_speed_horizontal,
        v[..., 2] - world.max_speed_up,
        -v[..., 2] - world.max_speed_down,
    ])
    return float(excess.max())
