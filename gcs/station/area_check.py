"""The start-of-flight check of `serve` against the fleet file's `[world]` (planner/world.py): a
vehicle outside the flight area does not take off.

Checked once every vehicle is connected and its position known, in the fleet frame:

- a vehicle in the air must be inside the area (floor, ceiling, fence) and outside every
  obstacle's margin, as a plan would be;
- a landed one stands below the floor by design, so only its column matters: its x-y inside the
  fence, and no obstacle's margin between where it stands and the height it takes off to
  (its start), which the autopilot climbs straight up to, unplanned.

The autopilots' own geofences stay the second line of defence (README, "The flight area").
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from planner.world import World

Array = npt.NDArray[np.float64]

COLUMN_STEP = 0.05
"""[m] Spacing of the points of a take-off column checked against the obstacles."""


def refusal(world: World, position: npt.ArrayLike, airborne: bool, takeoff_to: float) -> str | None:
    """Why the vehicle at `position` [m] (fleet frame) may not fly, or None.

    Args:
        world: The flight area.
        position: Where it is now.
        airborne: Whether it is flying (else it stands on the ground).
        takeoff_to: [m] The z its take-off climbs to (its start), when on the ground.
    """
    p = np.asarray(position, float)
    if not np.all(np.isfinite(p)):
        return f"its position is unknown ({p.tolist()})"
    if airborne:
        why = world.refusal(p)
        return None if why is None else f"it is in the air at {np.round(p, 3).tolist()}, not " \
            f"{why}"
    if world.fence:
        inside = p.copy()
        inside[2] = min(max(inside[2], world.floor), world.ceiling)  # the fence alone
        excess = float(world.area_excess(inside))
        if excess > 1e-9:
            return (f"it stands {excess:.2f} m outside the fence (world.fence) at "
                    f"{np.round(p, 3).tolist()}")
    if world.obstacles:
        top = max(takeoff_to, float(p[2]))
        count = max(2, int(math.ceil((top - p[2]) / COLUMN_STEP)) + 1)
        column = np.repeat(p[None], count, axis=0)
        column[:, 2] = np.linspace(p[2], top, count)
        for k, ob in enumerate(world.obstacles):
            clear = ob.distance(column) - ob.margin
            if (clear < 0).any():
                z = float(column[int(np.argmin(clear)), 2])
                return (f"its take-off from {np.round(p, 3).tolist()} to z = {takeoff_to:.2f} m "
                        f"passes within the margin of world.obstacles[{k}] (at z = {z:.2f} m)")
    return None
