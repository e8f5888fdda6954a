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

    [failsafe]                # optional: the vehicles' own braking when setpoints stop
    kind = "simulator"        # planner.scenarios.failsafe_table ("px4", "none", fields)

    [[drones]]
    start = [0.0, 0.5, 0.0]   # [m] fleet frame: x north, y east, z up; starts at rest
    goal  = [1.0, 1.4, 0.0]   # [m]
    waypoints = [[0.5, 1.0, 0.0]]   # optional, visited in order before goal

A drone that gives waypoints but no goal takes its last waypoint as its goal (that point is then
the goal, not also a waypoint). Every mistake raises `ScenarioError(path, key, expected, got)`;
drones starting (or goals lying) closer than `min_separation` only warn.

`load_scenario(path, overrides)` applies the CLI's `--set KEY=VALUE` overrides (grammar in
`planner.scenarios.overrides`, e.g. `--set network.loss=0.1`) before validating; a bad value that
came from an override is reported with the path "<override>".
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from planner.config import BrakingEnvelope, GraphConfig, NetworkConfig, PlannerConfig
from planner.exceptions import ScenarioError
from planner.scenarios import overrides as _overrides
from planner.scenarios.failsafe_table import DEFAULT_FAILSAFE, FAILSAFE_KEYS, parse_failsafe
from planner.scenarios.tables import GRAPH_KEYS, NETWORK_KEYS, PLANNER_KEYS, SettingsTables
from planner.scenarios.toml_tables import read_toml

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]

DEFAULT_GOAL_TOLERANCE = 0.05
"""[m] Distance to its goal within which a drone counts as arrived."""

TOP_KEYS = (
    "name",
    "description",
    "duration",
    "goal_tolerance",
    "waypoint_period",
    "planner",
    "graph",
    "network",
    "failsafe",
    "drones",
)
DRONE_KEYS = ("start", "goal", "waypoints")
SCHEMA = _overrides.OverrideSchema(
    top=TOP_KEYS,
    tables={"planner": PLANNER_KEYS, "graph": GRAPH_KEYS, "network": NETWORK_KEYS,
            "failsafe": FAILSAFE_KEYS},
    arrays={"drones": DRONE_KEYS},
)
"""What --set overrides may name."""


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
    return parse_scenario(read_toml(path), source=str(path), overrides=overrides)


def parse_scenario(
    data: Mapping[str, Any], source: str = "<memory>", overrides: Sequence[str] = ()
) -> Scenario:
    """Validate a scenario already read from TOML (or built as a dict).

    Args:
        data: The TOML document as a mapping.
        source: Where it came from, named in error messages.
        overrides: "dotted.key=value" strings applied before validation.

    Raises:
        ScenarioError: Naming `source` (or "<override>" for a bad override), the key and what
            was expected.
    """
    data = apply_overrides(data, overrides, source)
    try:
        return _Parser(source).scenario(data)
    except ScenarioError as e:
        blamed = _overrides.blame_override(e, overrides)
        if blamed is e:
            raise
        raise blamed from e


def apply_overrides(
    data: Mapping[str, Any], overrides: Sequence[str], source: str
) -> dict[str, Any]:
    """A deep copy of the scenario document `data` with each "dotted.key=value" override set;
    keys may index drones (`drones[1].goal=[0, 0, 1]`). Values are validated later.

    Raises:
        ScenarioError: path "<override>": the override has no "=", or names an unknown key.
    """
    return _overrides.apply_overrides(data, overrides, source, SCHEMA)


# --------------------------------------------------------------------------------------------
# Validation


class _Parser(SettingsTables):
    """Validates one scenario document."""

    def scenario(self, data: Mapping[str, Any]) -> Scenario:
        self.check_keys(data, TOP_KEYS, "")
        for key in ("name", "duration", "drones"):
            if key not in data:
                raise self.error(key, "this key (it is required)")
        name = self.string(data["name"], "name")
        if not name.strip():
            raise self.error("name", "a non-empty string", name)
        description = self.string(data.get("description", ""), "description")
        duration = self.number(data["duration"], "duration", positive=True)
        goal_tolerance = self.number(
            data.get("goal_tolerance", DEFAULT_GOAL_TOLERANCE), "goal_tolerance", positive=True
        )
        waypoint_period = None
        if "waypoint_period" in data:
            waypoint_period = self.number(data["waypoint_period"], "waypoint_period", positive=True)
        planner = self.planner(self.table(data.get("planner", {}), "planner"))
        drones = self.drones(data["drones"])
        graph = self.graph(self.table(data.get("graph", {}), "graph"), len(drones))
        network = self.network(self.table(data.get("network", {}), "network"))
        failsafe = parse_failsafe(self, self.table(data.get("failsafe", {}), "failsafe"))
        warnings = self.separation_warnings(drones, planner.min_separation)
        for warning in warnings:
            logger.warning("%s", warning)
        return Scenario(
            name=name,
            description=description,
            duration=duration,
            planner=planner,
            graph=graph,
            drones=drones,
            goal_tolerance=goal_tolerance,
            waypoint_period=waypoint_period,
            network=network,
            failsafe=failsafe,
            source=self.source,
            warnings=warnings,
        )

    def drones(self, value: Any) -> tuple[DroneSpec, ...]:
        if not isinstance(value, list) or not value:
            raise self.error("drones", "at least one [[drones]] table", value)
        specs = []
        for n, item in enumerate(value):
            prefix = f"drones[{n}]"
            table = self.table(item, prefix)
            self.check_keys(table, DRONE_KEYS, prefix + ".")
            if "start" not in table:
                raise self.error(prefix + ".start", "a start position [x, y, z] in [m] (required)")
            start = self.vector(table["start"], prefix + ".start")
            waypoints = np.zeros((0, 3))
            if "waypoints" in table:
                raw = table["waypoints"]
                if not isinstance(raw, list):
                    raise self.error(prefix + ".waypoints", "a list of [x, y, z] positions", raw)
                points = [self.vector(p, f"{prefix}.waypoints[{k}]") for k, p in enumerate(raw)]
                waypoints = np.array(points, dtype=float).reshape(-1, 3)
            if "goal" in table:
                goal = self.vector(table["goal"], prefix + ".goal")
            elif len(waypoints):
                goal, waypoints = waypoints[-1].copy(), waypoints[:-1].copy()
            else:
                raise self.error(
                    prefix + ".goal", "a goal position [x, y, z] in [m] (or a list of waypoints)"
                )
            specs.append(DroneSpec(start=start, goal=goal, waypoints=waypoints))
        return tuple(specs)

    def separation_warnings(
        self, drones: Sequence[DroneSpec], min_separation: float
    ) -> tuple[str, ...]:
        warnings = []
        for what, points in (
            ("start", [d.start for d in drones]),
            ("goal", [d.goal for d in drones]),
        ):
            for i, j in itertools.combinations(range(len(points)), 2):
                distance = float(np.linalg.norm(points[i] - points[j]))
                if distance < min_separation:
                    subject = (
                        f"drones {i} and {j} start"
                        if what == "start"
                        else (f"the goals of drones {i} and {j} lie")
                    )
                    warnings.append(
                        f"{self.source}: {subject} {distance:.3f} m apart, closer than "
                        f"planner.min_separation = {min_separation:g} m"
                    )
        return tuple(warnings)
