"""Scenario files: the fleet, its goals, the planner settings and the communication graph.

A scenario is a TOML file (a contract other tools read and write)::

    name = "seed-custom"
    description = "The seed's 5-drone case study with full communication"
    duration = 10.0           # [s] flight time (the seed's endTime)
    goal_tolerance = 0.05     # [m] optional: a drone within this of its goal has reached it
    waypoint_period = 2.0     # [s] optional (default: none): time given to each waypoint

    [planner]                 # every key optional, 1:1 onto planner.config.PlannerConfig
    horizon = 30
    dt = 0.1

    [graph]                   # 1:1 onto planner.config.GraphConfig
    kind = "complete"         # "complete" | "none" | "sequence" | "range"
    # sequence = [[[0,1],[1,0]], [[0,0],[0,0]]]   # kind = "sequence": M x M 0/1 matrices, cycled
    # update_every = 1        # replans per graph of the sequence
    # range = 3.0             # [m] kind = "range"
    # max_neighbours = 8      # optional: links to at most the 8 nearest of them (0: no cap)

    [network]                 # 1:1 onto planner.config.NetworkConfig: links between agents
    loss = 0.0                # probability in [0, 1] that a message is lost
    seed = 0                  # seed of the draws that decide which messages are lost

    [failsafe]                # optional: the vehicles' own braking when setpoints stop, for
    kind = "simulator"        # the certificate (planner.scenarios.failsafe_table: "px4",
                              # fields; default "none": not modelled)

    [[drones]]
    start = [0.0, 0.5, 0.0]   # [m] fleet frame: x north, y east, z up; starts at rest
    goal  = [1.0, 1.4, 0.0]   # [m]
    waypoints = [[0.5, 1.0, 0.0]]   # optional, visited in order before goal

The keys are the fields of `ScenarioFile` (the tables' are those of planner.config's types),
read by planner.scenarios.reader: a new key is a new typed field. A drone that gives waypoints
but no goal takes its last waypoint as its goal (that point is then the goal, not also a
waypoint). Every mistake raises `ScenarioError(path, key, expected, got)`; drones starting (or
goals lying) closer than `min_separation` only warn.

`load_scenario(path, overrides)` applies the CLI's `--set KEY=VALUE` overrides (grammar in
`planner.scenarios.reader`, e.g. `--set network.loss=0.1`) before validating; a bad value that
came from an override is reported with the path "<override>".
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from functools import partial
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import numpy.typing as npt
from annotated_types import MinLen, Predicate

from flightmath.errors import ConfigFileError
from planner.config import (
    BrakingEnvelope,
    Expect,
    GraphConfig,
    NetworkConfig,
    PlannerConfig,
    Positive,
)
from planner.exceptions import ScenarioError
from planner.scenarios import reader
from planner.scenarios.checks import adjacency_sequence, separation_warnings
from planner.scenarios.failsafe_table import (
    DEFAULT_FAILSAFE,
    DEFAULT_KIND,
    FailsafeTable,
    Kind,
    failsafe_of,
)
from planner.scenarios.world import WorldTable, check_points, world_of
from planner.world import SCENARIO_GROUND

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]

DEFAULT_GOAL_TOLERANCE = 0.05
"""[m] Distance to its goal within which a drone counts as arrived."""

Vector = Annotated[
    tuple[float, float, float], Expect("a list of 3 finite numbers [x, y, z] in [m]")
]
"""A position [m] in the fleet frame (x north, y east, z up)."""
Waypoints = Annotated[tuple[Vector, ...], Expect("a list of [x, y, z] positions")]
NonEmpty = Annotated[str, Predicate(str.strip), Expect("a non-empty string")]


@dataclass(frozen=True, kw_only=True)
class Settings:
    """The keys scenario files and fleet files share (the fleet file is a scenario's settings
    plus its vehicles and station: gcs.config.fleet)."""

    description: str = ""
    goal_tolerance: Positive = DEFAULT_GOAL_TOLERANCE
    waypoint_period: Positive | None = None
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    graph: GraphConfig = field(default_factory=GraphConfig)
    world: WorldTable = field(default_factory=WorldTable)
    failsafe: FailsafeTable = field(default_factory=FailsafeTable)


@dataclass(frozen=True, kw_only=True)
class DroneTable:
    """One [[drones]] table as written (goal None: the last waypoint is the goal)."""

    start: Vector
    goal: Vector | None = None
    waypoints: Waypoints = ()


@dataclass(frozen=True, kw_only=True)
class ScenarioFile(Settings):
    """A scenario file as written: its keys, their types and their defaults."""

    name: NonEmpty
    duration: Positive
    network: NetworkConfig = field(default_factory=NetworkConfig)
    drones: Annotated[tuple[DroneTable, ...], MinLen(1)]


TOP_KEYS = tuple(f.name for f in fields(ScenarioFile))
PLANNER_KEYS = tuple(f.name for f in fields(PlannerConfig) if f.metadata.get("key", True))
RAW = (("graph", "sequence"), ("planner", "world"))
"""Keys checked by hand, not by the reader: the matrices' size is the number of drones; the
fence is a polygon or a box; `planner.world` is no key (PlannerConfig carries the [world]
table's area to the agents)."""


@dataclass(frozen=True)
class DroneSpec:
    """One drone of the scenario.

    Attributes:
        start: Start position, shape (3,) [m], fleet frame (x north, y east, z up); at rest.
        goal: Goal position, shape (3,) [m].
        waypoints: Intermediate positions, shape (K, 3) [m], K >= 0, visited in order before goal.
    """

    start: Array
    goal: Array
    waypoints: Array


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    Attributes:
        name: Short name (used for run directories).
        description: Free text.
        duration: Flight time in [s].
        planner: Planner settings.
        graph: Communication graph.
        drones: The fleet, in index order.
        goal_tolerance: A drone within this distance of its goal has reached it, in [m].
        waypoint_period: Time in [s] given to each waypoint before moving on; None lets the
            mission advance when a waypoint is reached.
        network: The radio links between agents (message loss).
        failsafe: What every vehicle's own failsafe does when its setpoints stop, for the
            certificate (None: not modelled; planner/scenarios/failsafe_table.py).
        source: The file the scenario came from, or "<memory>".
        warnings: Non-fatal findings (e.g. drones starting closer than min_separation).
    """

    name: str
    description: str
    duration: float
    planner: PlannerConfig
    graph: GraphConfig
    drones: tuple[DroneSpec, ...]
    goal_tolerance: float = DEFAULT_GOAL_TOLERANCE
    waypoint_period: float | None = None
    network: NetworkConfig = field(default_factory=NetworkConfig)
    failsafe: BrakingEnvelope | None = DEFAULT_FAILSAFE
    source: str = "<memory>"
    warnings: tuple[str, ...] = ()

    @property
    def size(self) -> int:
        """Number of drones M."""
        return len(self.drones)

    def starts(self) -> Array:
        """Start positions, shape (M, 3) [m]."""
        return np.array([d.start for d in self.drones], dtype=float).reshape(-1, 3)

    def goals(self) -> Array:
        """Goal positions, shape (M, 3) [m]."""
        return np.array([d.goal for d in self.drones], dtype=float).reshape(-1, 3)


# --------------------------------------------------------------------------------------------
# Loading


def load_scenario(path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Read, override and validate a scenario file.

    Args:
        path: The TOML file.
        overrides: "dotted.key=value" strings (the CLI's --set), applied before validation.

    Raises:
        ScenarioError: The file is missing, not TOML, or not a valid scenario.
    """
    return parse_scenario(reader.read_toml(path), source=str(path), overrides=overrides)


def parse_scenario(
    data: Mapping[str, Any],
    source: str = "<memory>",
    overrides: Sequence[str] = (),
    ground: float = SCENARIO_GROUND,
) -> Scenario:
    """Validate a scenario already read from TOML (or built as a dict).

    Args:
        data: The TOML document as a mapping.
        source: Where it came from, named in error messages.
        overrides: "dotted.key=value" strings applied before validation.
        ground: [m] The ground's z in the document's frame (the [world] table's default
            floor is 0.5 m above it): a scenario's, or a fleet file's (planner/world.py).

    Raises:
        ScenarioError: Naming `source` (or "<override>" for a bad override), the key and what
            was expected.
    """

    def build(file: ScenarioFile, document: Mapping[str, Any]) -> Scenario:
        return scenario_of(
            file,
            document,
            file.drones,
            name=file.name,
            duration=file.duration,
            network=file.network,
            source=source,
            ground=ground,
        )

    return reader.load(data, ScenarioFile, build, source, ScenarioError, overrides, RAW)


def apply_overrides(
    data: Mapping[str, Any], overrides: Sequence[str], source: str = ""
) -> dict[str, Any]:
    """A deep copy of the scenario document `data` with each "dotted.key=value" override set;
    keys may index drones (`drones[1].goal=[0, 0, 1]`). Values are validated later.

    Raises:
        ScenarioError: path "<override>": the override has no "=", or names an unknown key.
    """
    return reader.apply_overrides(data, overrides, ScenarioFile, source)


def scenario_of(
    settings: Settings,
    document: Mapping[str, Any],
    drones: Sequence[DroneTable],
    *,
    name: str,
    duration: float,
    network: NetworkConfig,
    source: str,
    error: type[ConfigFileError] = ScenarioError,
    prefix: str = "drones",
    ground: float = SCENARIO_GROUND,
    failsafe: Kind = DEFAULT_KIND,
) -> Scenario:
    """The scenario of a file's `settings` and `drones`: goals from waypoints, the graph's
    matrices checked in `document`, the flight area (`ground` [m]: the ground's z in the
    file's frame) with every start, waypoint and goal inside it, the separation warnings. The
    fleet file's vehicles are its drones (`prefix` "vehicles"); `failsafe` is the [failsafe]
    kind where the file gives none. Raises `error` naming `source`."""
    specs = []
    for n, drone in enumerate(drones):
        waypoints = np.array(drone.waypoints, dtype=float).reshape(-1, 3)
        if drone.goal is not None:
            goal = np.array(drone.goal, dtype=float)
        elif len(waypoints):
            goal, waypoints = waypoints[-1].copy(), waypoints[:-1].copy()
        else:
            raise error(
                source,
                f"{prefix}[{n}].goal",
                "a goal position [x, y, z] in [m] (or a list of waypoints)",
            )
        specs.append(DroneSpec(np.array(drone.start, dtype=float), goal, waypoints))
    fail = partial(error, source)
    graph = replace(settings.graph, sequence=adjacency_sequence(document, len(specs), fail))
    if graph.kind == "sequence" and not graph.sequence:
        size = len(specs)
        raise fail("graph.sequence", f'a list of {size}x{size} 0/1 matrices (kind = "sequence")')
    planner_table = document.get("planner")
    if isinstance(planner_table, Mapping) and "world" in planner_table:
        raise fail("planner.world", reader.known_key_expected("world", PLANNER_KEYS, "planner."))
    world = world_of(settings.world, document, ground, fail)
    check_points(world, [
        (f"{prefix}[{i}].{what}", point) for i, d in enumerate(specs)
        for what, point in (("start", d.start), *((f"waypoints[{k}]", w) for k, w in
                                                  enumerate(d.waypoints)), ("goal", d.goal))
    ], fail)
    planner = replace(settings.planner, world=world)
    warnings = separation_warnings(
        [d.start for d in specs], [d.goal for d in specs], planner.min_separation, source
    )
    for warning in warnings:
        logger.warning("%s", warning)
    return Scenario(
        name=name,
        description=settings.description,
        duration=duration,
        planner=planner,
        graph=graph,
        drones=tuple(specs),
        goal_tolerance=settings.goal_tolerance,
        waypoint_period=settings.waypoint_period,
        network=network,
        failsafe=failsafe_of(settings.failsafe, failsafe, fail),
        source=source,
        warnings=warnings,
    )
