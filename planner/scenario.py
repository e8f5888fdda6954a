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

    [[drones]]
    start = [0.0, 0.5, 0.0]   # [m] fleet frame: x north, y east, z up; starts at rest
    goal  = [1.0, 1.4, 0.0]   # [m]
    waypoints = [[0.5, 1.0, 0.0]]   # optional, visited in order before goal

A drone that gives waypoints but no goal takes its last waypoint as its goal (that point is then
the goal, not also a waypoint). Every mistake raises `ScenarioError(path, key, expected, got)`;
drones starting (or goals lying) closer than `min_separation` only warn.
"""

from __future__ import annotations

import copy
import difflib
import itertools
import logging
import math
import re
import tomllib
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from planner.config import GraphConfig, PlannerConfig
from planner.exceptions import ConfigurationError, ScenarioError

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]

OVERRIDE_SOURCE = "<override>"
"""The `path` of a ScenarioError caused by a malformed or unknown --set override."""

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
    "drones",
)
PLANNER_KEYS = tuple(f.name for f in fields(PlannerConfig))
GRAPH_KEYS = tuple(f.name for f in fields(GraphConfig))
GRAPH_KINDS = typing.get_args(typing.get_type_hints(GraphConfig)["kind"])
DRONE_KEYS = ("start", "goal", "waypoints")

_PLANNER_TYPES = typing.get_type_hints(PlannerConfig)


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


def read_toml(path: str | Path) -> dict[str, Any]:
    """The TOML document in `path`; ScenarioError (key "<file>" or "<toml>") if unreadable."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        reason = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
        raise ScenarioError(source, "<file>", "a readable UTF-8 TOML file", reason) from e
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(source, "<toml>", "valid TOML", str(e)) from e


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
    data = apply_overrides(dict(data), overrides, source)
    overridden = [_split_override(o)[0] for o in overrides]
    try:
        return _Parser(source).scenario(data)
    except ScenarioError as e:
        # A bad value that came from --set is reported against the override, not the file.
        if any(_key_within(e.key, key) for key in overridden):
            raise ScenarioError(OVERRIDE_SOURCE, e.key, e.expected, e.got) from e
        raise


def apply_overrides(data: dict[str, Any], overrides: Sequence[str], source: str) -> dict[str, Any]:
    """Return a deep copy of `data` with each "dotted.key=value" override set.

    The value is read as a TOML value ("10", "0.5", "[1, 2, 3]", "true", '"x"') and, when it is
    not one, taken as a bare string (so `graph.kind=none` works). Keys may index drones:
    `drones[1].goal=[0, 0, 1]`. The values are validated later with the rest of the scenario.

    Raises:
        ScenarioError: path "<override>": the override has no "=", or names an unknown key.
    """
    result = copy.deepcopy(data)
    for override in overrides:
        key, value = _split_override(override)
        parts = _parse_key(key)
        logger.debug("%s: override %s = %r", source, key, value)
        _check_override_key(parts, key, result)
        target: Any = result
        for i, part in enumerate(parts[:-1]):
            following = parts[i + 1]
            if isinstance(part, int):
                target = target[part]
                continue
            if part not in target or not isinstance(target[part], (dict, list)):
                target[part] = [] if isinstance(following, int) else {}
            target = target[part]
        last = parts[-1]
        target[last] = value
    return result


# --------------------------------------------------------------------------------------------
# Overrides

_KEY_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


def _split_override(override: str) -> tuple[str, Any]:
    key, sep, raw = override.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError(OVERRIDE_SOURCE, override, "KEY=VALUE, e.g. planner.horizon=20")
    raw = raw.strip()
    try:
        value = tomllib.loads("v = " + raw)["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def _parse_key(key: str) -> list[str | int]:
    """'drones[2].goal' -> ['drones', 2, 'goal']."""
    parts: list[str | int] = []
    for piece in key.split("."):
        match = _KEY_PART.match(piece)
        if match is None:
            raise ScenarioError(
                OVERRIDE_SOURCE, key, "a dotted key such as planner.horizon or drones[0].goal"
            )
        parts.append(match.group(1))
        parts.extend(int(i) for i in re.findall(r"\[(\d+)\]", match.group(2)))
    return parts


def _check_override_key(parts: list[str | int], key: str, data: Mapping[str, Any]) -> None:
    """Reject an override key that no scenario could hold."""
    head = parts[0]
    if head not in TOP_KEYS:
        raise _unknown_key(OVERRIDE_SOURCE, key, str(head), TOP_KEYS, prefix="")
    if head in ("planner", "graph"):
        valid = PLANNER_KEYS if head == "planner" else GRAPH_KEYS
        if len(parts) != 2 or not isinstance(parts[1], str):
            raise ScenarioError(
                OVERRIDE_SOURCE, key, f"{head}.<key> with <key> one of {_list(valid)}"
            )
        if parts[1] not in valid:
            raise _unknown_key(OVERRIDE_SOURCE, key, parts[1], valid, prefix=f"{head}.")
        return
    if head == "drones":
        drones = data.get("drones")
        count = len(drones) if isinstance(drones, list) else 0
        if len(parts) != 3 or not isinstance(parts[1], int) or not isinstance(parts[2], str):
            raise ScenarioError(OVERRIDE_SOURCE, key, "drones[<index>].<key>, e.g. drones[0].goal")
        if parts[1] >= count:
            raise ScenarioError(
                OVERRIDE_SOURCE, key, f"a drone index below {count} (the scenario's drones)"
            )
        if parts[2] not in DRONE_KEYS:
            raise _unknown_key(
                OVERRIDE_SOURCE, key, parts[2], DRONE_KEYS, prefix=f"drones[{parts[1]}]."
            )
        return
    if len(parts) != 1:
        raise ScenarioError(OVERRIDE_SOURCE, key, f"{head} is a plain value, not a table")


def _key_within(key: str, override_key: str) -> bool:
    return key == override_key or key.startswith((override_key + ".", override_key + "["))


def _list(keys: Sequence[str]) -> str:
    return ", ".join(keys)


def known_key_expected(bad: str, valid: Sequence[str], prefix: str) -> str:
    """What an unknown key should have been: the valid keys, and the closest one."""
    close = difflib.get_close_matches(bad, valid, n=1, cutoff=0.6)
    hint = f"did you mean '{prefix}{close[0]}'? " if close else ""
    return f"a known key ({hint}valid: {_list(valid)})"


def _unknown_key(
    source: str, full_key: str, bad: str, valid: Sequence[str], prefix: str
) -> ScenarioError:
    return ScenarioError(source, full_key, known_key_expected(bad, valid, prefix))


# --------------------------------------------------------------------------------------------
# Validation


class TableParser:
    """Leaf validators of a TOML document, naming `source` in every error; shared with the
    ground station's fleet-file parser, which makes its own exception in `error`."""

    def __init__(self, source: str) -> None:
        self.source = source

    def error(self, key: str, expected: str, got: object = None) -> Exception:
        return ScenarioError(self.source, key, expected, got)

    def check_keys(self, table: Mapping[str, Any], valid: Sequence[str], prefix: str) -> None:
        for key in table:
            if key not in valid:
                raise self.error(prefix + key, known_key_expected(key, valid, prefix))

    def table(self, value: Any, key: str) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.error(key, "a table", value)
        return value

    def number(self, value: Any, key: str, positive: bool = False) -> float:
        """A finite float; an int is fine, a bool is not."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, "a number" + (" > 0" if positive else ""), value)
        number = float(value)
        if not math.isfinite(number):
            raise self.error(key, "a finite number", value)
        if positive and number <= 0:
            raise self.error(key, "a number > 0", value)
        return number

    def integer(self, value: Any, key: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, "an integer", value)
        return value

    def string(self, value: Any, key: str) -> str:
        if not isinstance(value, str):
            raise self.error(key, "a string", value)
        return value

    def choice(self, value: Any, key: str, choices: Sequence[str]) -> str:
        if not isinstance(value, str) or value not in choices:
            raise self.error(key, "one of " + " | ".join(f'"{c}"' for c in choices), value)
        return value

    def vector(self, value: Any, key: str) -> Array:
        """A position: a list of 3 finite numbers [m]."""
        expected = "a list of 3 finite numbers [x, y, z] in [m]"
        if not isinstance(value, list) or len(value) != 3:
            raise self.error(key, expected, value)
        for item in value:
            if isinstance(item, bool) or not isinstance(item, (int, float)):
                raise self.error(key, expected, value)
            if not math.isfinite(item):
                raise self.error(key, expected, value)
        return np.array(value, dtype=float)



class _Parser(TableParser):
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
            source=self.source,
            warnings=warnings,
        )

    def planner(self, table: Mapping[str, Any]) -> PlannerConfig:
        self.check_keys(table, PLANNER_KEYS, "planner.")
        values: dict[str, Any] = {}
        for key, value in table.items():
            kind = _PLANNER_TYPES[key]
            full = "planner." + key
            if kind is int:
                values[key] = self.integer(value, full)
            elif kind is float:
                values[key] = self.number(value, full)
            elif typing.get_origin(kind) is typing.Literal:
                values[key] = self.choice(value, full, typing.get_args(kind))
            else:  # pragma: no cover - a PlannerConfig field of a type this parser lacks
                raise TypeError(f"PlannerConfig.{key} has unsupported type {kind!r}")
        try:
            return PlannerConfig(**values)
        except ConfigurationError as e:
            raise self.error("planner", f"settings that work together ({e})") from e

    def graph(self, table: Mapping[str, Any], size: int) -> GraphConfig:
        self.check_keys(table, GRAPH_KEYS, "graph.")
        kind = self.choice(table.get("kind", "complete"), "graph.kind", GRAPH_KINDS)
        update_every = self.integer(table.get("update_every", 1), "graph.update_every")
        if update_every < 1:
            raise self.error(
                "graph.update_every", "an integer >= 1 (replans per graph)", update_every
            )
        comm_range = self.number(
            table.get("range", GraphConfig.range), "graph.range", positive=True
        )
        sequence: tuple[npt.NDArray[np.bool_], ...] = ()
        if "sequence" in table:
            sequence = self.sequence(table["sequence"], size)
        elif kind == "sequence":
            raise self.error(
                "graph.sequence", f'a list of {size}x{size} 0/1 matrices (kind = "sequence")'
            )
        return GraphConfig(
            kind=kind,  # type: ignore[arg-type]  # checked against GRAPH_KINDS above
            sequence=sequence,
            update_every=update_every,
            range=comm_range,
        )

    def sequence(self, value: Any, size: int) -> tuple[npt.NDArray[np.bool_], ...]:
        key = "graph.sequence"
        shape = f"{size}x{size}"
        if not isinstance(value, list) or not value:
            raise self.error(key, f"a non-empty list of {shape} 0/1 matrices", value)
        matrices = []
        for g, matrix in enumerate(value):
            mkey = f"{key}[{g}]"
            rows_ok = isinstance(matrix, list) and len(matrix) == size
            if not rows_ok or not all(isinstance(r, list) and len(r) == size for r in matrix):
                raise self.error(
                    mkey, f"a {shape} matrix (one row and column per drone, {size} drones)", matrix
                )
            adjacency = np.zeros((size, size), dtype=bool)
            for i, row in enumerate(matrix):
                for j, entry in enumerate(row):
                    if isinstance(entry, bool) or entry not in (0, 1):
                        raise self.error(f"{mkey}[{i}][{j}]", "0 or 1", entry)
                    adjacency[i, j] = entry == 1
            for i in range(size):
                if adjacency[i, i]:
                    raise self.error(f"{mkey}[{i}][{i}]", "0 on the diagonal (no self-links)", 1)
            asymmetric = np.argwhere(adjacency != adjacency.T)
            if asymmetric.size:
                i, j = (int(x) for x in asymmetric[0])
                raise self.error(
                    mkey,
                    f"a symmetric matrix ([{i}][{j}] = {int(adjacency[i, j])} but "
                    f"[{j}][{i}] = {int(adjacency[j, i])})",
                )
            matrices.append(adjacency)
        return tuple(matrices)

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
