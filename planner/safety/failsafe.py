"""The certificate's failsafe part: plans under their vehicles' own braking
(planner/safety/braking.py), stacked, and their margins against each other's plans and envelopes
and against the separating planes (planner/safety/envelopes.py).

`Reach` holds V plans of one length: their tubes (the plan and its delays, per step) and
their braking capsules. A drone without a failsafe model (`ReplanRequest.envelopes` None for
it) has its plan's chords as tubes (radius: the sag) and no braking capsules (radius -inf:
every margin against them is +inf); a pair of two such drones is left to the certificate's
exact check of plans, as before.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.config import BrakingEnvelope
from planner.safety.braking import PlanEnvelope, plan_envelope
from planner.safety.commitment import CommittedMotions, Motion, plane_gap
from planner.safety.continuous import norms
from planner.safety.envelopes import (
    capsules_vs_capsules,
    capsules_vs_planes,
    capsules_vs_tubes,
    tubes_vs_planes,
    tubes_vs_tubes,
)

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Reach:
    """V plans of L steps under their failsafes, stacked.

    Attributes:
        modelled: (V,) whether each plan's vehicle has a failsafe model.
        tube_start, tube_end: (V, L, 3) [m] each step's tube; tube_radius (V, L) [m].
        start, end: (V, L, 3) [m] the braking capsules; radius (V, L) [m] (-inf without a
            model); active (V, L) the first step each may be occupied.
    """

    modelled: npt.NDArray[np.bool_]
    tube_start: Array
    tube_end: Array
    tube_radius: Array
    start: Array
    end: Array
    radius: Array
    active: npt.NDArray[np.int64]

    @property
    def count(self) -> int:
        return int(self.radius.shape[0])

    def rows(self, take: Sequence[int] | npt.NDArray[np.int64]) -> Reach:
        """The plans `take`, in that order."""
        i = np.asarray(take, dtype=np.int64)
        return Reach(self.modelled[i], self.tube_start[i], self.tube_end[i],
                     self.tube_radius[i], self.start[i], self.end[i], self.radius[i],
                     self.active[i])


def motion_envelope(motion: Motion, envelope: BrakingEnvelope, dt: float) -> PlanEnvelope:
    """The `PlanEnvelope` of a motion, memoised on it (a motion is immutable)."""
    cache = motion.__dict__.setdefault("_envelopes", {})
    key = (envelope, dt)
    hit = cache.get(key)
    if hit is None:
        hit = cache[key] = plan_envelope(motion.positions, motion.velocities,
                                         motion.accelerations, dt, envelope)
    return hit


def _unmodelled(motion: Motion, dt: float) -> PlanEnvelope:
    L = motion.steps
    sag = norms(motion.accelerations) * dt * dt / 8.0
    return PlanEnvelope(motion.positions[:-1], motion.positions[1:], sag, np.zeros((L, 3)),
                        np.zeros((L, 3)), np.full(L, -np.inf), np.zeros(L, dtype=np.int64))


def reach(motions: Sequence[Motion], envelopes: Sequence[BrakingEnvelope | None],
          dt: float) -> Reach:
    """The `Reach` of motions of one length, each under its vehicle's model."""
    rows = [motion_envelope(m, e, dt) if e is not None else _unmodelled(m, dt)
            for m, e in zip(motions, envelopes)]
    return Reach(np.array([e is not None for e in envelopes], dtype=bool),
                 *(np.stack([getattr(r, f) for r in rows])
                   for f in ("tube_start", "tube_end", "tube_radius", "start", "end", "radius",
                             "active_from")))


def envelope_margins(x: Reach, y: Reach, floor: npt.ArrayLike,
                     swap: npt.NDArray[np.bool_]) -> Array:
    """Margins (V, J) [m] over the failsafe floors (broadcast to (V, J)) of x's and y's
    envelopes (envelopes.py, 1 to 3); +inf for pairs where neither vehicle is modelled.
    `swap[j]`: y[j] holds the pair's lower index, so it goes first."""
    floor = np.broadcast_to(np.asarray(floor, float), (x.count, y.count))
    tubes = tubes_vs_tubes(x.tube_start, x.tube_end, x.tube_radius, y.tube_start, y.tube_end,
                           y.tube_radius, floor, swap)
    ours = capsules_vs_tubes(x.start, x.end, x.radius, x.active, y.tube_start, y.tube_end,
                             y.tube_radius, floor)
    theirs = capsules_vs_tubes(y.start, y.end, y.radius, y.active, x.tube_start, x.tube_end,
                               x.tube_radius, floor.T).T
    both = capsules_vs_capsules(x.start, x.end, x.radius, y.start, y.end, y.radius, floor,
                                swap)
    out = np.minimum(np.minimum(tubes, ours), np.minimum(theirs, both))
    return np.where(x.modelled[:, None] | y.modelled[None, :], out, np.inf)


def plane_margins(x: Reach, normal: Array, offset: Array, floor: Array) -> Array:
    """Margins (V, J) [m] of x's tubes and braking capsules on their side of the pairs'
    planes (normals (J, L, 3) towards x, offsets (J, L)), less half the failsafe floors
    (J,), doubled (the scale of a pair's margin, as certificate.committed_part); +inf for
    an unmodelled x (its plan's planes are the certificate's exact check)."""
    tubes = tubes_vs_planes(x.tube_start, x.tube_end, x.tube_radius, normal, offset, floor)
    caps = capsules_vs_planes(x.start, x.end, x.radius, x.active, normal, offset, floor)
    out = 2.0 * np.minimum(tubes, caps)
    return np.where(x.modelled[:, None], out, np.inf)


@dataclass(frozen=True)
class FailsafePairs:
    """One drone's pairs with the others J under their failsafes, over the certificate's
    length L (computed once per length, like `commitment.Pairs`).

    Attributes:
        own: The drone's own model (None: none), for its candidate plans.
        committed: The others' committed motions (J plans).
        floor: (J,) [m] the failsafe floors: min(delta, how close the committed motions'
            envelopes come), the same for both drones of a pair.
        swap: (J,) which others have the pair's lower index.
        offset: (J, L) [m] the planes' offsets (`envelopes.tubes_vs_planes`).
    """

    own: BrakingEnvelope | None
    committed: Reach
    floor: Array
    swap: npt.NDArray[np.bool_]
    offset: Array


def failsafe_pairs(index: int, tail: Motion, own: BrakingEnvelope | None,
                   others: Sequence[int], committed: Reach, mid: Motion, normal: Array,
                   delta: float, dt: float) -> FailsafePairs:
    """The `FailsafePairs` of drone `index` (committed motion `tail`, model `own`) against
    `others`, whose committed motions' `Reach` is `committed`; `mid` and `normal` are the
    pairs' planes (`commitment.Pairs`)."""
    swap = np.array([j < index for j in others], dtype=bool)
    L = tail.steps
    origin = Motion(np.zeros((L + 1, 3)), np.zeros((L + 1, 3)), np.zeros((L, 3)))
    offset = plane_gap(origin, normal, mid, 1.0, dt)
    mine = reach([tail], [own], dt)
    margin = envelope_margins(mine, committed, delta, swap)[0]
    return FailsafePairs(own, committed, delta + np.minimum(margin, 0.0), swap, offset)


def committed_reach(committed: CommittedMotions, length: int, drones: Sequence[int],
                    dt: float) -> Reach:
    """The committed motions of `drones` extended to `length` steps under their models,
    stacked in that order (one stack of all of them per length, memoised on `committed`)."""
    cache = committed.__dict__.setdefault("_reach", {})
    hit = cache.get(length)
    if hit is None:
        ext = committed.extended(length)
        order = list(ext)
        hit = cache[length] = ({j: k for k, j in enumerate(order)},
                               reach([ext[j] for j in order],
                                     [committed.envelope(j) for j in order], dt))
    rows, full = hit
    return full.rows([rows[j] for j in drones])
