"""Small known planning problems shared by the planner tests (as qpsolvers' tests/problems.py)."""

from __future__ import annotations

import numpy as np

from planner.config import PlannerConfig
from planner.plan import ReplanRequest


def request(
    starts: list[list[float]],
    goals: list[list[float]],
    velocities: list[list[float]] | None = None,
    adjacency: np.ndarray | None = None,
    round_id: int = 0,
    t0: float = 0.0,
) -> ReplanRequest:
    """A replan request for drones at rest (unless velocities are given), complete graph."""
    p = np.asarray(starts, float)
    m = p.shape[0]
    v = np.zeros((m, 3)) if velocities is None else np.asarray(velocities, float)
    adj = ~np.eye(m, dtype=bool) if adjacency is None else adjacency
    return ReplanRequest(round_id, t0, p, v, np.asarray(goals, float), adj)


def small_config(**changes: object) -> PlannerConfig:
    """A short horizon so exact reference solves stay small."""
    base = dict(horizon=12, dt=0.1, replan_period=0.5)
    base.update(changes)
    return PlannerConfig(**base)  # type: ignore[arg-type]


# Two drones crossing at right angles: their collision-ignoring paths meet in the middle.
CROSSING = (
    [[0.0, -0.6, 0.0], [-0.6, 0.0, 0.0]],
    [[0.0, 0.6, 0.0], [0.6, 0.0, 0.0]],
)

# Two drones swapping head-on along x (the hard case for linearised constraints).
HEAD_ON = (
    [[-1.0, 0.0, 1.0], [1.0, 0.0, 1.0]],
    [[1.0, 0.0, 1.0], [-1.0, 0.0, 1.0]],
)

# The seed's drones 4 and 5: a vertical swap with x = y = 0.
VERTICAL = (
    [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
    [[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]],
)
