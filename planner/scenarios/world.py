"""The `[world]` table of scenario and fleet files into a `planner.world.World`, and the check
that every start, goal and waypoint lies in it.

    [world]                         # every key optional; fleet frame (x north, y east, z up)
    floor = 0.5                     # [m] lowest z of any plan (default: 0.5 m above the
                                    # ground: z = 0.5 in a fleet file, -1.5 in a scenario,
                                    # whose origin `sim` flies 2 m above its ground)
    ceiling = 10.0                  # [m] highest z
    fence = [[-5, -5], [5, -5], [5, 5], [-5, 5]]   # [m] a convex polygon in x-y, in order
    # fence = { min = [-5, -5], max = [5, 5] }     # or a box
    max_speed_horizontal = 2.0      # [m/s] |v_xy| (PX4 MPC_XY_VEL_MAX, ArduPilot WPNAV_SPEED)
    max_speed_up = 1.0              # [m/s] climb (MPC_Z_VEL_MAX_UP, WPNAV_SPEED_UP)
    max_speed_down = 0.7            # [m/s] descent (MPC_Z_VEL_MAX_DN, WPNAV_SPEED_DN)
    obstacle_margin = 0.3           # [m] default distance from an obstacle's surface

    [[world.obstacles]]
    kind = "box"                    # axis-aligned
    min = [1.0, -0.5, -2.0]         # [m] corners
    max = [1.5, 0.5, 3.0]
    margin = 0.3                    # [m] optional (default obstacle_margin)

    [[world.obstacles]]
    kind = "cylinder"               # vertical
    centre = [3.0, 1.0]             # [m] its axis
    radius = 0.4                    # [m]
    bottom = -2.0                   # [m] optional (default: unbounded below)
    top = 4.0                       # [m] optional (default: unbounded above)

Errors name the key (`world.fence`, `world.obstacles[1].radius`); a start, goal or waypoint
outside the area or within an obstacle's margin is refused naming the drone's key
(`drones[2].goal`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from planner.exceptions import ConfigurationError
from planner.scenarios.toml_tables import TableParser
from planner.world import (
    DEFAULT_FLOOR_HEIGHT,
    DEFAULT_OBSTACLE_MARGIN,
    BoxObstacle,
    CylinderObstacle,
    StaticObstacle,
    World,
)

WORLD_KEYS = ("floor", "ceiling", "fence", "max_speed_horizontal", "max_speed_up",
              "max_speed_down", "obstacle_margin", "obstacles")
BOX_KEYS = ("kind", "min", "max", "margin")
CYLINDER_KEYS = ("kind", "centre", "radius", "bottom", "top", "margin")


def parse_world(parser: TableParser, table: Mapping[str, Any], ground: float) -> World:
    """The world of a `[world]` table; `ground` [m] is the ground's z in the file's frame (the
    default floor is DEFAULT_FLOOR_HEIGHT above it). Errors through `parser.error`."""
    parser.check_keys(table, WORLD_KEYS, "world.")
    values: dict[str, Any] = {"floor": parser.number(
        table.get("floor", ground + DEFAULT_FLOOR_HEIGHT), "world.floor")}
    if "ceiling" in table:
        values["ceiling"] = parser.number(table["ceiling"], "world.ceiling")
        if values["ceiling"] <= values["floor"]:
            raise parser.error("world.ceiling", f"a ceiling above the floor "
                               f"({values['floor']:g} m)", table["ceiling"])
    for key in ("max_speed_horizontal", "max_speed_up", "max_speed_down"):
        if key in table:
            values[key] = parser.number(table[key], "world." + key, positive=True)
    if "fence" in table:
        values["fence"] = _fence(parser, table["fence"])
    margin = parser.bounded(table.get("obstacle_margin", DEFAULT_OBSTACLE_MARGIN),
                            "world.obstacle_margin", 0.0)
    raw = table.get("obstacles", [])
    if not isinstance(raw, list):
        raise parser.error("world.obstacles", "a list of [[world.obstacles]] tables", raw)
    values["obstacles"] = tuple(_obstacle(parser, item, f"world.obstacles[{k}]", margin)
                                for k, item in enumerate(raw))
    try:
        return World(**values)
    except ConfigurationError as e:  # pragma: no cover - the checks above come first
        raise parser.error("world", f"settings that work together ({e})") from e


def _fence(parser: TableParser, value: Any) -> tuple[tuple[float, float], ...]:
    key = "world.fence"
    expected = ("a convex polygon [[x, y], ...] of at least 3 vertices in order, or "
                "{ min = [x, y], max = [x, y] } [m]")
    if isinstance(value, Mapping):
        parser.check_keys(value, ("min", "max"), key + ".")
        lo = _pair(parser, value.get("min"), key + ".min")
        hi = _pair(parser, value.get("max"), key + ".max")
        if not (lo[0] < hi[0] and lo[1] < hi[1]):
            raise parser.error(key, "a box whose min is below its max in x and y", value)
        points: Sequence[tuple[float, float]] = [lo, (hi[0], lo[1]), hi, (lo[0], hi[1])]
    elif isinstance(value, list) and len(value) >= 3:
        points = [_pair(parser, p, f"{key}[{k}]") for k, p in enumerate(value)]
    else:
        raise parser.error(key, expected, value)
    from planner.world import convex_polygon

    try:
        return convex_polygon(points)
    except ConfigurationError as e:
        raise parser.error(key, f"{expected} ({e})", value) from e


def _pair(parser: TableParser, value: Any, key: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise parser.error(key, "a list of 2 finite numbers [x, y] in [m]", value)
    x, y = (parser.number(v, key) for v in value)
    return (x, y)


def _obstacle(parser: TableParser, value: Any, key: str, margin: float) -> StaticObstacle:
    table = parser.table(value, key)
    kind = parser.choice(table.get("kind"), key + ".kind", ("box", "cylinder"))
    keys = BOX_KEYS if kind == "box" else CYLINDER_KEYS
    parser.check_keys(table, keys, key + ".")
    margin = parser.bounded(table.get("margin", margin), key + ".margin", 0.0)
    if kind == "box":
        for corner in ("min", "max"):
            if corner not in table:
                raise parser.error(f"{key}.{corner}", "a corner [x, y, z] in [m] (required)")
        lo = tuple(float(v) for v in parser.vector(table["min"], key + ".min"))
        hi = tuple(float(v) for v in parser.vector(table["max"], key + ".max"))
        if not all(a < b for a, b in zip(lo, hi)):
            raise parser.error(key + ".max", f"a corner above min {list(lo)} on every axis",
                               table["max"])
        return BoxObstacle(lo, hi, margin)  # type: ignore[arg-type]
    if "centre" not in table:
        raise parser.error(key + ".centre", "the axis [x, y] in [m] (required)")
    centre = _pair(parser, table["centre"], key + ".centre")
    if "radius" not in table:
        raise parser.error(key + ".radius", "a radius > 0 in [m] (required)")
    radius = parser.number(table["radius"], key + ".radius", positive=True)
    bottom = parser.number(table["bottom"], key + ".bottom") if "bottom" in table \
        else -math.inf
    top = parser.number(table["top"], key + ".top") if "top" in table else math.inf
    if not bottom < top:
        raise parser.error(key + ".top", f"a top above the bottom ({bottom:g} m)", top)
    return CylinderObstacle(centre, radius, bottom, top, margin)


def check_points(
    parser: TableParser, world: World,
    points: Sequence[tuple[str, npt.ArrayLike]],
) -> None:
    """Refuse any (key, point) that lies outside the area or within an obstacle's margin,
    naming its key (e.g. "drones[1].waypoints[0]")."""
    for key, point in points:
        why = world.refusal(np.asarray(point, float))
        if why is not None:
            raise parser.error(key, why, np.asarray(point, float).tolist())
