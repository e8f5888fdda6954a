"""The flight area's types, geometry and `[world]` table (planner/world.py,
planner/scenarios/world.py): errors that name the key, starts, goals and waypoints outside the
area refused, the defaults, overrides, and the support functions the planner's half-spaces rest
on."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scenario_factory import error_of, minimal

from gcs.cli.main import main
from planner.exceptions import ConfigurationError
from planner.scenarios.scenario import parse_scenario
from planner.world import BoxObstacle, CylinderObstacle, World, convex_polygon

SQUARE = [[-1.0, -1.0], [3.0, -1.0], [3.0, 3.0], [-1.0, 3.0]]


def with_world(world: dict[str, Any], size: int = 2) -> dict[str, Any]:
    data = minimal(size)
    data["world"] = world
    return data


def test_defaults_floor_half_a_metre_above_the_ground() -> None:
    assert parse_scenario(minimal()).planner.world == World(floor=-1.5)
    data = minimal()
    for drone in data["drones"]:  # a fleet file's z = 0 is the ground
        drone["start"][2] = drone["goal"][2] = 2.0
    assert parse_scenario(data, ground=0.0).planner.world == World(floor=0.5)
    assert error_of(minimal(), ground=0.0).key == "drones[0].start"


def test_every_key() -> None:
    world = parse_scenario(with_world({
        "floor": -0.5, "ceiling": 3.0, "fence": SQUARE, "max_speed_horizontal": 2.0,
        "max_speed_up": 1.0, "max_speed_down": 0.5, "obstacle_margin": 0.2,
        "obstacles": [
            {"kind": "box", "min": [0.4, 0.9, -1.0], "max": [0.6, 1.1, 1.0]},
            {"kind": "cylinder", "centre": [2.0, 2.0], "radius": 0.3, "top": 2.0, "margin": 0.1},
        ],
    })).planner.world
    assert (world.floor, world.ceiling) == (-0.5, 3.0)
    assert world.fence == convex_polygon(SQUARE)
    assert (world.max_speed_horizontal, world.max_speed_up, world.max_speed_down) == (2, 1, 0.5)
    box, pole = world.obstacles
    assert isinstance(box, BoxObstacle) and box.margin == 0.2
    assert isinstance(pole, CylinderObstacle) and pole.margin == 0.1
    assert pole.bottom == -math.inf and pole.top == 2.0


def test_a_fence_may_be_a_box_or_go_clockwise() -> None:
    box = parse_scenario(with_world({"fence": {"min": [-1, -1], "max": [3, 3]}})).planner.world
    clockwise = parse_scenario(with_world({"fence": SQUARE[::-1]})).planner.world
    assert box.fence == clockwise.fence == convex_polygon(SQUARE)


@pytest.mark.parametrize(
    ("world", "key", "expected"),
    [
        ({"florr": 0.0}, "world.florr", "did you mean 'world.floor'?"),
        ({"floor": "low"}, "world.floor", "a number"),
        ({"floor": 0.5, "ceiling": 0.5}, "world.ceiling", "a ceiling above the floor"),
        ({"fence": [[0, 0], [1, 0]]}, "world.fence", "at least 3 vertices"),
        ({"fence": [[0, 0], [4, 0], [1, 1], [4, 4], [0, 4]]}, "world.fence", "convex"),
        ({"fence": {"min": [3, 3], "max": [-1, -1]}}, "world.fence", "min is below its max"),
        ({"fence": [[0, 0], [1, 0], [1]]}, "world.fence[2]", "[x, y]"),
        ({"max_speed_up": 0.0}, "world.max_speed_up", "> 0"),
        ({"obstacles": [{"kind": "cone"}]}, "world.obstacles[0].kind", '"box" | "cylinder"'),
        ({"obstacles": [{"kind": "box", "min": [0, 0, 0]}]}, "world.obstacles[0].max",
         "(required)"),
        ({"obstacles": [{"kind": "box", "min": [0, 0, 0], "max": [1, 0, 1]}]},
         "world.obstacles[0].max", "above min"),
        ({"obstacles": [{"kind": "cylinder", "centre": [5, 5], "radius": -1}]},
         "world.obstacles[0].radius", "> 0"),
        ({"obstacles": [{"kind": "cylinder", "centre": [5, 5], "radius": 1, "height": 2}]},
         "world.obstacles[0].height", "a known key"),
        ({"obstacles": [{"kind": "cylinder", "centre": [5, 5], "radius": 1, "margin": -0.1}]},
         "world.obstacles[0].margin", ">= 0"),
    ],
)
def test_errors_name_the_key(world: dict[str, Any], key: str, expected: str) -> None:
    error = error_of(with_world(world))
    assert error.key == key
    assert expected in error.expected


@pytest.mark.parametrize(
    ("world", "key", "why"),
    [
        ({"floor": 0.5}, "drones[0].start", "at or above the floor (z >= 0.5 m; z = 0)"),
        ({"ceiling": -0.5}, "drones[0].start", "at or below the ceiling"),
        ({"fence": {"min": [-1, -1], "max": [0.5, 3]}}, "drones[1].start", "inside the fence"),
        ({"obstacles": [{"kind": "cylinder", "centre": [1.0, 2.0], "radius": 0.1}]},
         "drones[1].goal", "outside world.obstacles[0] grown by its margin 0.3 m"),
    ],
)
def test_points_outside_the_area_are_refused_naming_the_key(
    world: dict[str, Any], key: str, why: str
) -> None:
    error = error_of(with_world(world))
    assert error.key == key
    assert why in error.expected


def test_a_waypoint_inside_an_obstacle_is_refused() -> None:
    data = with_world({"obstacles": [{"kind": "box", "min": [0.4, 0.4, -1], "max": [0.6, 0.6, 1]}]})
    data["drones"][0]["waypoints"] = [[0.5, 0.5, 0.0]]
    assert error_of(data).key == "drones[0].waypoints[0]"


def test_the_cli_exits_2_naming_the_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "s.toml"
    path.write_text(
        'name = "x"\nduration = 1.0\n[world]\nfloor = 0.5\n'
        "[[drones]]\nstart = [0.0, 0.0, 1.0]\ngoal = [1.0, 0.0, 0.2]\n", encoding="utf-8")
    assert main(["plan", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "drones[0].goal" in err and "floor" in err


def test_overrides_reach_the_world() -> None:
    scenario = parse_scenario(minimal(), overrides=["world.floor=-0.25", "world.ceiling=4",
                                                    "world.max_speed_horizontal=1.5"])
    world = scenario.planner.world
    assert (world.floor, world.ceiling, world.max_speed_horizontal) == (-0.25, 4.0, 1.5)
    error = error_of(minimal(), overrides=["world.floor=1.0"])
    assert error.path == "<override>" or error.key == "drones[0].start"


def test_shrunk_keeps_a_margin_everywhere() -> None:
    world = World(floor=0.0, ceiling=4.0, fence=convex_polygon(SQUARE),
                  obstacles=(CylinderObstacle((1.0, 1.0), 0.2, margin=0.1),))
    small = world.shrunk(0.1)
    assert (small.floor, small.ceiling) == (0.1, 3.9)
    assert small.fence == convex_polygon([[-0.9, -0.9], [2.9, -0.9], [2.9, 2.9], [-0.9, 2.9]])
    assert small.obstacles[0].margin == pytest.approx(0.2)
    with pytest.raises(ConfigurationError, match="too small"):
        World(fence=world.fence).shrunk(2.5)
    with pytest.raises(ConfigurationError, match="too close"):
        World(floor=0.0, ceiling=4.0).shrunk(2.5)


def test_round_trip_of_the_wire_dict() -> None:
    world = World(floor=0.0, ceiling=4.0, fence=convex_polygon(SQUARE), max_speed_up=1.0,
                  obstacles=(CylinderObstacle((1.0, 1.0), 0.2, bottom=0.0, margin=0.1),
                             BoxObstacle((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), 0.2)))
    assert World.from_dict(world.to_dict()) == world
    assert World.from_dict({}) == World()


unit = st.lists(st.floats(-1, 1), min_size=3, max_size=3).map(np.array).filter(
    lambda n: np.linalg.norm(n) > 1e-3).map(lambda n: n / np.linalg.norm(n))
OBSTACLES = [BoxObstacle((-0.2, 0.1, 0.0), (0.3, 0.4, 2.0), 0.1),
             CylinderObstacle((0.5, -0.5), 0.3, 0.0, 3.0, 0.2),
             CylinderObstacle((0.0, 0.0), 0.1)]  # unbounded above and below


@settings(max_examples=200, deadline=None)
@given(unit, st.lists(st.floats(-3, 3), min_size=3, max_size=3), st.sampled_from([0, 1, 2]))
# a fresh-clone run's: on the cylinder's axis, 1e-306 below its bottom (a zero `outward`)
@example(np.array([0.0, 0.0, 1.0]), [0.5, -0.5, -3.426697414200582e-306], 1)
def test_support_half_spaces_exclude_the_obstacle(n: np.ndarray, point: list[float],
                                                  which: int) -> None:
    """n'x - h(n) is at most x's distance from the obstacle (so n'x >= h(n) + margin keeps the
    margin), and outward points away from it."""
    ob = OBSTACLES[which]
    x = np.array(point)
    assert float(n @ x - ob.support(n)) <= float(ob.distance(x)) + 1e-9
    d = ob.outward(x)
    assert np.linalg.norm(d) > 0
    step = x + 1e-3 * d / np.linalg.norm(d)
    assert float(ob.distance(step)) >= float(ob.distance(x)) - 1e-9
