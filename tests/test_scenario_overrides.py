"""Scenario --set overrides, the [network] table, and the format's round trip."""

from __future__ import annotations

import tomllib
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenario_factory import (
    PAIR_GRAPHS,
    ROOT,
    VECTOR,
    error_of,
    minimal,
)

from planner.config import NetworkConfig
from planner.exceptions import ConfigurationError, ScenarioError
from planner.scenarios.scenario import (
    Scenario,
    apply_overrides,
    load_scenario,
    parse_scenario,
)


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
    for section in ("planner", "graph", "network", "world"):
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
        "world": {"floor": -101.0},  # below every point (the default floor is z = -1.5)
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
