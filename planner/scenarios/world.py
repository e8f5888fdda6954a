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

The table's types are checked by the one reader (planner/scenarios/reader.py) with the rest of
the file; what no type says (the fence, a polygon or a box; which keys each obstacle kind
takes; corners in order) is checked here, with errors that name the key (`world.fence`,
`world.obstacles[1].radius`). A start, goal or waypoint outside the area or within an
obstacle's margin is refused naming the drone's key (`drones[2].goal`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import numpy as np
import numpy.typing as npt
from annotated_types import Ge

from flightmath.errors import ConfigFileError
from planner.config import Expect, Positive
from planner.exceptions import ConfigurationError
from planner.scenarios.reader import known_key_expected
from planner.world import (
    DEFAULT_FLOOR_HEIGHT,
    DEFAULT_OBSTACLE_MARGIN,
    BoxObstacle,
    CylinderObstacle,
    StaticObstacle,
    World,
    convex_polygon,
)

Fail = Callable[..., ConfigFileError]
"""`fail(key, expected, got=None)`: the file's error, naming its source."""

Corner = Annotated[tuple[float, float, float], Expect("a corner [x, y, z] in [m]")]
Axis = Annotated[tuple[float, float], Expect("a list of 2 finite numbers [x, y] in [m]")]
Margin = Annotated[float, Ge(0.0)]
FENCE = ("a convex polygon [[x, y], ...] of at least 3 vertices in order, or "
         "{ min = [x, y], max = [x, y] } [m]")


@dataclass(frozen=True, kw_only=True)
class ObstacleTable:
    """One [[world.obstacles]] table as written: a box's keys or a cylinder's."""

    kind: Literal["box", "cylinder"]
    min: Corner | None = None
    max: Corner | None = None
    centre: Axis | None = None
    radius: Positive | None = None
    bottom: float | None = None
    top: float | None = None
    margin: Margin | None = None


@dataclass(frozen=True, kw_only=True)
class WorldTable:
    """The [world] table as written (its `fence` is read by hand: a polygon or a box)."""

    floor: float | None = None
    fence: Annotated[Any, Expect(FENCE)] = None
    ceiling: float | None = None
    max_speed_horizontal: Positive | None = None
    max_speed_up: Positive | None = None
    max_speed_down: Positive | None = None
    obstacle_margin: Margin = DEFAULT_OBSTACLE_MARGIN
    obstacles: tuple[ObstacleTable, ...] = ()


KIND_KEYS = {
    "box": ("kind", "min", "max", "margin"),
    "cylinder": ("kind", "centre", "radius", "bottom", "top", "margin"),
}


def world_of(
    table: WorldTable, document: Mapping[str, Any], ground: float, fail: Fail
) -> World:
    """The World of a file's [world] `table` (its fence read from `document`); `ground` [m]
    is the ground's z in the file's frame (the default floor is DEFAULT_FLOOR_HEIGHT above)."""
    floor = ground + DEFAULT_FLOOR_HEIGHT if table.floor is None else table.floor
    values: dict[str, Any] = {"floor": floor}
    if table.ceiling is not None:
        if table.ceiling <= floor:
            raise fail("world.ceiling", f"a ceiling above the floor ({floor:g} m)",
                       table.ceiling)
        values["ceiling"] = table.ceiling
    for key in ("max_speed_horizontal", "max_speed_up", "max_speed_down"):
        if getattr(table, key) is not None:
            values[key] = getattr(table, key)
    if table.fence is not None:
        values["fence"] = _fence(table.fence, fail)
    raw = document.get("world")
    written = raw.get("obstacles", []) if isinstance(raw, Mapping) else []
    values["obstacles"] = tuple(
        _obstacle(item, written[k] if k < len(written) else {}, f"world.obstacles[{k}]",
                  table.obstacle_margin, fail)
        for k, item in enumerate(table.obstacles)
    )
    try:
        return World(**values)
    except ConfigurationError as e:  # pragma: no cover - the checks above come first
        raise fail("world", f"settings that work together ({e})") from e


def _fence(value: Any, fail: Fail) -> tuple[tuple[float, float], ...]:
    key, expected = "world.fence", FENCE
    if isinstance(value, Mapping):
        for name in value:
            if name not in ("min", "max"):
                raise fail(f"{key}.{name}", known_key_expected(name, ["min", "max"], key + "."))
        lo, hi = _pair(value.get("min"), key + ".min", fail), _pair(
            value.get("max"), key + ".max", fail)
        if not (lo[0] < hi[0] and lo[1] < hi[1]):
            raise fail(key, "a box whose min is below its max in x and y", dict(value))
        points: Sequence[tuple[float, float]] = [lo, (hi[0], lo[1]), hi, (lo[0], hi[1])]
    elif isinstance(value, list) and len(value) >= 3:
        points = [_pair(p, f"{key}[{k}]", fail) for k, p in enumerate(value)]
    else:
        raise fail(key, expected, value)
    try:
        return convex_polygon(points)
    except ConfigurationError as e:
        raise fail(key, f"{expected} ({e})", value) from e


def _pair(value: Any, key: str, fail: Fail) -> tuple[float, float]:
    ok = isinstance(value, list) and len(value) == 2 and all(
        not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)
        for v in value
    )
    if not ok:
        raise fail(key, "a list of 2 finite numbers [x, y] in [m]", value)
    return (float(value[0]), float(value[1]))


def _obstacle(
    item: ObstacleTable, written: Any, key: str, margin: float, fail: Fail
) -> StaticObstacle:
    keys = KIND_KEYS[item.kind]
    for name in written if isinstance(written, Mapping) else ():
        if name not in keys:
            raise fail(f"{key}.{name}", f"a key of a {item.kind} "
                       f"({known_key_expected(name, list(keys), key + '.')})")
    margin = margin if item.margin is None else item.margin
    if item.kind == "box":
        for corner in ("min", "max"):
            if getattr(item, corner) is None:
                raise fail(f"{key}.{corner}", "a corner [x, y, z] in [m] (required)")
        assert item.min is not None and item.max is not None
        if not all(a < b for a, b in zip(item.min, item.max)):
            raise fail(key + ".max", f"a corner above min {list(item.min)} on every axis",
                       list(item.max))
        return BoxObstacle(item.min, item.max, margin)
    if item.centre is None:
        raise fail(key + ".centre", "the axis [x, y] in [m] (required)")
    if item.radius is None:
        raise fail(key + ".radius", "a radius > 0 in [m] (required)")
    bottom = -math.inf if item.bottom is None else item.bottom
    top = math.inf if item.top is None else item.top
    if not bottom < top:
        raise fail(key + ".top", f"a top above the bottom ({bottom:g} m)", top)
    return CylinderObstacle(item.centre, item.radius, bottom, top, margin)


def check_points(
    world: World, points: Sequence[tuple[str, npt.ArrayLike]], fail: Fail
) -> None:
    """Refuse any (key, point) that lies outside the area or within an obstacle's margin,
    naming its key (e.g. "drones[1].waypoints[0]")."""
    for key, point in points:
        why = world.refusal(np.asarray(point, float))
        if why is not None:
            raise fail(key, why, np.asarray(point, float).tolist())
