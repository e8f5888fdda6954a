"""Spawns from a scenario file or a count.

A scenario's ``[[drones]] start = [x, y, z]`` is in the fleet frame (x north, y east, z up);
vehicle i spawns at NED ``(x, y, -z)`` of drone i's start. Only that field is read, with
``tomllib``, so the simulator does not depend on the planner's scenario types.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

from .exceptions import ScenarioError
from .fleet import Spawn

SPACING = 1.0
"""Distance between spawns of ``--count`` in [m]."""
ALTITUDE = 1.0
"""Altitude of airborne ``--count`` spawns in [m]."""


def spawns_from_scenario(
    path: str | Path, *, airborne: bool = True, origin_altitude: float = 0.0
) -> list[Spawn]:
    """One spawn per ``[[drones]]`` entry of a scenario TOML file.

    Args:
        path: The scenario file.
        airborne: Spawn hovering (True) or landed (False, the start's z is then ignored).
        origin_altitude: Height of the fleet origin above the simulated ground in [m]:
            drone i spawns at NED ``(x, y, -(z + origin_altitude))``.

    Raises:
        ScenarioError: The file is missing, not TOML, has no drones, or a start is not
            three finite numbers.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError as e:
        raise ScenarioError(path, "(file)", "an existing scenario TOML file") from e
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(path, "(file)", f"valid TOML ({e})") from e
    drones = data.get("drones")
    if not isinstance(drones, list) or not drones:
        raise ScenarioError(path, "drones", "one or more [[drones]] tables with a start")
    spawns = []
    for i, drone in enumerate(drones):
        start = drone.get("start") if isinstance(drone, dict) else None
        if (
            not isinstance(start, list)
            or len(start) != 3
            or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in start)
            or not all(math.isfinite(c) for c in start)
        ):
            raise ScenarioError(
                path, f"drones[{i}].start", f"[x, y, z] of three finite numbers, got {start!r}"
            )
        x, y, z = (float(c) for c in start)
        z += origin_altitude
        if airborne and z < 0.0:
            raise ScenarioError(
                path,
                f"drones[{i}].start",
                f"z >= {-origin_altitude} (z is up, the ground is at {-origin_altitude}), got "
                f"{z - origin_altitude}",
            )
        spawns.append(Spawn((x, y, -z), airborne=airborne))
    return spawns


def grid_spawns(count: int, *, airborne: bool = True) -> list[Spawn]:
    """``count`` spawns on a square grid ``SPACING`` apart, at ``ALTITUDE`` (or landed)."""
    if count < 1:
        raise ValueError(f"count = {count}, expected at least 1 vehicle")
    columns = math.ceil(math.sqrt(count))
    z = -ALTITUDE if airborne else 0.0
    return [
        Spawn(((i // columns) * SPACING, (i % columns) * SPACING, z), airborne=airborne)
        for i in range(count)
    ]
