"""The round's certificate: whether a drone may fly its new plan, decided by itself alone.

Each drone has two candidates: its full plan of the round (the ADMM's), and the tail of its
committed plan (planner/commitment.py). It flies the full plan when that is certified, else the
tail. No drone learns what another chose, so the rule must be safe for every combination of
choices, under any pattern of lost messages. The full plan of drone i is certified when, for
every other drone j,

- it keeps its floor from j's committed motion T_j (known without a message), and
- either it keeps i's side of the pair's separating planes (no message needed), or j's Final
  arrived and it keeps its floor from j's full plan.

Take i and j. Both fly tails: the invariant (each floor is at most the tails' clearance). One
flies a tail: the other checked its full plan against that tail. Both fly full plans: if either
checked the other's, fine; if neither did, both kept their sides of the same planes, which are
f apart. So every pair is covered whatever each drone chose; and the tail needs no check but
against lost vehicles (obstacles), which no invariant covers.

(An intermediate candidate, such as "the full plan until the next replan, then braking", would
have to be checked against every candidate of the other drone that it might fly by the plane
rule: the full plan against the other's braking plans, which fails in every swap. Two
candidates keep the rule exact and the fleet moving.)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.commitment import Motion, pair_knowledge, plane_gap
from planner.safety import CERTIFICATE_TOLERANCE, clearance_margin

Array = npt.NDArray[np.float64]

CANDIDATES = ("full", "tail")
FULL, TAIL = 0, 1


@dataclass(frozen=True)
class Obstacle:
    """A lost vehicle's predicted motion and the floor [m] the certificate requires from it,
    one per step, both over the certificate's length."""

    motion: Motion
    floor: Array


def _pair_margin(x: Sequence[Motion], y: Sequence[Motion], floor: Array, dt: float) -> Array:
    """(len(x), len(y), L): distance bound of every x against every y less the floor (L,)."""
    px = np.stack([m.positions for m in x])[:, None]
    vx = np.stack([m.velocities for m in x])[:, None]
    ax = np.stack([m.accelerations for m in x])[:, None]
    py = np.stack([m.positions for m in y])[None]
    vy = np.stack([m.velocities for m in y])[None]
    ay = np.stack([m.accelerations for m in y])[None]
    shape = (len(x), len(y), floor.shape[-1])
    return clearance_margin(
        np.broadcast_to(px[..., :-1, :] - py[..., :-1, :], (*shape, 3)),
        np.broadcast_to(vx[..., :-1, :] - vy[..., :-1, :], (*shape, 3)),
        np.broadcast_to(ax - ay, (*shape, 3)),
        dt,
        np.broadcast_to(floor, shape),
    )


def certificate_length(
    motions: Sequence[Motion], horizon: int, dt: float, max_acc: float
) -> int:
    """Steps the certificate covers: the horizon, then braking until every motion is at rest,
    then one step at rest (from where the distances stay constant)."""
    rest = max((m.steps_to_rest(dt, max_acc) for m in motions), default=0)
    longest = max((m.steps for m in motions), default=horizon)
    return max(horizon, longest) + rest + 1


def margins(
    index: int,
    full: Motion,
    tail: Motion,
    committed: Mapping[int, Motion],
    finals: Mapping[int, Motion],
    obstacles: Sequence[Obstacle],
    delta: float,
    dt: float,
) -> tuple[float, float]:
    """The margins [m] of the full plan and of the tail: certified when >= 0.

    Args:
        index: This drone.
        full: Its full plan, of the certificate's length L like every motion passed here.
        tail: Its committed motion.
        committed: The committed motion of every other drone to be certified against.
        finals: The full plans of the drones whose Final arrived.
        obstacles: Lost vehicles.
        delta: min_separation [m].
        dt: Step T [s].
    """
    margin = math.inf
    for j, t_j in committed.items():
        lo, hi = (tail, t_j) if index < j else (t_j, tail)
        pair = pair_knowledge(lo, hi, delta, dt)
        sign = 1.0 if index < j else -1.0
        others = [t_j] if j not in finals else [t_j, finals[j]]
        gaps = _pair_margin([full], others, pair.floor, dt)[0].min(axis=-1)
        planes = 2.0 * float((plane_gap(full, pair.normal, pair.mid, sign, dt)
                              - 0.5 * pair.floor).min())
        best = max(planes, float(gaps[1])) if j in finals else planes
        margin = min(margin, float(gaps[0]), best)
    tail_margin = math.inf
    for ob in obstacles:
        worst = _pair_margin([full, tail], [ob.motion], ob.floor, dt)[:, 0].min(axis=-1)
        margin = min(margin, float(worst[0]))
        tail_margin = min(tail_margin, float(worst[1]))
    return margin, tail_margin


def choose(margins: Sequence[float]) -> tuple[int, bool]:
    """The candidate to fly and whether it is certified: the first certified one; with none,
    the one of larger margin (a tie to the tail)."""
    for k, margin in enumerate(margins):
        if margin >= -CERTIFICATE_TOLERANCE:
            return k, True
    return max(range(len(margins)), key=lambda k: (margins[k], k)), False
