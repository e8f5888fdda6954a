"""Scenario files: the shipped ones, the format, and errors that name the file, key and fix."""

from __future__ import annotations

import copy
import logging
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scenario_factory import (
    PAIR_GRAPHS,
    VECTOR,
    error_of,
    minimal,
    write,
)

from planner.config import GraphConfig, NetworkConfig, PlannerConfig
from planner.exceptions import ScenarioError
from planner.scenarios.scenario import (
    PLANNER_KEYS,
    load_scenario,
    parse_scenario,
)
from planner.world import World


def test_defaults() -> None:
    scenario = parse_scenario(minimal())
    assert scenario.name == "test"
    assert scenario.description == ""
    # a scenario's world has a floor: 0.5 m above `sim`'s ground, 2 m below the origin
    assert scenario.planner == PlannerConfig(world=World(floor=-1.5))
    assert scenario.graph == GraphConfig()
    assert scenario.goal_tolerance == 0.05
    assert scenario.waypoint_period is None
    assert scenario.network == NetworkConfig(loss=0.0, seed=0)
    assert scenario.source == "<memory>"
    assert scenario.drones[0].waypoints.shape == (0, 3)


def test_int_is_fine_where_float_is_expected() -> None:
    data = minimal()
    data["duration"] = 7
    data["planner"] = {"dt": 1, "horizon": 30, "safety_margin": 0}
    scenario = parse_scenario(data)
    assert scenario.duration == 7.0 and isinstance(scenario.duration, float)
    assert scenario.planner.dt == 1.0 and isinstance(scenario.planner.dt, float)


def test_every_planner_field_is_a_key() -> None:
    data = minimal()
    data["planner"] = {
        "horizon": 20,
        "dt": 0.2,
        "replan_period": 0.6,
        "min_separation": 0.3,
        "max_acc": 2.0,
        "rho": 10.0,
        "max_iterations": 100,
        "q_position": 1.0,
        "q_velocity": 0.5,
        "r_acceleration": 2.0,
        "safety_margin": 0.05,
        "tolerance": 1e-4,
        "model": "euler",
        "commands": "coordination",
        "tilt": 0.0,
        "corridor": 0.5,
        "settle_radius": 0.8,
        "settle_stiffness": 4.0,
    }
    assert set(data["planner"]) == set(PLANNER_KEYS)
    scenario = parse_scenario(data)
    for key, value in data["planner"].items():
        assert getattr(scenario.planner, key) == value


def test_waypoints() -> None:
    data = minimal()
    data["drones"][0]["waypoints"] = [[1, 1, 1], [2, 2, 2]]
    data["drones"][1] = {"start": [5, 0, 0], "waypoints": [[5, 1, 0], [5, 2, 0]]}
    data["waypoint_period"] = 2
    scenario = parse_scenario(data)
    np.testing.assert_array_equal(scenario.drones[0].waypoints, [[1, 1, 1], [2, 2, 2]])
    np.testing.assert_array_equal(scenario.drones[0].goal, [0, 2, 0])
    # No goal: the last waypoint is the goal, the rest stay waypoints.
    np.testing.assert_array_equal(scenario.drones[1].goal, [5, 2, 0])
    np.testing.assert_array_equal(scenario.drones[1].waypoints, [[5, 1, 0]])
    assert scenario.waypoint_period == 2.0


def test_graph_kinds() -> None:
    data = minimal(4)
    data["graph"] = {"kind": "range", "range": 1.5}
    assert parse_scenario(data).graph == GraphConfig(kind="range", range=1.5)
    data["graph"] = {"kind": "none"}
    assert parse_scenario(data).graph.kind == "none"
    data["graph"] = {"kind": "sequence", "sequence": PAIR_GRAPHS, "update_every": 3}
    graph = parse_scenario(data).graph
    assert graph.update_every == 3
    np.testing.assert_array_equal(graph.sequence[1], np.array(PAIR_GRAPHS[1], dtype=bool))


def test_goal_warning(caplog: pytest.LogCaptureFixture) -> None:
    data = minimal(3)
    data["drones"][2]["goal"] = [0.1, 2.0, 0.3]
    with caplog.at_level(logging.WARNING, logger="planner.scenarios.scenario"):
        scenario = parse_scenario(data, source="w.toml")
    message = (
        "w.toml: the goals of drones 0 and 2 lie 0.316 m apart, "
        "closer than planner.min_separation = 0.4 m"
    )
    assert scenario.warnings == (message,)
    assert message in caplog.text


# --- errors -------------------------------------------------------------------------------------


def test_toml_syntax_error(tmp_path: Path) -> None:
    path = write(tmp_path, 'name = "x"\nduration = = 3\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    e = info.value
    assert (e.path, e.key, e.expected) == (str(path), "<toml>", "valid TOML")
    assert isinstance(e.__cause__, tomllib.TOMLDecodeError)
    assert str(e).startswith(f"{path}: <toml>: expected valid TOML, got ")
    assert "line 2" in str(e)


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key == "<file>"
    assert str(info.value).startswith(f"{path}: <file>: expected a readable UTF-8 TOML file")
    assert isinstance(info.value.__cause__, OSError)


@pytest.mark.parametrize(
    ("section", "bad", "key", "suggestion"),
    [
        ("planner", "horizn", "planner.horizn", "did you mean 'planner.horizon'?"),
        (
            "planner",
            "max_iteration",
            "planner.max_iteration",
            "did you mean 'planner.max_iterations'?",
        ),
        ("graph", "knd", "graph.knd", "did you mean 'graph.kind'?"),
        ("graph", "update_evry", "graph.update_evry", "did you mean 'graph.update_every'?"),
        (None, "duraton", "duraton", "did you mean 'duration'?"),
        (None, "goal_tolerence", "goal_tolerence", "did you mean 'goal_tolerance'?"),
        ("drones", "gaol", "drones[1].gaol", "did you mean 'drones[1].goal'?"),
    ],
)
def test_unknown_key(section: str | None, bad: str, key: str, suggestion: str) -> None:
    data = minimal()
    if section is None:
        data[bad] = 1.0
    elif section == "drones":
        data["drones"][1][bad] = [0, 0, 0]
    else:
        data[section] = {bad: 1}
    e = error_of(data)
    assert e.path == "scn.toml"
    assert e.key == key
    assert e.expected.startswith(f"a known key ({suggestion} valid: ")
    assert str(e).startswith(f"scn.toml: {key}: expected a known key ({suggestion}")


def test_unknown_key_without_close_match() -> None:
    data = minimal()
    data["planner"] = {"zzzzzz": 1}
    e = error_of(data)
    assert e.key == "planner.zzzzzz"
    assert e.expected.startswith("a known key (valid: horizon, dt, ")
    assert "did you mean" not in e.expected


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("planner.horizon", 30.5, "an integer"),
        ("planner.horizon", 30.0, "an integer"),
        ("planner.horizon", True, "an integer"),
        ("planner.max_iterations", "45", "an integer"),
        ("planner.dt", True, "a number"),
        ("planner.dt", "0.1", "a number"),
        ("planner.rho", [40.0], "a number"),
        ("planner.dt", math.nan, "a finite number"),
        ("planner.model", "rk4", 'one of "zoh" | "euler"'),
        ("planner.commands", 1, 'one of "prediction" | "coordination"'),
        ("graph.kind", "star", 'one of "complete" | "none" | "sequence" | "range"'),
        ("graph.update_every", 1.0, "an integer >= 1 (replans per graph)"),
        ("graph.update_every", 0, "an integer >= 1 (replans per graph)"),
        ("graph.range", 0, "a number > 0"),
        ("graph.range", -1.5, "a number > 0"),
        ("graph.range", False, "a number > 0"),
        ("graph.max_neighbours", 2.5, "an integer >= 0 (neighbours per drone; 0: no cap)"),
        ("graph.max_neighbours", -1, "an integer >= 0 (neighbours per drone; 0: no cap)"),
        ("duration", 0, "a number > 0"),
        ("duration", "10", "a number > 0"),
        ("duration", math.inf, "a finite number"),
        ("goal_tolerance", -0.1, "a number > 0"),
        ("waypoint_period", 0.0, "a number > 0"),
        ("name", 3, "a non-empty string"),
        ("name", "  ", "a non-empty string"),
        ("description", ["x"], "a string"),
    ],
)
def test_wrong_type(key: str, value: Any, expected: str) -> None:
    data = minimal()
    section, _, field = key.rpartition(".")
    if section:
        data[section] = {field: value}
    else:
        data[field] = value
    e = error_of(data)
    assert (e.path, e.key, e.expected) == ("scn.toml", key, expected)
    assert e.got == value or (isinstance(value, float) and math.isnan(value))
    assert str(e).startswith(f"scn.toml: {key}: expected {expected}, got ")


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("goal", [1.0, 2.0]),
        ("goal", [1.0, 2.0, 3.0, 4.0]),
        ("goal", [1.0, "2", 3.0]),
        ("goal", [1.0, True, 3.0]),
        ("goal", [1.0, math.inf, 3.0]),
        ("goal", [math.nan, 0.0, 0.0]),
        ("goal", 1.0),
        ("start", [0.0, 0.0]),
        ("start", "origin"),
    ],
)
def test_bad_position(field: str, value: Any) -> None:
    data = minimal()
    data["drones"][1][field] = value
    e = error_of(data)
    assert (e.key, e.expected) == (f"drones[1].{field}", VECTOR)
    assert str(e).startswith(f"scn.toml: drones[1].{field}: expected {VECTOR}")


def test_bad_waypoint() -> None:
    data = minimal()
    data["drones"][0]["waypoints"] = [[0, 0, 1], [0, 1]]
    e = error_of(data)
    assert (e.key, e.expected) == ("drones[0].waypoints[1]", VECTOR)
    data["drones"][0]["waypoints"] = [0, 0, 1]
    assert error_of(data).key == "drones[0].waypoints[0]"
    data["drones"][0]["waypoints"] = "a"
    e = error_of(data)
    assert (e.key, e.expected) == ("drones[0].waypoints", "a list of [x, y, z] positions")


def test_missing_start() -> None:
    data = minimal()
    del data["drones"][1]["start"]
    e = error_of(data)
    assert (e.key, e.expected) == ("drones[1].start", f"{VECTOR} (required)")
    assert str(e) == f"scn.toml: drones[1].start: expected {VECTOR} (required)"


def test_missing_goal() -> None:
    data = minimal()
    del data["drones"][0]["goal"]
    e = error_of(data)
    assert e.key == "drones[0].goal"
    assert e.expected == "a goal position [x, y, z] in [m] (or a list of waypoints)"


@pytest.mark.parametrize("drones", [[], None, {"start": [0, 0, 0]}, "x"])
def test_no_drones(drones: Any) -> None:
    data = minimal()
    if drones is None:
        del data["drones"]
        e = error_of(data)
        assert (e.key, e.expected) == ("drones", "at least one [[drones]] table (required)")
    else:
        data["drones"] = drones
        e = error_of(data)
        assert (e.key, e.expected) == ("drones", "at least one [[drones]] table")


def test_drone_not_a_table() -> None:
    data = minimal()
    data["drones"][1] = [0, 0, 0]
    e = error_of(data)
    assert (e.key, e.expected) == ("drones[1]", "a table")


@pytest.mark.parametrize(
    ("key", "expected"),
    [("name", "a non-empty string (required)"), ("duration", "a number > 0 (required)")],
)
def test_required_top_level(key: str, expected: str) -> None:
    data = minimal()
    del data[key]
    e = error_of(data)
    assert (e.key, e.expected, e.got) == (key, expected, None)


def test_section_not_a_table() -> None:
    data = minimal()
    data["planner"] = 3
    e = error_of(data)
    assert (e.key, e.expected, e.got) == ("planner", "a table", 3)


def sequence_error(matrices: Any, size: int = 4, kind: str = "sequence") -> ScenarioError:
    data = minimal(size)
    data["graph"] = {"kind": kind, "sequence": matrices}
    return error_of(data)


def test_sequence_missing() -> None:
    data = minimal(4)
    data["graph"] = {"kind": "sequence"}
    e = error_of(data)
    assert (e.key, e.expected) == (
        "graph.sequence",
        'a list of 4x4 0/1 matrices (kind = "sequence")',
    )


def test_sequence_empty() -> None:
    e = sequence_error([])
    assert (e.key, e.expected) == ("graph.sequence", "a non-empty list of 4x4 0/1 matrices")


def test_sequence_wrong_size() -> None:
    three = [[0, 1, 0], [1, 0, 0], [0, 0, 0]]
    e = sequence_error([PAIR_GRAPHS[0], three])
    assert e.key == "graph.sequence[1]"
    assert e.expected == "a 4x4 matrix (one row and column per drone, 4 drones)"
    assert str(e).startswith("scn.toml: graph.sequence[1]: expected a 4x4 matrix")
    # A ragged row, and a single matrix instead of a list of matrices.
    ragged = copy.deepcopy(PAIR_GRAPHS[0])
    ragged[2] = [0, 0, 0]
    assert sequence_error([ragged]).key == "graph.sequence[0]"
    assert sequence_error(PAIR_GRAPHS[0]).key == "graph.sequence[0]"


def test_sequence_not_symmetric() -> None:
    bad = copy.deepcopy(PAIR_GRAPHS[1])
    bad[0][3] = 1
    e = sequence_error([PAIR_GRAPHS[0], bad])
    assert e.key == "graph.sequence[1]"
    assert e.expected == "a symmetric matrix ([0][3] = 1 but [3][0] = 0)"


def test_sequence_not_binary() -> None:
    bad: list[list[Any]] = copy.deepcopy(PAIR_GRAPHS[0])
    bad[2][3] = bad[3][2] = 2
    e = sequence_error([bad])
    assert (e.key, e.expected, e.got) == ("graph.sequence[0][2][3]", "0 or 1", 2)
    bad[2][3] = bad[3][2] = 0.5
    assert sequence_error([bad]).key == "graph.sequence[0][2][3]"
    bad[2][3] = bad[3][2] = True
    assert sequence_error([bad]).key == "graph.sequence[0][2][3]"


def test_sequence_diagonal() -> None:
    bad = copy.deepcopy(PAIR_GRAPHS[0])
    bad[2][2] = 1
    e = sequence_error([bad])
    assert (e.key, e.expected) == ("graph.sequence[0][2][2]", "0 on the diagonal (no self-links)")


def test_sequence_validated_for_any_kind() -> None:
    bad = copy.deepcopy(PAIR_GRAPHS[0])
    bad[0][1] = 0
    assert sequence_error([bad], kind="complete").key == "graph.sequence[0]"


def test_inconsistent_planner_settings() -> None:
    data = minimal()
    data["planner"] = {"horizon": 5, "dt": 0.1, "replan_period": 1.0}
    e = error_of(data)
    assert e.key == "planner"
    assert e.expected == (
        "settings that work together "
        "(replan_period must not exceed horizon * dt (the plan would run out))"
    )
    assert type(e.__cause__).__name__ == "ConfigurationError"
    data["planner"] = {"horizon": 1}
    assert "horizon must be an integer >= 2" in error_of(data).expected


def test_errors_name_the_file(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        'name = "x"\nduration = 5\n[planner]\nhorizon = 30.5\n'
        "[[drones]]\nstart = [0, 0, 0]\ngoal = [1, 0, 0]\n",
    )
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: planner.horizon: expected an integer, got 30.5"


# --- overrides ----------------------------------------------------------------------------------
