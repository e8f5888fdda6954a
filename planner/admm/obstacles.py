"""Static obstacles (planner/world.py) as constraints of the coordination step, the way other
drones are (planner/admm/linearisation.py): per step k, a half-space eta(k)' (w(k) - o(k)) >=
delta(k) that excludes the obstacle grown by its margin.

For a convex obstacle O with support function h, every unit eta gives one: o(k) = eta h(eta)
lies on O's supporting plane of normal eta, so eta'w >= h(eta) + delta keeps w at least delta
from O. The normals are those of a pair of drones: the first from the obstacle to the drone now,
the others towards the direction from the obstacle to the linearisation point of each step,
turning at most MAX_TURN per step and within what the drone can reach, and held where the
linearisation point is within the margin (so a linearisation that goes straight through the
obstacle, or through a thin one between two samples, never flips them), tilted "keep right" so
that a drone pressing against an obstacle head-on slides round it. The separation ramps from
where the drone is to the margin plus the safety margin, as for a pair (`separation_schedule`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from planner.admm.linearisation import (
    full_effort,
    pair_normals,
    reachable_turn,
    separation_schedule,
    unavoidable,
)
from planner.config import PlannerConfig
from planner.world import World

Array = npt.NDArray[np.float64]


def obstacle_constraints(
    cfg: PlannerConfig, world: World, p0: Array, v0: Array, p_bar: Array, intent: Array,
    reach: float,
) -> tuple[Array, Array, Array]:
    """The obstacles' rows of one drone at (p0 [m], v0 [m/s]) linearised around p_bar
    (N + 1, 3): eta (Q, N, 3), o (Q, N, 3) [m], delta (Q, N) [m] for steps 1..N. Obstacles
    further than `reach` [m] beyond their margin from p_bar and the collision-ignoring
    `intent` (N + 1, 3) are left out."""
    n = cfg.horizon
    etas, points, deltas = [], [], []
    for ob in world.obstacles:
        need = ob.margin + cfg.safety_margin
        near = min(float(ob.distance(p_bar).min()), float(ob.distance(intent).min()))
        if near - ob.margin > need + reach:
            continue
        d_bar = ob.outward(p_bar)[None]  # (1, N + 1, 3)
        # Where the linearisation runs through the obstacle (a plan that went straight at it)
        # its direction from the obstacle says nothing: hold the last normal there, which the
        # tilt then slides round the obstacle, instead of a half-turn within a second that no
        # drone can follow (the round's ADMM did not converge: a pole in seed_obstacles).
        d_bar[0, ob.distance(p_bar) < need] = 0.0
        d0 = ob.outward(p0)[None]
        limit = reachable_turn(d0, v0[None], need, cfg.max_acc, cfg.dt, n + 1)
        eta = pair_normals(d_bar, d0, cfg.tilt, limit=limit)[0]  # (N + 1, 3)
        h = ob.support(eta)
        o = eta * h[:, None]
        gap0 = float(eta[0] @ p0 - h[0])  # how far the drone is past the first plane
        d_along = eta[0][None] * gap0
        relaxed = unavoidable(d_along, v0[None], ob.margin,
                              full_effort(d_along, cfg.max_acc, movers=1), n * cfg.dt)
        relaxed |= gap0 < ob.margin  # (`unavoidable` reads |d_along|: the sign is here)
        delta = separation_schedule(d_along, eta[0][None], v0[None], need, ob.margin,
                                    cfg.max_acc, cfg.dt, n, relaxed)[0]
        etas.append(eta[1:])
        points.append(o[1:])
        deltas.append(delta[1:])
    if not etas:
        return np.zeros((0, n, 3)), np.zeros((0, n, 3)), np.zeros((0, n))
    return np.stack(etas), np.stack(points), np.stack(deltas)
