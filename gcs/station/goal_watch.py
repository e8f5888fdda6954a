"""Samples each vehicle's distance to its final goal for its steady-state error there
(`gcs.tracking.settling`), ten times a second, in the station's loop (the station's own
estimate: the fleet-frame states its streams publish)."""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from gcs.tracking.settling import RESOLUTION, GoalSettling

Array = npt.NDArray[np.float64]


async def watch_goals(
    settling: Sequence[GoalSettling],
    time: Callable[[], float],
    state_of: Callable[[int], tuple[Array, Array]],
    goal_of: Callable[[int], Array | None],
    period: float = RESOLUTION,
) -> None:
    """Until cancelled: every `period` [s], vehicle i's position [m] (`state_of`) against
    `goal_of(i)`, its final goal when that is its target (None: a waypoint is)."""
    while True:
        t = time()
        for i, s in enumerate(settling):
            s.observe(t, state_of(i)[0], goal_of(i))
        await asyncio.sleep(period)
