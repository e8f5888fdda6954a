"""A way round static obstacles for a drone they hold (issue 28).

The obstacles' half-spaces (planner/admm/obstacles.py) slide a drone round one obstacle, but
two obstacles whose margins touch make a notch: each one's plane faces the drone, and together
they hold it at the notch's bottom, at rest short of its target for good (a 4-drone chain in
the fuzz campaign, seed 38, ended 1.01 m short). Stepping aside by one separation does not
get it out either: the step is planned with the same planes.

So a drone jammed in a notch (planner/agents/progress.py `go_round`: plans cut short for
rounds, within a planning separation of two obstacles' margins) whose straight line to its
target runs through an obstacle's margin aims at a detour point instead: the nearest (by the
length of the way through it) point inside its corridor and the area from which it sees its
target, and that it sees from where it is. It flies there with the usual rows, and aims at its
target again as soon as it sees it, or reaches the point. Nothing of this runs in a world
without obstacles.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from planner.config import PlannerConfig
from planner.world import World

Array = npt.NDArray[np.float64]

SIGHT_STEP = 0.05
"""[m] Spacing of the samples of a line of sight (thinner than any obstacle with its margin
would need a finer one; the planner's own rows keep the margin in any case)."""
CLEARANCE = 0.1
"""[m] Room beyond the obstacles' margins (and the safety margin) that a line of sight keeps."""
REACHED = 0.15
"""[m] Within this of its detour point, a drone aims at its target again."""
ALONG = np.linspace(-1.0, 1.5, 11)
"""[m] Offsets of the detour points along the way (behind the drone: out of a notch first)."""
ACROSS = np.arange(0.2, 1.61, 0.1)
"""[m] Offsets of the detour points across the way (to either side, and up and down)."""
CHUNK = 24
"""Candidate points whose lines of sight are checked at once, nearest first (the whole grid
at once was 40 ms for a 6 m way; the first chunk, which mostly has one, some 6 ms)."""


def need(config: PlannerConfig) -> float:
    """[m] The clearance beyond the obstacles' margins that a line of sight keeps."""
    return config.safety_margin + CLEARANCE


def sees(world: World, a: Array, b: Array, room: float) -> bool:
    """Whether the segment from a to b [m] keeps `room` [m] beyond every obstacle's margin (or,
    starting closer than that, never gets closer than it starts)."""
    return bool(_clear(world, np.asarray(a, float)[None], np.asarray(b, float)[None], room)[0])


def _clear(world: World, a: Array, b: Array, room: float) -> npt.NDArray[np.bool_]:
    """`sees` of segments a (C, 3) to b (C, 3) [m] at once."""
    length = float(np.linalg.norm(b - a, axis=-1).max(initial=0.0))
    count = max(2, int(np.ceil(length / SIGHT_STEP)) + 1)
    s = np.linspace(0.0, 1.0, count)[None, :, None]
    points = a[:, None] + s * (b - a)[:, None]  # (C, S, 3)
    clearance = world.obstacle_clearance(points)
    floor = np.minimum(room, clearance[:, :1]) - 1e-6
    return np.asarray((clearance >= floor).all(axis=1))


def detour_point(p0: Array, target: Array, leg: tuple[Array, Array], width: float,
                 world: World, room: float) -> Array | None:
    """The detour point of a drone at p0 [m] held short of `target` [m]: on a grid round its
    way (ALONG x ACROSS, to either side, up and down), inside the area, within the capsule
    of radius `width` [m] round `leg` (its axis, from, to: inside its corridor) with `room`
    [m] to spare, with
    `room` beyond every obstacle's margin, seen from p0 and seeing `target` (`sees`); of those,
    the one with the shortest way p0 -> point -> target. None when there is none."""
    p0, target = np.asarray(p0, float), np.asarray(target, float)
    way = target - p0
    distance = float(np.linalg.norm(way))
    if distance < 1e-6:
        return None
    heading = way / distance
    right = np.cross([0.0, 0.0, 1.0], heading)
    if float(np.linalg.norm(right)) < 1e-6:  # a vertical way
        right = np.array([0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(heading, right)
    sides = np.array([right, -right, up, -up])
    grid = (p0 + ALONG[:, None, None, None] * heading
            + ACROSS[None, :, None, None] * sides[None, None])  # (A, C, 4, 3)
    points = grid.reshape(-1, 3)
    start, end = (np.asarray(x, float) for x in leg)
    axis = end - start
    s = (points - start) @ axis / max(float(axis @ axis), 1e-18)
    off = np.linalg.norm(points - start - np.clip(s, 0.0, 1.0)[:, None] * axis, axis=-1)
    keep = ((off <= width - room)  # inside the capsule round the leg, so the corridor
            & (world.area_excess(points) <= -room) & (world.obstacle_clearance(points) >= room))
    points = points[keep]
    if not len(points):
        return None
    cost = (np.linalg.norm(points - p0, axis=-1) + np.linalg.norm(target - points, axis=-1))
    points = points[np.argsort(cost, kind="stable")]
    for lo in range(0, len(points), CHUNK):  # the nearest first: mostly one chunk is enough
        chunk = points[lo:lo + CHUNK]
        seen = _clear(world, np.repeat(p0[None], len(chunk), axis=0), chunk, room)
        seen &= _clear(world, chunk, np.repeat(target[None], len(chunk), axis=0), room)
        good = np.flatnonzero(seen)
        if good.size:
            return chunk[good[0]].copy()
    return None
