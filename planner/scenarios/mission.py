"""Missions: where each drone is heading (the planner's reference), in the fleet frame [m].

Each drone has a route: zero or more waypoints, then its goal. The active target is the
planner's reference. A drone moves to the next target when it is within `tolerance` [m] of the
current one and slower than `slow_speed` [m/s] (default `WAYPOINT_SPEED`), or when it has had
the current one for `waypoint_period` [s] (the seed's future work 7.1), whichever comes first.
The goal is never left. Goals can be replaced while flying with `set_goal` (this drops the
remaining waypoints).

The one mission of the project: `planner.mpc.fly_ideal` (`swarm-gcs plan`) and the ground
station (`swarm-gcs sim`, `serve`) both advance waypoints with it.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from planner.scenarios.scenario import DEFAULT_GOAL_TOLERANCE, Scenario

Array = npt.NDArray[np.float64]

logger = logging.getLogger(__name__)

WAYPOINT_SPEED = 0.2
"""[m/s] A drone within tolerance of its waypoint and slower than this has reached it.

0.2 rather than 0.1: a real vehicle's velocity estimate jitters by several cm/s in a hover,
and at 0.1 m/s a waypoint could be left only by its period; the ideal plant slows through
0.2 m/s within the goal tolerance as surely as through 0.1 m/s."""


class Mission:
    """Routes of every drone and their progress.

    Args:
        routes: Per drone, the targets in order, each shape (3,) [m]; the last one is the goal.
        tolerance: Distance [m] within which a waypoint counts as reached.
        waypoint_period: Time [s] after which a waypoint is left even if not reached
            (None or <= 0: never).
        slow_speed: Speed [m/s] below which a drone within tolerance counts as arrived.
    """

    def __init__(
        self,
        routes: Sequence[Sequence[npt.ArrayLike]],
        tolerance: float = DEFAULT_GOAL_TOLERANCE,
        waypoint_period: float | None = None,
        slow_speed: float = WAYPOINT_SPEED,
    ) -> None:
        if not routes:
            raise ValueError("a mission needs at least one drone")
        self._routes: list[list[Array]] = []
        for i, route in enumerate(routes):
            targets = [np.asarray(p, float).reshape(3) for p in route]
            if not targets:
                raise ValueError(f"drone {i} has an empty route; give it at least a goal")
            self._routes.append(targets)
        self.tolerance = tolerance
        self.waypoint_period = waypoint_period if waypoint_period and waypoint_period > 0 else None
        self.slow_speed = slow_speed
        self._index = [0] * len(self._routes)
        self._since = [0.0] * len(self._routes)

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> Mission:
        """Each drone's waypoints then its goal, with the scenario's tolerance and period."""
        routes = [[*d.waypoints.reshape(-1, 3), d.goal] for d in scenario.drones]
        return cls(routes, scenario.goal_tolerance, scenario.waypoint_period)

    @property
    def size(self) -> int:
        return len(self._routes)

    def target(self, i: int) -> Array:
        """Drone i's current target [m]."""
        return self._routes[i][self._index[i]].copy()

    def targets(self) -> Array:
        """All current targets, shape (M, 3) [m]: the planner's references."""
        return np.array([self.target(i) for i in range(self.size)])

    def goal(self, i: int) -> Array:
        """Drone i's final goal [m]."""
        return self._routes[i][-1].copy()

    def goals(self) -> Array:
        """All final goals, shape (M, 3) [m]."""
        return np.array([self.goal(i) for i in range(self.size)])

    def remaining(self, i: int) -> int:
        """Targets after the current one for drone i."""
        return len(self._routes[i]) - 1 - self._index[i]

    def route(self, i: int) -> list[Array]:
        """Drone i's targets still ahead, from the current one to its goal [m]."""
        return [p.copy() for p in self._routes[i][self._index[i] :]]

    def start(self, t: float) -> None:
        """Start the waypoint clocks at time t [s]."""
        self._since = [t] * self.size

    def update(self, t: float, positions: npt.ArrayLike, velocities: npt.ArrayLike) -> list[int]:
        """Advance the drones whose waypoint is reached or timed out; returns their indices.

        Args:
            t: Current time in [s].
            positions: Shape (M, 3) [m], fleet frame; rows of NaN are skipped.
            velocities: Shape (M, 3) [m/s].
        """
        pos = np.asarray(positions, float)
        vel = np.asarray(velocities, float)
        advanced = []
        for i in range(self.size):
            if self.remaining(i) == 0 or not np.all(np.isfinite(pos[i])):
                continue
            near = float(np.linalg.norm(pos[i] - self.target(i))) <= self.tolerance
            slow = float(np.linalg.norm(vel[i])) <= self.slow_speed
            timed_out = (
                self.waypoint_period is not None and t - self._since[i] >= self.waypoint_period
            )
            if (near and slow) or timed_out:
                self._advance(i, t, "reached" if near and slow else "period")
                advanced.append(i)
        return advanced

    def _advance(self, i: int, t: float, reason: str) -> None:
        self._index[i] += 1
        self._since[i] = t
        target = self.target(i)
        logger.info("drone %d: next target %s (%s)", i, np.round(target, 3).tolist(), reason)

    def set_goal(self, i: int, goal: npt.ArrayLike, t: float = 0.0) -> None:
        """Replace drone i's remaining route by `goal` [m] (fleet frame), from time t [s]."""
        if not 0 <= i < self.size:
            raise IndexError(f"drone {i} is not in this mission of {self.size} drones")
        g = np.asarray(goal, float).reshape(3)
        if not np.all(np.isfinite(g)):
            raise ValueError(f"goal of drone {i} must be finite, got {g.tolist()}")
        self._routes[i] = [g]
        self._index[i] = 0
        self._since[i] = t
        logger.info("drone %d: goal changed to %s", i, np.round(g, 3).tolist())
