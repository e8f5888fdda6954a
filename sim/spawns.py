"""Where the vehicles of ``swarm-gcs vehicles`` spawn: at given start positions, or on a grid.

The simulator reads no scenario files: ``swarm-gcs vehicles SCENARIO`` reads the scenario on
the ground side (``gcs.cli.vehicles``) and hands its start positions here. A start is in the
fleet frame (x north, y east, z up) [m]; vehicle i spawns at NED
``(x, y, -(z + origin_altitude))`` of start i, hovering or landed (the spawn mode).
:class:`sim.fleet.SimFleet` refuses a hovering spawn below the ground.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

from sim.fleet import Spawn

SPACING = 1.0
"""Distance between spawns of ``--count`` in [m]."""
ALTITUDE = 1.0
"""Altitude of airborne ``--count`` spawns in [m]."""


def spawns_from_starts(
    starts: Iterable[Sequence[float]], *, airborne: bool = True, origin_altitude: float = 0.0
) -> list[Spawn]:
    """One spawn per start position.

    Args:
        starts: Start positions [x, y, z] in [m], fleet frame (x north, y east, z up).
        airborne: Spawn hovering (True) or landed (False, the start's z is then ignored).
        origin_altitude: Height of the fleet origin above the simulated ground in [m].
    """
    return [
        Spawn((float(x), float(y), -(float(z) + origin_altitude)), airborne=airborne)
        for x, y, z in starts
    ]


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
