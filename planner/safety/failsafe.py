"""The certificate's failsafe part: plans under their vehicles' own braking
(planner/safety/braking.py), stacked, and their margins against each other's plans and envelopes
and against the separating planes (planner/safety/envelopes.py).

`Reach` holds V plans of one length: their pieces (tubes: the plan and its delays, per step;
braking capsules; stop capsules). A drone without a failsafe model (`ReplanRequest.braking`
None for it) has its plan's chords as tubes (radius: the sag) and no capsules (radius -inf:
every margin against them is +inf); a pair of two such drones is left to the certificate's
exact check of plans, as before.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.config import BrakingEnvelope
from planner.safety.commitment import CommittedMotions, Motion, plane_gap
from planner.safety.continuous import norms
from planner.safety.envelopes import FOREVER, Pieces, Steps, margins
from planner.safety.envelopes import plane_margins as envelope_plane_margins
from planner.safety.plan_envelope import PlanEnvelope, plan_envelope

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Reach:
    """V plans of L steps under their failsafes, stacked.

    Attributes:
        modelled: (V,) whether each plan's vehicle has a failsafe model.
        pieces: Each plan's pieces (envelopes.py): its tubes, braking and stop capsules.
        steps: L.
        capsule: (V, K) which pieces are braking or stop capsules (not tubes).
    """

    modelled: npt.NDArray[np.bool_]
    pieces: Pieces
    steps: int
    capsule: npt.NDArray[np.bool_]

    @property
    def count(self) -> int:
        return int(self.modelled.shape[0])

    def rows(self, take: Sequence[int] | npt.NDArray[np.int64]) -> Reach:
        """The plans `take`, in that order."""
        i = np.asarray(take, dtype=np.int64)
        return Reach(self.modelled[i], self.pieces.rows(i), self.steps, self.capsule[i])


def motion_envelope(motion: Motion, envelope: BrakingEnvelope, dt: float) -> PlanEnvelope:
    """The `PlanEnvelope` of a motion, memoised on it (a motion is immutable)."""
    cache = motion.__dict__.setdefault("_envelopes", {})
    key = (envelope, dt)
    hit = cache.get(key)
    if hit is None:
        hit = cache[key] = plan_envelope(motion.positions, motion.velocities,
                                         motion.accelerations, dt, envelope)
    return hit


def _settled(start: Array, end: Array, radius: Array) -> int:
    """The first index from which every piece is the last one (to 1e-12 m): a motion at rest
    has one tube, one braking and one stop capsule for all its later steps."""
    same = (np.abs(start - start[-1]).max(axis=-1) <= 1e-12) \
        & (np.abs(end - end[-1]).max(axis=-1) <= 1e-12) \
        & ((np.abs(radius - radius[-1]) <= 1e-12) | (radius == radius[-1]))
    differ = np.flatnonzero(~same)
    return int(differ[-1]) + 1 if differ.size else 0


Kind = tuple[Array, Array, Array, Steps, Steps]


def _kept(start: Array, end: Array, radius: Array, first: Steps, last: Steps) -> Kind:
    """The pieces with their identical tail merged into its first: occupied from its first
    step to the tail's last, its radius widened by what the merge may hide (1e-12 m)."""
    q = _settled(start, end, radius)
    if q >= radius.shape[0] - 1:
        return start, end, radius, first, last
    last = last[: q + 1].copy()
    last[q] = last[q:].max() if last.shape[0] > q else last[q]
    return (start[: q + 1], end[: q + 1], np.concatenate([radius[:q], radius[q:q + 1] + 1e-9]),
            first[: q + 1], last)


def _pieces(motion: Motion, envelope: BrakingEnvelope | None,
            dt: float) -> tuple[Pieces, int]:
    """A motion's pieces: its tubes (occupied over their step), braking capsules (from their
    first to their last step) and stop capsules (from their first step on), each kind with the
    identical tail of a motion at rest merged; without a model, its chords (radius: their
    sag) and no capsules. And how many of them are tubes (they come first)."""
    L = motion.steps
    n = np.arange(L, dtype=np.int64)
    forever = np.full(L, FOREVER, dtype=np.int64)
    kinds: list[Kind]
    if envelope is None:
        sag = norms(motion.accelerations) * dt * dt / 8.0
        kinds = [_kept(motion.positions[:-1], motion.positions[1:], sag, n,
                       np.where(n == L - 1, FOREVER, n))]
        p0 = motion.positions[:1]
        kinds.append((p0, p0, np.full(1, -np.inf), n[:1].copy(), n[:1].copy()))
    else:
        e = motion_envelope(motion, envelope, dt)
        kinds = [_kept(e.tube_start, e.tube_end, e.tube_radius, n,
                       np.where(n == L - 1, FOREVER, n)),
                 _kept(e.start, e.end, e.radius, e.active_from, e.settled_from),
                 _kept(e.stop_start, e.stop_end, e.stop_radius, e.active_from, forever)]
    return Pieces(np.concatenate([k[0] for k in kinds]), np.concatenate([k[1] for k in kinds]),
                  np.concatenate([k[2] for k in kinds]), np.concatenate([k[3] for k in kinds]),
                  np.concatenate([k[4] for k in kinds])), kinds[0][2].shape[0]


def _memo_pieces(motion: Motion, envelope: BrakingEnvelope | None,
                 dt: float) -> tuple[Pieces, int]:
    """`_pieces`, memoised on the motion (the others' Finals are read by every agent)."""
    cache = motion.__dict__.setdefault("_pieces", {})
    key = (envelope, dt)
    hit = cache.get(key)
    if hit is None:
        hit = cache[key] = _pieces(motion, envelope, dt)
    return hit


def _envelopes_at_once(motions: Sequence[Motion], envelopes: Sequence[BrakingEnvelope | None],
                       dt: float) -> None:
    """Compute the `PlanEnvelope`s not memoised yet of motions of one length, all those of
    one model in one call (a round's candidate plans are several)."""
    todo: dict[BrakingEnvelope, list[Motion]] = {}
    for m, e in zip(motions, envelopes):
        if e is not None and (e, dt) not in m.__dict__.get("_envelopes", {}):
            todo.setdefault(e, []).append(m)
    for e, group in todo.items():
        if len(group) < 2:
            continue
        batch = plan_envelope(np.stack([m.positions for m in group]),
                              np.stack([m.velocities for m in group]),
                              np.stack([m.accelerations for m in group]), dt, e)
        for q, m in enumerate(group):
            one = PlanEnvelope(*(getattr(batch, f.name)[q]
                                 for f in dataclasses.fields(PlanEnvelope)))
            m.__dict__.setdefault("_envelopes", {})[(e, dt)] = one


def reach(motions: Sequence[Motion], envelopes: Sequence[BrakingEnvelope | None],
          dt: float) -> Reach:
    """The `Reach` of motions of one length, each under its vehicle's model."""
    _envelopes_at_once(motions, envelopes, dt)
    made = [_memo_pieces(m, e, dt) for m, e in zip(motions, envelopes)]
    rows = [r for r, _ in made]
    K = max(r.radius.shape[0] for r in rows)

    def padded(r: Pieces) -> list[npt.NDArray]:  # with pieces that hold nothing
        pad = K - r.radius.shape[0]
        return [np.concatenate([r.start, np.repeat(r.start[-1:], pad, axis=0)]),
                np.concatenate([r.end, np.repeat(r.end[-1:], pad, axis=0)]),
                np.concatenate([r.radius, np.full(pad, -np.inf)]),
                np.concatenate([r.first, np.zeros(pad, dtype=np.int64)]),
                np.concatenate([r.last, np.zeros(pad, dtype=np.int64)])]
    cols = [np.stack(c) for c in zip(*(padded(r) for r in rows))]
    capsule = np.stack([np.concatenate([np.arange(r.radius.shape[0]) >= tubes,
                                        np.zeros(K - r.radius.shape[0], dtype=bool)])
                        for r, tubes in made])
    return Reach(np.array([e is not None for e in envelopes], dtype=bool),
                 Pieces(cols[0], cols[1], cols[2], cols[3], cols[4]), motions[0].steps,
                 capsule)


def envelope_margins(x: Reach, y: Reach, floor: npt.ArrayLike,
                     swap: npt.NDArray[np.bool_]) -> Array:
    """Margins (V, J) [m] over the failsafe floors (broadcast to (V, J)) of x's and y's
    envelopes (envelopes.py `margins`); +inf for pairs where neither vehicle is modelled.
    `swap[j]`: y[j] holds the pair's lower index, so it goes first."""
    out = margins(x.pieces, y.pieces, floor, swap, x.steps)
    return np.where(x.modelled[:, None] | y.modelled[None, :], out, np.inf)


def plane_margins(x: Reach, normal: Array, offset: Array, floor: Array) -> Array:
    """Margins (V, J) [m] of x's pieces on their side of the pairs' planes (normals
    (J, L, 3) towards x, offsets (J, L)), less half the failsafe floors (J,), doubled (the
    scale of a pair's margin, as certificate.committed_part); +inf for an unmodelled x (its
    plan's planes are the certificate's exact check)."""
    out = 2.0 * envelope_plane_margins(x.pieces, normal, offset, floor)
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
                   delta: float | Array, dt: float) -> FailsafePairs:
    """The `FailsafePairs` of drone `index` (committed motion `tail`, model `own`) against
    `others`, whose committed motions' `Reach` is `committed`; `mid` and `normal` are the
    pairs' planes (`commitment.Pairs`); `delta` [m] every pair's separation, or each's (J,)."""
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
