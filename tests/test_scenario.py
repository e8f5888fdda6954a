"""The scenario TOML format: every error names the file, the key and what was expected."""

from __future__ import annotations

import copy
import logging
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.config import GraphConfig, NetworkConfig, PlannerConfig
from planner.exceptions import ConfigurationError, ScenarioError
from planner.scenario import (
    PLANNER_KEYS,
    Scenario,
    apply_overrides,
    load_scenario,
    parse_scenario,
)

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "config" / "scenarios").glob("*.toml"))
SEED_STARTS = [(0, 0.5, 0), (0.2, 0.9, 0), (1, 0.3, 0), (0, 0, 0), (0, 0, 1)]
SEED_GOALS = [(1, 1.4, 0), (0.6, 0.4, 0), (0, 0.9, 0), (0, 0, 1), (0, 0, 0)]

PAIR_GRAPHS = [
    [[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]],
    [[0, 0, 1, 0], [0, 0, 0, 1], [1, 0, 0, 0], [0, 1, 0, 0]],
]


def minimal(size: int = 2) -> dict[str, Any]:
    """A valid scenario of `size` drones 1 m apart along x."""
    return {
        "name": "test",
        "duration": 5.0,
        "drones": [
            {"start": [float(i), 0.0, 0.0], "goal": [float(i), 2.0, 0.0]} for i in range(size)
        ],
    }


def error_of(data: dict[str, Any], source: str = "scn.toml", **kwargs: Any) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, source=source, **kwargs)
    return info.value


def write(tmp_path: Path, text: str, name: str = "bad.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# --- shipped scenarios --------------------------------------------------------------------------


def test_scenarios_are_shipped() -> None:
    names = {p.stem for p in SCENARIOS}
    assert {
        "seed_custom",
        "seed_no_comm",
        "seed_sequence",
        "circle8_swap",
        "sphere24_swap",
        "seed_close_start",
    } <= names


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_shipped_scenario_loads(path: Path) -> None:
    scenario = load_scenario(path)
    assert scenario.source == str(path)
    assert scenario.size >= 1
    assert scenario.starts().shape == (scenario.size, 3)
    assert scenario.goals().shape == (scenario.size, 3)
    assert scenario.duration > 0
    if path.stem != "seed_close_start":
        assert scenario.warnings == ()


def test_seed_custom_is_the_seed() -> None:
    scenario = load_scenario(ROOT / "config/scenarios/seed_custom.toml")
    np.testing.assert_array_equal(scenario.starts(), SEED_STARTS)
    np.testing.assert_array_equal(scenario.goals(), SEED_GOALS)
    assert scenario.duration == 10.0
    assert scenario.graph.kind == "complete"
    assert scenario.planner == PlannerConfig()  # every value spelled out is the seed's
    # ... and spelled out it is: the [planner] table holds every seed value.
    data = tomllib.loads((ROOT / "config/scenarios/seed_custom.toml").read_text())
    seed_keys = {"horizon", "dt", "replan_period", "min_separation", "max_acc", "rho"}
    seed_keys |= {"max_iterations", "q_position", "q_velocity", "r_acceleration"}
    assert set(data["planner"]) == seed_keys


def test_seed_no_comm_differs_only_in_graph() -> None:
    custom = load_scenario(ROOT / "config/scenarios/seed_custom.toml")
    no_comm = load_scenario(ROOT / "config/scenarios/seed_no_comm.toml")
    assert no_comm.graph.kind == "none"
    assert no_comm.planner == custom.planner
    np.testing.assert_array_equal(no_comm.starts(), custom.starts())
    np.testing.assert_array_equal(no_comm.goals(), custom.goals())


def test_seed_sequence_graphs() -> None:
    scenario = load_scenario(ROOT / "config/scenarios/seed_sequence.toml")
    assert scenario.graph.kind == "sequence"
    assert scenario.graph.update_every == 1
    assert len(scenario.graph.sequence) == 2
    for got, want in zip(scenario.graph.sequence, PAIR_GRAPHS):
        assert got.dtype == np.bool_
        np.testing.assert_array_equal(got, np.array(want, dtype=bool))
    starts = scenario.starts()
    for i in range(4):
        for j in range(i + 1, 4):
            assert np.linalg.norm(starts[i] - starts[j]) >= 0.6


@pytest.mark.parametrize(
    ("stem", "size", "min_gap"),
    [("circle8_swap", 8, 0.6), ("sphere24_swap", 24, 0.8)],
)
def test_antipodal_swaps(stem: str, size: int, min_gap: float) -> None:
    scenario = load_scenario(ROOT / f"config/scenarios/{stem}.toml")
    assert scenario.size == size
    starts, goals = scenario.starts(), scenario.goals()
    midpoints = (starts + goals) / 2  # every drone flies through the same centre
    np.testing.assert_allclose(midpoints, np.broadcast_to(midpoints[0], midpoints.shape), atol=2e-3)
    gaps = np.linalg.norm(starts[:, None] - starts[None], axis=2) + 1e9 * np.eye(size)
    assert gaps.min() >= min_gap


def test_close_start_warns(caplog: pytest.LogCaptureFixture) -> None:
    path = ROOT / "config/scenarios/seed_close_start.toml"
    with caplog.at_level(logging.WARNING, logger="planner.scenario"):
        scenario = load_scenario(path)
    assert scenario.size == 4
    assert scenario.planner.min_separation == 0.5
    assert scenario.warnings == (
        f"{path}: drones 0 and 1 start 0.447 m apart, closer than planner.min_separation = 0.5 m",
    )
    assert scenario.warnings[0] in caplog.text


# --- values -------------------------------------------------------------------------------------


def test_defaults() -> None:
    scenario = parse_scenario(minimal())
    assert scenario.name == "test"
    assert scenario.description == ""
    assert scenario.planner == PlannerConfig()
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
    with caplog.at_level(logging.WARNING, logger="planner.scenario"):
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
        ("graph.update_every", 1.0, "an integer"),
        ("graph.update_every", 0, "an integer >= 1 (replans per graph)"),
        ("graph.range", 0, "a number > 0"),
        ("graph.range", -1.5, "a number > 0"),
        ("graph.range", False, "a number > 0"),
        ("duration", 0, "a number > 0"),
        ("duration", "10", "a number > 0"),
        ("duration", math.inf, "a finite number"),
        ("goal_tolerance", -0.1, "a number > 0"),
        ("waypoint_period", 0.0, "a number > 0"),
        ("name", 3, "a string"),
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


VECTOR = "a list of 3 finite numbers [x, y, z] in [m]"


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
    assert (e.key, e.expected) == (
        "drones[1].start",
        "a start position [x, y, z] in [m] (required)",
    )
    assert (
        str(e) == "scn.toml: drones[1].start: expected a start position [x, y, z] in [m] (required)"
    )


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
        assert (e.key, e.expected) == ("drones", "this key (it is required)")
    else:
        data["drones"] = drones
        e = error_of(data)
        assert (e.key, e.expected) == ("drones", "at least one [[drones]] table")


def test_drone_not_a_table() -> None:
    data = minimal()
    data["drones"][1] = [0, 0, 0]
    e = error_of(data)
    assert (e.key, e.expected) == ("drones[1]", "a table")


@pytest.mark.parametrize("key", ["name", "duration"])
def test_required_top_level(key: str) -> None:
    data = minimal()
    del data[key]
    e = error_of(data)
    assert (e.key, e.expected) == (key, "this key (it is required)")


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


def test_overrides() -> None:
    path = ROOT / "config/scenarios/seed_custom.toml"
    scenario = load_scenario(
        path,
        overrides=[
            "graph.kind=none",
            "planner.max_iterations=10",
            "duration=5",
            "planner.model = euler",
            'name="renamed"',
            "drones[4].goal=[0, 0, 2]",
            "goal_tolerance=0.1",
        ],
    )
    assert scenario.graph.kind == "none"
    assert scenario.planner.max_iterations == 10
    assert scenario.planner.model == "euler"
    assert scenario.duration == 5.0
    assert scenario.name == "renamed"
    assert scenario.goal_tolerance == 0.1
    np.testing.assert_array_equal(scenario.drones[4].goal, [0, 0, 2])
    assert scenario.source == str(path)


def test_override_adds_a_section() -> None:
    data = minimal(4)
    scenario = parse_scenario(
        data,
        overrides=[
            "graph.kind=sequence",
            f"graph.sequence={PAIR_GRAPHS}",
            "planner.dt=0.05",
            "waypoint_period=1.5",
        ],
    )
    assert scenario.graph.kind == "sequence"
    assert len(scenario.graph.sequence) == 2
    assert scenario.planner.dt == 0.05
    assert scenario.waypoint_period == 1.5
    assert "graph" not in data  # the caller's dict is untouched


def test_apply_overrides_copies() -> None:
    data = minimal()
    result = apply_overrides(data, ["planner.horizon=20", "drones[0].start=[1, 1, 1]"], "x.toml")
    assert result["planner"] == {"horizon": 20}
    assert result["drones"][0]["start"] == [1, 1, 1]
    assert data["drones"][0]["start"] == [0.0, 0.0, 0.0]
    assert "planner" not in data


@pytest.mark.parametrize(
    ("override", "key", "expected_start"),
    [
        ("planner.horizn=20", "planner.horizn", "a known key (did you mean 'planner.horizon'?"),
        ("grph.kind=none", "grph.kind", "a known key (did you mean 'graph'?"),
        ("graph.knd=none", "graph.knd", "a known key (did you mean 'graph.kind'?"),
        ("drones[0].gol=[0,0,0]", "drones[0].gol", "a known key (did you mean 'drones[0].goal'?"),
        ("drones[7].goal=[0,0,0]", "drones[7].goal", "a drone index below 2"),
        ("drones.goal=[0,0,0]", "drones.goal", "drones[<index>].<key>"),
        ("planner=3", "planner", "planner.<key> with <key> one of horizon, dt"),
        ("planner.horizon.x=3", "planner.horizon.x", "planner.<key> with <key> one of"),
        ("duration.x=3", "duration.x", "duration is a plain value, not a table"),
        ("no-equals-sign", "no-equals-sign", "KEY=VALUE, e.g. planner.horizon=20"),
        ("=3", "=3", "KEY=VALUE"),
        ("planner..dt=3", "planner..dt", "a dotted key such as planner.horizon"),
    ],
)
def test_bad_override_key(override: str, key: str, expected_start: str) -> None:
    e = error_of(minimal(), overrides=[override])
    assert (e.path, e.key) == ("<override>", key)
    assert e.expected.startswith(expected_start)


@pytest.mark.parametrize(
    ("override", "key", "expected"),
    [
        ("planner.horizon=30.5", "planner.horizon", "an integer"),
        ("planner.max_iterations=ten", "planner.max_iterations", "an integer"),
        ("graph.kind=star", "graph.kind", 'one of "complete" | "none" | "sequence" | "range"'),
        ("graph.range=-1", "graph.range", "a number > 0"),
        ("duration=true", "duration", "a number > 0"),
        ("drones[1].goal=[1, 2]", "drones[1].goal", VECTOR),
    ],
)
def test_bad_override_value(override: str, key: str, expected: str) -> None:
    e = error_of(minimal(), overrides=[override])
    assert (e.path, e.key, e.expected) == ("<override>", key, expected)
    assert str(e).startswith(f"<override>: {key}: expected {expected}, got ")
    assert isinstance(e.__cause__, ScenarioError)


def test_file_error_not_blamed_on_override() -> None:
    data = minimal()
    data["planner"] = {"horizon": 30.5}
    e = error_of(data, overrides=["planner.dt=0.1"])
    assert (e.path, e.key) == ("scn.toml", "planner.horizon")


def test_override_values_are_toml_or_bare_strings() -> None:
    result = apply_overrides(
        minimal(),
        [
            "name=bare words",
            'description="quoted"',
            "duration=3",
            "goal_tolerance=1e-2",
            "planner.model=euler",
            "drones[0].waypoints=[[1, 2, 3]]",
        ],
        "x",
    )
    assert result["name"] == "bare words"
    assert result["description"] == "quoted"
    assert result["duration"] == 3 and isinstance(result["duration"], int)
    assert result["goal_tolerance"] == 0.01
    assert result["planner"]["model"] == "euler"
    assert result["drones"][0]["waypoints"] == [[1, 2, 3]]


# --- network ------------------------------------------------------------------------------------


def test_network_table() -> None:
    data = minimal()
    data["network"] = {"loss": 0.25, "seed": 7}
    assert parse_scenario(data).network == NetworkConfig(loss=0.25, seed=7)
    data["network"] = {"loss": 1}  # an int is fine; 1 loses every message
    assert parse_scenario(data).network == NetworkConfig(loss=1.0, seed=0)


def test_network_overrides() -> None:
    scenario = parse_scenario(minimal(), overrides=["network.loss=0.1", "network.seed=3"])
    assert scenario.network == NetworkConfig(loss=0.1, seed=3)


LOSS = "a finite number >= 0 and <= 1"


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (-0.1, LOSS),
        (1.5, LOSS),
        (float("nan"), LOSS),
        (float("inf"), LOSS),
        ("lots", LOSS),
        (True, LOSS),
    ],
)
def test_bad_network_loss_in_file(value: Any, expected: str) -> None:
    data = minimal()
    data["network"] = {"loss": value}
    e = error_of(data)
    assert (e.path, e.key, e.expected) == ("scn.toml", "network.loss", expected)


@pytest.mark.parametrize("value", ["-0.1", "1.01", "nan", "inf", "lots", "true", "[0.1]"])
def test_bad_network_loss_override(value: str) -> None:
    e = error_of(minimal(), overrides=[f"network.loss={value}"])
    assert (e.path, e.key, e.expected) == ("<override>", "network.loss", LOSS)
    assert str(e).startswith(f"<override>: network.loss: expected {LOSS}, got ")


@pytest.mark.parametrize(
    ("network", "key", "expected_start"),
    [
        ({"seed": 0.5}, "network.seed", "an integer"),
        ({"seed": True}, "network.seed", "an integer"),
        ({"los": 0.1}, "network.los", "a known key (did you mean 'network.loss'?"),
        (0.1, "network", "a table"),
    ],
)
def test_bad_network_table(network: Any, key: str, expected_start: str) -> None:
    data = minimal()
    data["network"] = network
    e = error_of(data)
    assert (e.path, e.key) == ("scn.toml", key)
    assert e.expected.startswith(expected_start)


def test_bad_network_override_key() -> None:
    e = error_of(minimal(), overrides=["network.lost=0.1"])
    assert (e.path, e.key) == ("<override>", "network.lost")
    assert e.expected.startswith("a known key (did you mean 'network.loss'?")


@pytest.mark.parametrize("loss", [-1e-9, 1.0 + 1e-9, float("nan")])
def test_network_config_refuses_a_loss_outside_0_1(loss: float) -> None:
    with pytest.raises(ConfigurationError, match=r"loss must be a probability in \[0, 1\]"):
        NetworkConfig(loss=loss)


# --- round trip ---------------------------------------------------------------------------------


def toml_value(value: Any) -> str:
    """The tiny TOML writer the round trip needs: numbers, strings, bools, nested lists."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        escaped = "".join(
            f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F or c in '"\\' else c
            for c in value
        )
        return '"' + escaped + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(type(value))


def to_toml(data: dict[str, Any]) -> str:
    lines = [f"{k} = {toml_value(v)}" for k, v in data.items() if not isinstance(v, (dict, list))]
    for section in ("planner", "graph", "network"):
        if section in data:
            lines.append(f"[{section}]")
            lines += [f"{k} = {toml_value(v)}" for k, v in data[section].items()]
    for drone in data["drones"]:
        lines.append("[[drones]]")
        lines += [f"{k} = {toml_value(v)}" for k, v in drone.items()]
    return "\n".join(lines) + "\n"


coordinate = st.floats(-100, 100, allow_nan=False, allow_infinity=False)
point = st.lists(coordinate, min_size=3, max_size=3)
positive = st.floats(1e-3, 1e3, allow_nan=False, allow_infinity=False)


@st.composite
def scenario_dicts(draw: st.DrawFn) -> dict[str, Any]:
    size = draw(st.integers(1, 6))
    drones = []
    for _ in range(size):
        drone: dict[str, Any] = {"start": draw(point)}
        waypoints = draw(st.lists(point, max_size=3))
        if waypoints:
            drone["waypoints"] = waypoints
        if not waypoints or draw(st.booleans()):
            drone["goal"] = draw(point)
        drones.append(drone)
    horizon = draw(st.integers(2, 60))
    dt = draw(st.floats(0.01, 0.5))
    planner: dict[str, Any] = {
        "horizon": horizon,
        "dt": dt,
        "replan_period": draw(st.floats(0.01, 1.0)) * horizon * dt,
        "min_separation": draw(st.floats(0, 1)),
        "max_acc": draw(positive),
        "rho": draw(positive),
        "max_iterations": draw(st.integers(1, 500)),
        "model": draw(st.sampled_from(["zoh", "euler"])),
        "commands": draw(st.sampled_from(["prediction", "coordination"])),
        "tilt": draw(st.floats(-1, 1)),
    }
    kind = draw(st.sampled_from(["complete", "none", "sequence", "range"]))
    graph: dict[str, Any] = {"kind": kind, "update_every": draw(st.integers(1, 5))}
    if kind == "range":
        graph["range"] = draw(positive)
    if kind == "sequence":
        matrices = []
        for _ in range(draw(st.integers(1, 3))):
            upper = draw(st.lists(st.booleans(), min_size=size * size, max_size=size * size))
            m = np.triu(np.array(upper).reshape(size, size), k=1)
            matrices.append((m | m.T).astype(int).tolist())
        graph["sequence"] = matrices
    data: dict[str, Any] = {
        "name": draw(st.text("abcxyz-_ 0123", min_size=1, max_size=12).filter(str.strip)),
        "description": draw(st.text(max_size=30)),
        "duration": draw(positive),
        "goal_tolerance": draw(positive),
        "planner": planner,
        "graph": graph,
        "drones": drones,
    }
    if draw(st.booleans()):
        data["waypoint_period"] = draw(positive)
    if draw(st.booleans()):
        data["network"] = {"loss": draw(st.floats(0, 1)), "seed": draw(st.integers(0, 2**31))}
    return data


@settings(max_examples=60, deadline=None)
@given(scenario_dicts())
def test_round_trip(data: dict[str, Any]) -> None:
    text = to_toml(data)
    scenario = parse_scenario(tomllib.loads(text), source="rt.toml")
    assert isinstance(scenario, Scenario)
    assert scenario.name == data["name"]
    assert scenario.description == data["description"]
    assert scenario.duration == data["duration"]
    assert scenario.goal_tolerance == data["goal_tolerance"]
    assert scenario.waypoint_period == data.get("waypoint_period")
    assert scenario.network == NetworkConfig(**data.get("network", {}))
    for key, value in data["planner"].items():
        assert getattr(scenario.planner, key) == value
    assert scenario.graph.kind == data["graph"]["kind"]
    assert scenario.graph.update_every == data["graph"]["update_every"]
    if "range" in data["graph"]:
        assert scenario.graph.range == data["graph"]["range"]
    for got, want in zip(scenario.graph.sequence, data["graph"].get("sequence", []), strict=True):
        np.testing.assert_array_equal(got, np.array(want, dtype=bool))
    assert scenario.size == len(data["drones"])
    for spec, drone in zip(scenario.drones, data["drones"]):
        np.testing.assert_array_equal(spec.start, drone["start"])
        waypoints = drone.get("waypoints", [])
        if "goal" in drone:
            np.testing.assert_array_equal(spec.goal, drone["goal"])
            np.testing.assert_array_equal(
                spec.waypoints.reshape(-1, 3), np.reshape(waypoints, (-1, 3))
            )
        else:
            np.testing.assert_array_equal(spec.goal, waypoints[-1])
            np.testing.assert_array_equal(spec.waypoints, np.reshape(waypoints[:-1], (-1, 3)))
    delta = data["planner"]["min_separation"]
    starts = np.array([d["start"] for d in data["drones"]])
    close = sum(
        np.linalg.norm(starts[i] - starts[j]) < delta
        for i in range(len(starts))
        for j in range(i + 1, len(starts))
    )
    assert sum("start" in w and "goals" not in w for w in scenario.warnings) == close
