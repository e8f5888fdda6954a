"""Each vehicle's steady-state error at its goal, in the station's own estimate.

A vehicle that sits beside its goal (a constant disturbance nothing removes) reaches the
mission's tolerance late or never; this says how far it settled. Per vehicle, once its final
goal is its target: the time it first came within `arrival` [m] of it (`arrived`; the goal
tolerance by default), and from then on the mean distance [m] to the goal over the last
`window` seconds (`steady_state_error`, NaN before it arrived). A goal change starts again.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

WINDOW = 3.0
"""[s] The steady-state error is the mean distance over this long."""
RESOLUTION = 0.1
"""[s] Samples closer together than this are not taken (`due`): 30 make the mean."""


class GoalSettling:
    """One vehicle's distance to its goal once the goal is its target.

    Args:
        tolerance: The mission's goal tolerance [m].
        window: The steady-state error is the mean distance over this long [s].
    """

    def __init__(self, tolerance: float, window: float = WINDOW) -> None:
        self.tolerance = tolerance
        self.arrival = tolerance
        self.window = window
        self.goal: Array | None = None
        self.since: float | None = None  # [s] when the goal became its target
        self.arrived: float | None = None  # [s] when it first came within tolerance
        self._samples: deque[tuple[float, float]] = deque()
        self._due = -math.inf

    def due(self, t: float) -> bool:
        """A sample at t [s] would be taken (`RESOLUTION` after the last)."""
        return t >= self._due

    def observe(self, t: float, position: Array, goal: Array | None) -> None:
        """The vehicle at `position` [m] at station time t [s]; `goal` [m] its final goal when
        that is its target (None: a waypoint is, or it is not flown)."""
        self._due = t + RESOLUTION
        if goal is None:
            self.goal = None
            return
        if self.goal is None or (goal != self.goal).any():
            self.goal = np.array(goal, float)
            self.since, self.arrived = t, None
            self._samples.clear()
        d = math.dist(position, self.goal)  # NaN without a position
        if not math.isfinite(d):
            return
        if self.arrived is None:
            if d > self.arrival:
                return
            self.arrived = t
        self._samples.append((t, d))
        while self._samples and self._samples[0][0] < t - self.window:
            self._samples.popleft()

    @property
    def steady_state_error(self) -> float:
        """[m] The mean distance to the goal over the last `window` seconds since it arrived
        (NaN before)."""
        if not self._samples:
            return math.nan
        return float(np.mean([d for _, d in self._samples]))


def steady_state_errors(settling: list[GoalSettling]) -> list[float | None]:
    """Per vehicle, its steady-state error at its goal [m], rounded to 0.1 mm (None: not
    arrived yet)."""
    return [
        None if math.isnan(s.steady_state_error) else round(s.steady_state_error, 4)
        for s in settling
    ]
