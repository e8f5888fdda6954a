"""Generated scenarios for fleets of any size: where each drone starts and where it goes.

Four kinds, each a function of the fleet size M, the minimum separation delta [m] and (for
`random`) a seed, deterministic in all three:

- ``sphere-swap``: a Fibonacci sphere, each drone to its antipode (every path through the
  centre). The radius grows as sqrt(M) so that neighbours stay about 5 delta apart: M = 24,
  delta = 0.4 m gives radius 2.75 m, centre 3 m up, exactly `config/scenarios/sphere24_swap.toml`.
- ``circle-swap``: a horizontal circle, each drone to its antipode; neighbours 2.5 delta apart.
- ``random``: starts and goals drawn uniformly in a cube sized for the fleet (about
  (8 delta)^3 per drone), every two starts and every two goals at least 2 delta apart.
- ``grid-swap``: a cubic grid 5 delta apart, each drone to its mirror image through the
  grid's centre.

Positions are in the fleet frame (x north, y east, z up) [m], rounded to the millimetre as the
scenario files are written, and every layout keeps its lowest drone at least `FLOOR` up. The
settings written with them are those of the shipped sphere24 scenario
(`PLANNER_SETTINGS`), and the flight lasts long enough for the longest path
(`flight_duration`). `scenario_document` gives the TOML document `planner.scenarios.scenario` reads;
fleets larger than sphere24 get the neighbour cap `MAX_NEIGHBOURS`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from planner.exceptions import GeneratorError

Array = npt.NDArray[np.float64]

KINDS = ("sphere-swap", "circle-swap", "random", "grid-swap")

DEFAULT_MIN_SEPARATION = 0.4
"""[m] The planner's default delta."""

MIN_SPACING = 2.0
"""Every two starts (and every two goals) are at least this many delta apart."""

SPHERE_RADIUS_24 = 2.75
"""[m] Radius of the 24-drone sphere at delta = 0.4 m (the shipped sphere24 scenario); the
radius scales with sqrt(M) and with delta."""

CIRCLE_SPACING = 2.5
"""Distance between neighbours on the circle, in delta."""

GRID_SPACING = 5.0
"""Distance between neighbours on the grid, in delta."""

RANDOM_CELL = 8.0
"""Side, in delta, of the cube of space given to each drone of a random scenario."""

FLOOR = 0.25
"""[m] Lowest altitude of the sphere's bounding ball; the other layouts start 1 m up."""

RANDOM_TRIES = 200
"""Draws per drone before a random layout gives up (it cannot at the density above)."""

DECIMALS = 3
"""Positions are rounded to the millimetre, as the scenario files are written."""

PLANNER_SETTINGS: dict[str, Any] = {
    "horizon": 30,
    "dt": 0.1,
    "replan_period": 1.0,
    "max_acc": 1.0,
    "rho": 40.0,
    "max_iterations": 30,
    "q_position": 10.0,
    "q_velocity": 0.0,
    "r_acceleration": 13.0,
}
"""The [planner] table of generated scenarios (min_separation is added): sphere24's."""

MAX_NEIGHBOURS = 24
"""`[graph] max_neighbours` of generated fleets of more than MAX_NEIGHBOURS + 1 drones (smaller
ones have the complete graph, which the cap would not cut). With it, every generated kind of
50, 100 and 200 drones reaches every goal with no violation, and the 100-drone sphere swap
replans at about a fifth of the complete graph's median (README, [graph]; issue 9's
figures)."""

DURATION_BASE = 8.0
"""[s] Time added to every flight (at 5 s, the last drone of the 100-drone sphere swap arrived
at 39.8 s of its 39 s; the other 99 and every drone of the 50-drone sphere well before)."""

DURATION_PER_SQRT_M = 10.0
"""[s / sqrt(m)] Flight time per square root of the longest path (one drone alone covers
D metres in about 4 sqrt(D) s at max_acc 1 m/s^2; a crowded swap takes two to three times as
long)."""


@dataclass(frozen=True)
class Layout:
    """A generated fleet.

    Attributes:
        kind: One of KINDS.
        name: Short name, e.g. "sphere50-swap".
        description: One line saying how it was made.
        starts: Start positions (M, 3) [m], fleet frame (x north, y east, z up), at rest.
        goals: Goal positions (M, 3) [m].
        min_separation: delta [m] the layout was spaced for.
        seed: The seed it was drawn with (only `random` draws).
    """

    kind: str
    name: str
    description: str
    starts: Array
    goals: Array
    min_separation: float
    seed: int

    @property
    def size(self) -> int:
        """Number of drones M."""
        return int(self.starts.shape[0])

    @property
    def duration(self) -> float:
        """Flight time [s] long enough for the longest path (see `flight_duration`)."""
        return flight_duration(self.starts, self.goals)


def flight_duration(starts: Array, goals: Array) -> float:
    """Flight time [s] for drones going from `starts` to `goals` (M, 3) [m], whole seconds."""
    longest = float(np.linalg.norm(goals - starts, axis=1).max(initial=0.0))
    return float(math.ceil(DURATION_BASE + DURATION_PER_SQRT_M * math.sqrt(longest)))


def generate(
    kind: str, drones: int, seed: int = 0, min_separation: float = DEFAULT_MIN_SEPARATION
) -> Layout:
    """The layout of `kind` for `drones` drones spaced for `min_separation` [m].

    Raises:
        GeneratorError: An unknown kind, fewer than one drone, or a separation <= 0.
    """
    if kind not in KINDS:
        raise GeneratorError("kind", kind, "one of " + ", ".join(KINDS))
    if isinstance(drones, bool) or not isinstance(drones, int) or drones < 1:
        raise GeneratorError("drones", drones, "an integer >= 1")
    if not (math.isfinite(min_separation) and min_separation > 0):
        raise GeneratorError("min_separation", min_separation, "a distance > 0 [m]")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise GeneratorError("seed", seed, "an integer >= 0")
    return _BUILDERS[kind](drones, min_separation, seed)


def sphere_swap(drones: int, min_separation: float = DEFAULT_MIN_SEPARATION) -> Layout:
    """M drones on a Fibonacci sphere, each to its antipode."""
    m = drones
    radius = round(SPHERE_RADIUS_24 * math.sqrt(m / 24) * min_separation / 0.4, 2)
    centre = np.array([0.0, 0.0, radius + FLOOR])
    k = np.arange(m)
    z = 1.0 - (2 * k + 1) / m
    ring = np.sqrt(1.0 - z * z)
    theta = -(k + 0.5) * math.pi * (3.0 - math.sqrt(5.0))  # the golden angle
    offsets = radius * np.column_stack([ring * np.cos(theta), ring * np.sin(theta), z])
    starts = _round(centre + offsets)
    goals = _round(centre - offsets)
    return Layout(
        "sphere-swap", f"sphere{m}-swap",
        f"{m} drones on a Fibonacci sphere (radius {radius:g} m, centre {centre[2]:g} m up) "
        "each fly to the antipode",
        starts, goals, min_separation, 0,
    )


def circle_swap(drones: int, min_separation: float = DEFAULT_MIN_SEPARATION) -> Layout:
    """M drones on a horizontal circle 1 m up, each to its antipode."""
    m = drones
    chord = CIRCLE_SPACING * min_separation
    radius = round(chord / (2.0 * math.sin(math.pi / m)), 2) if m > 1 else chord
    angle = 2.0 * math.pi * np.arange(m) / m
    offsets = radius * np.column_stack([np.cos(angle), np.sin(angle), np.zeros(m)])
    centre = np.array([0.0, 0.0, 1.0])
    return Layout(
        "circle-swap", f"circle{m}-swap",
        f"{m} drones on a horizontal circle (radius {radius:g} m, z = 1 m) each fly to the "
        "antipode",
        _round(centre + offsets), _round(centre - offsets), min_separation, 0,
    )


def grid_swap(drones: int, min_separation: float = DEFAULT_MIN_SEPARATION) -> Layout:
    """M drones on a cubic grid (filled row by row, layer by layer), each to its mirror image
    through the centre of the grid's bounding box."""
    m = drones
    side = max(1, math.ceil(round(m ** (1.0 / 3.0), 9)))
    spacing = GRID_SPACING * min_separation
    k = np.arange(m)
    cells = np.column_stack([k % side, (k // side) % side, k // (side * side)]).astype(float)
    offsets = (cells - (cells.max(axis=0) + cells.min(axis=0)) / 2.0) * spacing
    centre = np.array([0.0, 0.0, 1.0 + offsets[:, 2].max()])
    return Layout(
        "grid-swap", f"grid{m}-swap",
        f"{m} drones on a cubic grid ({spacing:g} m apart) each fly to its mirror image "
        "through the centre",
        _round(centre + offsets), _round(centre - offsets), min_separation, 0,
    )


def random_layout(
    drones: int, min_separation: float = DEFAULT_MIN_SEPARATION, seed: int = 0
) -> Layout:
    """Starts and goals drawn uniformly in a cube (bottom 1 m up), every two starts and every
    two goals at least MIN_SPACING delta apart.

    Raises:
        GeneratorError: No spacing was found within RANDOM_TRIES draws per drone.
    """
    m = drones
    side = round(RANDOM_CELL * min_separation * m ** (1.0 / 3.0), 2)
    rng = np.random.default_rng(seed)
    low = np.array([-side / 2, -side / 2, 1.0])
    high = np.array([side / 2, side / 2, 1.0 + side])
    starts = _spaced_points(rng, m, low, high, MIN_SPACING * min_separation)
    goals = _spaced_points(rng, m, low, high, MIN_SPACING * min_separation)
    return Layout(
        "random", f"random{m}-seed{seed}",
        f"{m} drones from random starts to random goals in a {side:g} m cube (seed {seed})",
        starts, goals, min_separation, seed,
    )


def _spaced_points(
    rng: np.random.Generator, m: int, low: Array, high: Array, spacing: float
) -> Array:
    points = np.zeros((m, 3))
    count = 0
    for _ in range(RANDOM_TRIES * m):
        if count == m:
            break
        candidate = _round(rng.uniform(low, high))
        if count == 0 or np.linalg.norm(points[:count] - candidate, axis=1).min() >= spacing:
            points[count] = candidate
            count += 1
    if count < m:  # pragma: no cover - the cube leaves (8 delta)^3 per drone
        raise GeneratorError("drones", m, f"a fleet whose points fit {spacing:g} m apart")
    return points


def _round(points: Array) -> Array:
    # + 0.0 turns -0.0 into 0.0, so files read "0.0".
    return np.asarray(np.round(points, DECIMALS) + 0.0, dtype=np.float64)


_BUILDERS: dict[str, Callable[[int, float, int], Layout]] = {
    "sphere-swap": lambda m, d, s: sphere_swap(m, d),
    "circle-swap": lambda m, d, s: circle_swap(m, d),
    "random": lambda m, d, s: random_layout(m, d, s),
    "grid-swap": lambda m, d, s: grid_swap(m, d),
}


def default_max_neighbours(drones: int) -> int:
    """The neighbour cap a generated fleet of `drones` gets (0: none, the complete graph)."""
    return MAX_NEIGHBOURS if drones > MAX_NEIGHBOURS + 1 else 0


def scenario_document(layout: Layout, max_neighbours: int | None = None) -> dict[str, Any]:
    """The scenario TOML document (as `planner.scenarios.scenario.parse_scenario` reads it) of
    `layout`: sphere24's planner settings with its min_separation, a complete graph capped to
    `max_neighbours` per drone (None: `default_max_neighbours`; 0: no cap).

    Raises:
        GeneratorError: `max_neighbours` is negative.
    """
    if max_neighbours is None:
        max_neighbours = default_max_neighbours(layout.size)
    if max_neighbours < 0:  # the scenario parser's rule, said in the generator's terms
        raise GeneratorError("max_neighbours", max_neighbours,
                             "a whole number >= 0 (0: the complete graph)")
    graph: dict[str, Any] = {"kind": "complete"}
    if max_neighbours:
        graph["max_neighbours"] = max_neighbours
    return {
        "name": layout.name,
        "description": layout.description,
        "duration": layout.duration,
        "planner": {**PLANNER_SETTINGS, "min_separation": layout.min_separation},
        "graph": graph,
        "drones": [
            {"start": [float(x) for x in s], "goal": [float(x) for x in g]}
            for s, g in zip(layout.starts, layout.goals)
        ],
    }
