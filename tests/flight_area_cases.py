"""Random fleets in random flight areas, and a judge of their flown motion that shares no code
with the planner (issue 28's property test and its fuzz campaign,
benchmarks/fuzz_flight_area.py).

`make_case(params)` builds a scenario document (TOML-shaped dict, with its `[world]` table) from a
few drawn parameters: 2-12 drones in one of six layouts (head-on pairs, swaps, a chain, a line
reversal, a grid mirror, random), every graph kind with and without a neighbour cap, 0-60 %
loss, close starts (a pair exactly at delta), waypoints, and a world of a floor, maybe a ceiling,
a fence (polygon or box), speed limits and box and cylinder obstacles.

`judge(case, t, P, V, A)` resamples the flown motion at 1 kHz by its own zero-order-hold formula
(p + v s + a s^2 / 2 between the flight's samples) and measures, with its own geometry: the
lowest and highest z against floor and ceiling, the worst fence and obstacle intrusion, the
highest horizontal, climb and descent speeds, the smallest pairwise distance (against delta, or
the start distance of a pair that started closer), each drone's largest distance from its
start-waypoints-goal polyline and its arrival time (from when it stays within the goal
tolerance to the end).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

LAYOUTS = ("head-on", "swap", "chain", "line-reversal", "grid-mirror", "random")
GRAPHS = ("complete", "none", "sequence", "range")
LOSSES = (0.0, 0.05, 0.2, 0.4, 0.6)
TOLERANCE = 1e-6
"""[m], [m/s] Slack of every check, for floating point only."""
MIN_BUDGET = 15.0
"""[s] The shortest time budget of a case at twice the straight-line time (the issue's "at
least 15 s"); at three times, 1.5 times this."""
PATH_BOUND = 2.0
"""[m] Largest distance a drone may fly from its start-waypoints-goal path."""
UPSAMPLE = 10
"""Sub-samples per flight sample: 100 Hz flights judged at 1 kHz."""


@dataclass(frozen=True)
class CaseParams:
    """What a case is drawn from (hypothesis draws these; the fuzz draws them from a seed)."""

    seed: int
    size: int
    layout: str
    graph: str
    capped: bool
    loss: float
    close_start: bool
    waypoints: bool
    ceiling: bool
    fence: str  # "none" | "polygon" | "box"
    speed: bool
    obstacles: int


@dataclass
class Case:
    """A generated scenario and what the judge needs to know of it.

    Attributes:
        params: What it was drawn from.
        doc: The scenario document (with its [world] table).
        world: The [world] table alone.
        paths: Per drone, its start, waypoints and goal, (K, 3) [m].
        straight: [s] the straight-line time of the slowest drone's path at max_acc and within
            the speed limits (each leg from rest to rest, `leg_time`).
    """

    params: CaseParams
    doc: dict[str, Any]
    world: dict[str, Any]
    paths: list[Array]
    straight: float

    def budget(self, factor: float) -> float:
        """[s] `factor` times the straight-line time, at least `factor` / 2 times MIN_BUDGET
        (twice: at least 15 s, the issue's; three times: at least 22.5 s)."""
        return max(0.5 * factor * MIN_BUDGET, factor * self.straight)

    @property
    def label(self) -> str:
        p = self.params
        return (f"seed={p.seed} M={p.size} {p.layout} graph={p.graph}{'/cap' if p.capped else ''}"
                f" loss={p.loss} close={p.close_start} wp={p.waypoints} ceil={p.ceiling} "
                f"fence={p.fence} speed={p.speed} obstacles={p.obstacles}")


def draw_params(rng: np.random.Generator, seed: int) -> CaseParams:
    """Parameters of one fuzz case."""
    return CaseParams(
        seed=seed,
        size=int(rng.integers(2, 13)),
        layout=str(rng.choice(LAYOUTS)),
        graph=str(rng.choice(GRAPHS)),
        capped=bool(rng.random() < 0.4),
        loss=float(rng.choice(LOSSES)),
        close_start=bool(rng.random() < 0.25),
        waypoints=bool(rng.random() < 0.25),
        ceiling=bool(rng.random() < 0.5),
        fence=str(rng.choice(["none", "polygon", "box"])),
        speed=bool(rng.random() < 0.6),
        obstacles=int(rng.choice([0, 0, 1, 2, 3])),
    )


# --------------------------------------------------------------------------------------------
# Layouts


def _layout(rng: np.random.Generator, kind: str, m: int, delta: float) -> tuple[Array, Array]:
    s = max(2.2 * delta, 0.8)  # spacing
    z0 = 0.0
    if kind == "head-on":
        starts, goals = [], []
        length = rng.uniform(2.0, 5.0)
        for k in range(m):
            pair, side = divmod(k, 2)
            y = pair * s
            x = -length / 2 if side == 0 else length / 2
            starts.append([x, y, z0])
            goals.append([-x, y, z0])
        return np.array(starts), np.array(goals)
    if kind == "line-reversal":
        x = (np.arange(m) - (m - 1) / 2) * s
        starts = np.column_stack([x, np.zeros(m), np.full(m, z0)])
        return starts, starts[::-1].copy()
    if kind == "grid-mirror":
        cols = int(math.ceil(math.sqrt(m)))
        idx = np.arange(m)
        starts = np.column_stack([(idx % cols) * s, (idx // cols) * s, np.full(m, z0)])
        centre = starts.mean(axis=0)
        return starts, 2 * centre - starts
    if kind == "chain":
        radius = max(s * m / (2 * math.pi), 1.0)
        a = 2 * math.pi * np.arange(m) / m
        starts = np.column_stack([radius * np.cos(a), radius * np.sin(a), np.full(m, z0)])
        shift = int(rng.integers(1, m)) if m > 1 else 0
        return starts, np.roll(starts, -shift, axis=0)
    # swap and random: points in a box, at least 2 delta apart
    side = max(2.0, s * math.sqrt(m) * 1.2)
    points = _spaced(rng, 2 * m if kind == "random" else m, side, 2.0 * delta)
    if kind == "random":
        return points[:m], points[m:]
    order = rng.permutation(m)
    goals = points.copy()
    for a, b in zip(order[0::2], order[1::2]):
        goals[a], goals[b] = points[b], points[a]
    return points, goals


def _spaced(rng: np.random.Generator, count: int, side: float, gap: float) -> Array:
    out: list[Array] = []
    while len(out) < count:
        p = np.array([rng.uniform(0, side), rng.uniform(0, side), rng.uniform(0, 0.5 * side)])
        if all(np.linalg.norm(p - q) >= gap for q in out):
            out.append(p)
        else:
            side *= 1.01
    return np.array(out)


# --------------------------------------------------------------------------------------------
# Cases


def make_case(params: CaseParams) -> Case:
    """The scenario of `params` (deterministic in them)."""
    rng = np.random.default_rng(params.seed)
    m = params.size
    delta = float(rng.uniform(0.3, 0.7))
    max_acc = float(rng.uniform(0.8, 2.0))
    starts, goals = _layout(rng, params.layout, m, delta)
    starts = starts + np.array([0.0, 0.0, 1.5])
    goals = goals + np.array([0.0, 0.0, 1.5])
    if params.close_start and m >= 2:
        # drone 1 exactly delta from drone 0 (the guarantee's edge)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        starts[1] = starts[0] + delta * direction
    waypoints: list[list[list[float]]] = [[] for _ in range(m)]
    if params.waypoints:
        for i in range(m):
            if rng.random() < 0.6:
                mid = 0.5 * (starts[i] + goals[i]) + rng.uniform(-1.0, 1.0, 3) * [1, 1, 0.4]
                waypoints[i] = [mid.tolist()]
    points = np.vstack([starts, goals, *[np.array(w) for w in waypoints if w]])
    world: dict[str, Any] = {}
    low = float(points[:, 2].min())
    world["floor"] = low - float(rng.choice([0.0, rng.uniform(0.05, 1.5)]))
    if params.ceiling:
        world["ceiling"] = float(points[:, 2].max()) + float(rng.uniform(0.3, 2.0))
    lo_xy, hi_xy = points[:, :2].min(axis=0), points[:, :2].max(axis=0)
    # room to step aside within the fence: at least 0.8 m and 1.5 delta round every point
    pad = float(rng.uniform(max(0.8, 1.5 * delta), 2.0))
    if params.fence == "box":
        world["fence"] = {"min": (lo_xy - pad).tolist(), "max": (hi_xy + pad).tolist()}
    elif params.fence == "polygon":
        world["fence"] = _hull_fence(points[:, :2], pad)
    if params.speed:
        world["max_speed_horizontal"] = float(rng.uniform(0.6, 2.0))
        world["max_speed_up"] = float(rng.uniform(0.4, 1.5))
        world["max_speed_down"] = float(rng.uniform(0.4, 1.5))
    obstacles = []
    tries = 0
    while len(obstacles) < params.obstacles and tries < 200:
        tries += 1
        ob = _obstacle(rng, starts, goals)
        if _clear_of(ob, points, delta) and _passable(ob, world, obstacles, delta):
            obstacles.append(ob)
    if obstacles:
        world["obstacles"] = obstacles
    graph: dict[str, Any] = {"kind": params.graph}
    if params.graph == "range":
        graph["range"] = float(rng.uniform(1.2, 3.0)) * max(delta, 0.5)
    if params.graph == "sequence":
        graph["sequence"] = _sequence(rng, m)
        graph["update_every"] = int(rng.integers(1, 3))
    if params.capped:
        graph["max_neighbours"] = int(rng.integers(1, 4))
    paths = [np.vstack([starts[i], *waypoints[i], goals[i]]) for i in range(m)]
    straight = max(path_time(path, max_acc, world) for path in paths)
    duration = max(1.5 * MIN_BUDGET, 3.0 * straight) + 2.0
    drones = []
    for i in range(m):
        drone: dict[str, Any] = {"start": starts[i].tolist(), "goal": goals[i].tolist()}
        if waypoints[i]:
            drone["waypoints"] = waypoints[i]
        drones.append(drone)
    doc: dict[str, Any] = {
        "name": f"fuzz-{params.seed}",
        "duration": round(duration, 1),
        "waypoint_period": 8.0,
        "planner": {"min_separation": delta, "max_acc": max_acc,
                    "max_iterations": int(rng.choice([30, 45]))},
        "graph": graph,
        "network": {"loss": params.loss, "seed": params.seed},
        "drones": drones,
        "world": world,
    }
    return Case(params, doc, world, paths, straight)


def leg_time(a: Array, b: Array, max_acc: float, world: dict[str, Any]) -> float:
    """[s] From rest at a to rest at b [m] in a straight line at max_acc [m/s^2], no faster
    than the world's speed limits along that line (a trapezoid of speed)."""
    d = np.asarray(b, float) - np.asarray(a, float)
    length = float(np.linalg.norm(d))
    if length < 1e-12:
        return 0.0
    e = d / length
    top = math.inf
    horizontal = math.hypot(e[0], e[1])
    if horizontal > 1e-9 and "max_speed_horizontal" in world:
        top = min(top, world["max_speed_horizontal"] / horizontal)
    key = "max_speed_up" if e[2] > 0 else "max_speed_down"
    if abs(e[2]) > 1e-9 and key in world:
        top = min(top, world[key] / abs(e[2]))
    if length >= top * top / max_acc:
        return length / top + top / max_acc
    return 2.0 * math.sqrt(length / max_acc)


def path_time(path: Array, max_acc: float, world: dict[str, Any]) -> float:
    """[s] `leg_time` summed over a path's legs (start, waypoints, goal)."""
    return sum(leg_time(a, b, max_acc, world) for a, b in zip(path[:-1], path[1:]))


def _hull_fence(xy: Array, pad: float) -> list[list[float]]:
    """A convex polygon around the points, `pad` [m] out (an octagon-ish hull of a box)."""
    lo, hi = xy.min(axis=0) - pad, xy.max(axis=0) + pad
    cut = min(0.25 * float(min(hi - lo)), 1.5 * pad)  # the box's corners' points stay in
    return [[lo[0] + cut, lo[1]], [hi[0] - cut, lo[1]], [hi[0], lo[1] + cut],
            [hi[0], hi[1] - cut], [hi[0] - cut, hi[1]], [lo[0] + cut, hi[1]],
            [lo[0], hi[1] - cut], [lo[0], lo[1] + cut]]


def _obstacle(rng: np.random.Generator, starts: Array, goals: Array) -> dict[str, Any]:
    i = int(rng.integers(len(starts)))
    centre = starts[i] + rng.uniform(0.3, 0.7) * (goals[i] - starts[i]) + rng.normal(0, 0.4, 3)
    margin = float(rng.uniform(0.1, 0.3))
    if rng.random() < 0.5:
        half = rng.uniform(0.05, 0.3, 3)
        return {"kind": "box", "min": (centre - half).tolist(), "max": (centre + half).tolist(),
                "margin": margin}
    return {"kind": "cylinder", "centre": centre[:2].tolist(),
            "radius": float(rng.uniform(0.05, 0.3)),
            "bottom": float(centre[2] - rng.uniform(0.3, 2.0)),
            "top": float(centre[2] + rng.uniform(0.3, 2.0)), "margin": margin}


def _clear_of(ob: dict[str, Any], points: Array, delta: float) -> bool:
    """No start, goal or waypoint within the obstacle's margin plus delta."""
    return bool((obstacle_distance(ob, points) > ob["margin"] + delta).all())


def _passable(ob: dict[str, Any], world: dict[str, Any], others: list[dict[str, Any]],
              delta: float) -> bool:
    """A way round the obstacle: its grown extent at least 2 delta + 0.3 m from the fence and
    from every other obstacle's (sampled on a ring round it)."""
    gap = 2.0 * delta + 0.3
    if ob["kind"] == "box":
        lo, hi = np.array(ob["min"]), np.array(ob["max"])
        centre, reach = 0.5 * (lo + hi), float(np.linalg.norm(0.5 * (hi - lo)[:2]))
    else:
        centre = np.array([*ob["centre"], 0.0])
        reach = ob["radius"]
    reach += ob["margin"]
    poly = fence_polygon(world.get("fence"))
    if poly is not None and float(fence_excess(poly, centre[:2])) > -(reach + gap):
        return False
    ring = np.array([[centre[0] + (reach + gap) * math.cos(a), centre[1] + (reach + gap)
                      * math.sin(a)] for a in np.linspace(0, 2 * math.pi, 16, endpoint=False)])
    for other in others:
        if other["kind"] == "box":
            lo, hi = np.array(other["min"]), np.array(other["max"])
            z = 0.5 * (lo[2] + hi[2])
        else:
            z = 0.5 * (other["bottom"] + other["top"])
        points = np.column_stack([ring, np.full(len(ring), z)])
        if (obstacle_distance(other, points) < other["margin"]).any():
            return False
    return True


def _sequence(rng: np.random.Generator, m: int) -> list[list[list[int]]]:
    out = []
    for _ in range(int(rng.integers(1, 4))):
        a = (rng.random((m, m)) < 0.5).astype(int)
        a = np.triu(a, 1)
        a = a + a.T
        out.append(a.tolist())
    return out


# --------------------------------------------------------------------------------------------
# The judge's geometry (its own, not the planner's)


def fence_polygon(fence: Any) -> Array | None:
    """The fence's vertices (V, 2), counter-clockwise; None without a fence."""
    if fence is None:
        return None
    if isinstance(fence, dict):
        (x0, y0), (x1, y1) = fence["min"], fence["max"]
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)
    poly = np.array(fence, float)
    area = 0.5 * np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1)
                        * poly[:, 1])
    return poly if area > 0 else poly[::-1].copy()


def fence_excess(poly: Array, xy: Array) -> Array:
    """How far [m] each point (..., 2) lies outside the convex polygon (<= 0 inside)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    edge = b - a
    outward = np.column_stack([edge[:, 1], -edge[:, 0]]) / np.linalg.norm(edge, axis=1)[:, None]
    return np.asarray(np.max(np.einsum("...d,ed->...e", xy, outward)
                             - np.sum(outward * a, axis=1), axis=-1))


def obstacle_distance(ob: dict[str, Any], p: Array) -> Array:
    """Signed distance [m] of points (..., 3) from the obstacle's surface (< 0 inside)."""
    p = np.asarray(p, float)
    if ob["kind"] == "box":
        lo, hi = np.array(ob["min"], float), np.array(ob["max"], float)
        c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
        q = np.abs(p - c) - h
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        inside = np.minimum(q.max(axis=-1), 0.0)
        return np.asarray(outside + inside)
    c = np.array(ob["centre"], float)
    radial = np.linalg.norm(p[..., :2] - c, axis=-1) - ob["radius"]
    vertical = np.maximum(ob["bottom"] - p[..., 2], p[..., 2] - ob["top"])
    q = np.stack([radial, vertical], axis=-1)
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(q.max(axis=-1), 0.0)
    return np.asarray(outside + inside)


def path_distance(path: Array, p: Array) -> Array:
    """Distance [m] of points (K, 3) from the polyline `path` (L, 3)."""
    best = np.full(p.shape[0], np.inf)
    if len(path) == 1:
        return np.asarray(np.linalg.norm(p - path[0], axis=-1))
    for a, b in zip(path[:-1], path[1:]):
        e = b - a
        ee = max(float(e @ e), 1e-18)
        s = np.clip((p - a) @ e / ee, 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(p - (a + s[:, None] * e), axis=-1))
    return best


# --------------------------------------------------------------------------------------------
# The judge


@dataclass
class Verdict:
    """What the judge found in one flight (every distance in [m], speed in [m/s], time in [s]).

    `floor_excess` etc. are the worst amounts beyond the limit (<= 0: never beyond).
    """

    floor_excess: float = -math.inf
    ceiling_excess: float = -math.inf
    fence_excess: float = -math.inf
    obstacle_excess: float = -math.inf
    speed_excess: float = -math.inf
    separation_excess: float = -math.inf
    lowest_z: float = math.inf
    off_path: list[float] = field(default_factory=list)
    arrival: list[float] = field(default_factory=list)

    @property
    def worst_off_path(self) -> float:
        return max(self.off_path, default=0.0)

    @property
    def last_arrival(self) -> float:
        return max(self.arrival, default=0.0)

    def area_failures(self) -> list[str]:
        out = []
        for name in ("floor", "ceiling", "fence", "obstacle", "speed"):
            value = getattr(self, f"{name}_excess")
            if value > TOLERANCE:
                out.append(f"{name} exceeded by {value:.4f}")
        return out


def upsample(t: Array, P: Array, V: Array, A: Array) -> tuple[Array, Array, Array]:
    """The motion at UPSAMPLE points per flight sample interval, by p + v s + a s^2 / 2, the
    acceleration of each interval its velocity change over its length (the plan's steps hold
    theirs over whole intervals; `A`, the command at each sample, is ambiguous at a step's end
    and is not read)."""
    h = np.diff(t)
    acc = np.diff(V, axis=0) / h[:, None, None]  # (K-1, M, 3)
    s = (np.arange(UPSAMPLE) / UPSAMPLE)[None, :] * h[:, None]  # (K-1, U)
    p = P[:-1, None] + V[:-1, None] * s[..., None, None] + 0.5 * acc[:, None] * \
        (s * s)[..., None, None]
    v = V[:-1, None] + acc[:, None] * s[..., None, None]
    tt = t[:-1, None] + s
    k = p.shape[0] * UPSAMPLE
    return (np.append(tt.reshape(k), t[-1]), np.concatenate([p.reshape(k, *P.shape[1:]), P[-1:]]),
            np.concatenate([v.reshape(k, *V.shape[1:]), V[-1:]]))


def judge(case: Case, t: Array, P: Array, V: Array, A: Array) -> Verdict:
    """Judge a flight (t (K,), P, V, A (K, M, 3) of the ideal plant)."""
    world = case.world
    tt, p, v = upsample(np.asarray(t, float), np.asarray(P, float), np.asarray(V, float),
                        np.asarray(A, float))
    out = Verdict()
    z = p[..., 2]
    out.lowest_z = float(z.min())
    out.floor_excess = float((world["floor"] - z).max())
    if "ceiling" in world:
        out.ceiling_excess = float((z - world["ceiling"]).max())
    poly = fence_polygon(world.get("fence"))
    if poly is not None:
        out.fence_excess = float(fence_excess(poly, p[..., :2]).max())
    for ob in world.get("obstacles", []):
        out.obstacle_excess = max(out.obstacle_excess,
                                  float((ob["margin"] - obstacle_distance(ob, p)).max()))
    speeds = [-math.inf]
    if "max_speed_horizontal" in world:
        speeds.append(float((np.linalg.norm(v[..., :2], axis=-1)
                             - world["max_speed_horizontal"]).max()))
    if "max_speed_up" in world:
        speeds.append(float((v[..., 2] - world["max_speed_up"]).max()))
    if "max_speed_down" in world:
        speeds.append(float((-v[..., 2] - world["max_speed_down"]).max()))
    out.speed_excess = max(speeds)
    m = p.shape[1]
    delta = case.doc["planner"]["min_separation"]
    if case.params.graph != "none" and m >= 2:
        i, j = np.triu_indices(m, 1)
        d = np.linalg.norm(p[:, i] - p[:, j], axis=-1)
        floor = np.minimum(delta, d[0])  # a pair that started closer: never closer than that
        out.separation_excess = float((floor[None] - d).max())
    tolerance = case.doc.get("goal_tolerance", 0.05)
    for k in range(m):
        out.off_path.append(float(path_distance(case.paths[k], p[:, k]).max()))
        error = np.linalg.norm(p[:, k] - case.paths[k][-1], axis=-1)
        outside = np.flatnonzero(error > tolerance)
        if outside.size == 0:
            out.arrival.append(0.0)
        elif outside[-1] == len(tt) - 1:
            out.arrival.append(math.inf)
        else:
            out.arrival.append(float(tt[outside[-1] + 1]))
    return out


# --------------------------------------------------------------------------------------------
# The issue's two cases, rebuilt from its description


def _case_of(name: str, starts: Array, goals: Array, planner: dict[str, Any],
             graph: dict[str, Any], loss: float, params: CaseParams,
             duration: float = 45.0) -> Case:
    m = len(starts)
    paths = [np.vstack([starts[i], goals[i]]) for i in range(m)]
    world = {"floor": SCENARIO_DEFAULT_FLOOR}
    straight = max(path_time(path, planner["max_acc"], world) for path in paths)
    doc: dict[str, Any] = {
        "name": name,
        "duration": duration,
        "planner": planner,
        "graph": graph,
        "network": {"loss": loss, "seed": params.seed},
        "drones": [{"start": s.tolist(), "goal": g.tolist()} for s, g in zip(starts, goals)],
    }
    return Case(params, doc, world, paths, straight)


SCENARIO_DEFAULT_FLOOR = -1.5
"""[m] A scenario's floor without a [world] table (0.5 m above `sim`'s ground at z = -2)."""


def issue_head_on(length: float = 4.0, spacing: float = 1.0, seed: int = 0) -> Case:
    """12 drones in head-on pairs at z = 1.64 m, range graph 1.87 m, no loss, delta 0.63,
    max_acc 1.97 (the issue: drone 7 went down to z = -21.4 m)."""
    starts, goals = [], []
    for k in range(12):
        pair, side = divmod(k, 2)
        x = -length / 2 if side == 0 else length / 2
        starts.append([x, pair * spacing, 1.64])
        goals.append([-x, pair * spacing, 1.64])
    params = CaseParams(seed, 12, "head-on", "range", False, 0.0, False, False, False, "none",
                        False, 0)
    return _case_of("issue-head-on", np.array(starts), np.array(goals),
                    {"min_separation": 0.63, "max_acc": 1.97},
                    {"kind": "range", "range": 1.87}, 0.0, params)


def issue_line_reversal(spacing: float = 0.9, seed: int = 2) -> Case:
    """9 drones reversing a line, complete graph capped at 3 neighbours, 20 % loss (the issue:
    one left along (-1, -1, -1) and ended 13.8 m from its goal)."""
    x = (np.arange(9) - 4.0) * spacing
    starts = np.column_stack([x, np.zeros(9), np.full(9, 1.0)])
    params = CaseParams(seed, 9, "line-reversal", "complete", True, 0.2, False, False, False,
                        "none", False, 0)
    return _case_of("issue-line-reversal", starts, starts[::-1].copy(),
                    {"min_separation": 0.4, "max_acc": 1.0},
                    {"kind": "complete", "max_neighbours": 3}, 0.2, params)
