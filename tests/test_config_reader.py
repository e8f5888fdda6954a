"""The one configuration reader on a schema of its own: a table is a typed field, and a table
holding an array of tables (the shape of a [world] with obstacles) gets the same messages,
hints and overrides as the scenario's, with no code of its own."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import pytest
from annotated_types import Ge, Interval, MinLen

from planner.config import Expect, Positive
from planner.exceptions import ConfigurationError, ScenarioError
from planner.scenarios import reader


@dataclass(frozen=True, kw_only=True)
class Cylinder:
    centre: Annotated[tuple[float, float], Expect("[x, y] in [m]")]
    radius: Positive
    margin: Annotated[float, Ge(0)] = 0.0


@dataclass(frozen=True, kw_only=True)
class World:
    floor: float = 0.0
    ceiling: Positive = 10.0
    fence: Literal["box", "polygon"] = "box"
    cylinders: tuple[Cylinder, ...] = ()

    def __post_init__(self) -> None:
        if self.ceiling <= self.floor:
            raise ConfigurationError("ceiling must be above floor")


@dataclass(frozen=True, kw_only=True)
class File:
    name: str
    loss: Annotated[float, Interval(ge=0, le=1)] = 0.0
    world: World = field(default_factory=World)
    drones: Annotated[tuple[Cylinder, ...], MinLen(1)]


DRONE = {"centre": [0, 0], "radius": 1}


def read(data: dict[str, Any], *overrides: str) -> File:
    return reader.load(data, File, lambda typed, _: typed, "w.toml", overrides=overrides)


def error(data: dict[str, Any], *overrides: str) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        read(data, *overrides)
    return info.value


def test_a_nested_table_and_its_array_are_read() -> None:
    data = {"name": "w", "drones": [DRONE], "world": {"cylinders": [DRONE], "ceiling": 3}}
    file = read(data, "world.cylinders[0].margin=0.2", "world.fence=polygon")
    assert file.world == World(
        ceiling=3.0, fence="polygon", cylinders=(Cylinder(centre=(0, 0), radius=1, margin=0.2),)
    )
    assert isinstance(file.world.ceiling, float)


CYLINDERS = "world.cylinders"
WORK_TOGETHER = "settings that work together (ceiling must be above floor)"


@pytest.mark.parametrize(
    ("world", "key", "expected", "got"),
    [
        ({"ceiling": 0}, "world.ceiling", "a number > 0", 0),
        ({"ceiling": math.inf}, "world.ceiling", "a finite number", math.inf),
        ({"floor": "0"}, "world.floor", "a number", "0"),
        ({"fence": "circle"}, "world.fence", 'one of "box" | "polygon"', "circle"),
        (
            {"cylinders": [{"centre": [0, 0]}]},
            f"{CYLINDERS}[0].radius",
            "a number > 0 (required)",
            None,
        ),
        (
            {"cylinders": [{**DRONE, "centre": [0, "1"]}]},
            f"{CYLINDERS}[0].centre",
            "[x, y] in [m]",
            [0, "1"],
        ),
        (
            {"cylinders": [{**DRONE, "margin": -1}]},
            f"{CYLINDERS}[0].margin",
            "a finite number >= 0",
            -1,
        ),
        ({"cylinders": DRONE}, CYLINDERS, "a list of [[cylinders]] tables", DRONE),
        ({"floor": 2, "ceiling": 1}, "world", WORK_TOGETHER, None),
    ],
)
def test_errors_name_key_value_and_expectation(
    world: dict[str, Any], key: str, expected: str, got: Any
) -> None:
    e = error({"name": "w", "drones": [DRONE], "world": world})
    assert (e.path, e.key, e.expected) == ("w.toml", key, expected)
    assert e.got == got


def test_unknown_keys_at_any_depth_get_a_hint() -> None:
    e = error({"name": "w", "drones": [DRONE], "world": {"cylinders": [{**DRONE, "radiuss": 1}]}})
    assert e.key == "world.cylinders[0].radiuss"
    assert e.expected == (
        "a known key (did you mean 'world.cylinders[0].radius'? valid: centre, radius, margin)"
    )
    assert error({"name": "w", "drones": [DRONE], "wrld": {}}).expected.startswith(
        "a known key (did you mean 'world'?"
    )


def test_the_top_level_arrays_and_bounds() -> None:
    assert error({"name": "w", "drones": []}).expected == "at least one [[drones]] table"
    missing = error({"name": "w"})
    assert (missing.key, missing.expected) == ("drones", "at least one [[drones]] table (required)")
    loss = error({"name": "w", "drones": [DRONE], "loss": 2})
    assert (loss.key, loss.expected, loss.got) == ("loss", "a finite number >= 0 and <= 1", 2)


@pytest.mark.parametrize(
    ("override", "key", "expected"),
    [
        ("world.ceiling=-1", "world.ceiling", "a number > 0"),
        ("world.cylinders[0].margin=x", "world.cylinders[0].margin", "a finite number >= 0"),
        ("world.cylinders[1].margin=1", "world.cylinders[1].margin", "a cylinder index below 1"),
        ("world.cylinders.margin=1", "world.cylinders.margin", "world.cylinders[<index>].<key>"),
        ("world.cylinders[0].marg=1", "world.cylinders[0].marg", "a known key (did you mean"),
        ("world=1", "world", "world.<key> with <key> one of floor, ceiling, fence, cylinders"),
    ],
)
def test_overrides_reach_into_nested_arrays(override: str, key: str, expected: str) -> None:
    data = {"name": "w", "drones": [DRONE], "world": {"cylinders": [DRONE]}}
    e = error(data, override)
    assert (e.path, e.key) == ("<override>", key)
    assert e.expected.startswith(expected)
