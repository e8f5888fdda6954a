"""How a drone's plan makes room for the others' failsafe braking (planner/safety/spacing.py):
the braking capsules of the others' committed motions it keeps clear of (`stops`), and the
reference moved nearer so that its speed stays within what its own braking has room for
(`paced`). Both read the others' committed motions (planner/safety/commitment.py) only.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from planner.config import PlannerConfig
from planner.safety.commitment import CommittedMotions
from planner.safety.failsafe import committed_reach
from planner.safety.spacing import STEADY_GAIN, Capsules, speed_allowed

Array = npt.NDArray[np.float64]

_FAR = 1e9
"""[m] A point no drone comes near (for the capsules of vehicles without a failsafe model)."""


def stops(committed: CommittedMotions, others: Sequence[int], p_bar: Array,
          config: PlannerConfig, reach: float) -> list[Capsules]:
    """The braking capsules a round's plan keeps clear of: the committed ones of the drones
    `others` within `reach` [m] of its linearisation trajectory `p_bar` (N+1, 3) [m].
    (The new ones of the neighbours it yields to are not: their linearisation
    trajectories have not turned aside yet, and as obstacles they hold the yielding drone
    back until the other has passed.)"""
    n = config.horizon
    caps = committed_reach(committed, n + 1, others, config.dt)
    pieces = caps.pieces
    # The braking and stop capsules (the tubes are the others' plans: coupled, or planes).
    hold = caps.capsule
    start, end = pieces.start, pieces.end
    radius = np.where(hold, pieces.radius, -np.inf)
    first, last = pieces.first, pieces.last
    ends = np.concatenate([start, end], axis=1)  # (J, 2K, 3)
    r2 = np.concatenate([radius, radius], axis=1)
    gap = np.sqrt(((p_bar[:, None, None] - ends[None]) ** 2).sum(-1)) - r2[None]
    near = caps.modelled & (gap <= config.planning_separation + reach).any(axis=(0, 2))
    return [(start[k], end[k], radius[k], first[k], last[k]) for k in np.flatnonzero(near)]


def paced(committed: CommittedMotions, index: int, others: Sequence[int], p0: Array, r: Array,
          config: PlannerConfig) -> Array:
    """The reference `r` [m] of drone `index` at `p0` [m] moved nearer, so that the plan's
    speed towards it stays within what its failsafe braking has room for before the
    committed paths of `others`; `r` itself when there is room or no model."""
    own = committed.envelope(index)
    ahead = r - p0
    dist = float(np.linalg.norm(ahead))
    if own is None or dist < 1e-6:
        return r
    n = config.horizon
    caps = committed_reach(committed, n + 1, others, config.dt)
    pieces = caps.pieces
    held = (caps.capsule & np.isfinite(pieces.radius))[..., None]
    # Where the others' committed motions go and can stop at (the capsules' ends).
    points = np.concatenate([
        np.stack([committed[j].positions[: n + 1] for j in others]),
        np.where(held, pieces.start, _FAR), np.where(held, pieces.end, _FAR)], axis=1)
    width = np.where(held[..., 0], pieces.radius, 0.0).max(axis=1)
    clearance = config.planning_separation + own.spread + width
    speed = speed_allowed(p0, ahead / dist, points, clearance, own)
    carrot = speed / STEADY_GAIN
    return r if carrot >= dist else p0 + ahead * (carrot / dist)
