"""The round's certificate: whether a drone may fly its new plan, decided by itself alone.

Each drone has two candidates: its full plan of the round (the ADMM's), and the tail of its
committed plan (planner/safety/commitment.py). It flies the full plan when that is certified, else
the tail. No drone learns what another chose, so the rule must be safe for every combination of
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

With the vehicles' failsafes (`ReplanRequest.braking`), each candidate X of a drone stands for
every motion its vehicle may fly from the round's start: X itself, or X until any instant,
then its failsafe's braking (planner/safety/braking.py), which is in X's envelope E(X): at
each step, one of the pieces of planner/safety/envelopes.py whose windows hold it. Two drones
switch independently (any subset, at any instants, all at once included), so a pair of
candidates (X_i, X_j) is safe when X_i keeps its floor f from X_j (as above) and E(X_i) keeps
the pair's failsafe floor g from E(X_j): every two pieces whose windows share a step are g
apart. g = min(delta, the distance of E(T_i) from E(T_j)), computed by both drones from the
same floats (planner/safety/failsafe.py), so E(T_i) and E(T_j) are g apart by construction. The
rule becomes, for every other drone j:

- E(X_i) keeps g from E(T_j) as well as X_i keeps f from T_j;
- if i and j talk this round (neighbours of the request's graph, which both know), the lower
  index goes first: for j > i nothing more; for j < i, j's Final must have arrived, and X_i
  and E(X_i) must keep f and g from j's full plan F_j and E(F_j);
- if they do not talk: the planes, with E(X_i) on i's side by g / 2 too (and the plane rule
  for plans as above).

Take i < j. Both fly tails: E(T_i), E(T_j) are g apart by g's definition, T_i, T_j f apart by
f's. One flies a tail: the other checked its full plan and envelope against it. Both fly full
plans: if they talk, j flew F_j only after checking it and E(F_j) against F_i and E(F_i), the
plan i flew (a Final is the full plan); if they do not, both kept their envelopes on their
sides of the same planes by g / 2. So every pair is covered whichever switches when, whatever
each drone chose and whatever messages were lost: a lost Final only makes the later drone of a
talking pair fly its tail. (Without a priority, two talking drones whose envelopes cross would
both fall back, round after round.) Switches are covered from the round's start on; a vehicle
that switched earlier without the station knowing is not (the station must take it out of the
plan: README, the guarantee).

(An intermediate candidate, such as "the full plan until the next replan, then braking", would
have to be checked against every candidate of the other drone that it might fly by the plane
rule: the full plan against the other's braking plans, which fails in every swap. Two
candidates keep the rule exact and the fleet moving.)
"""

from __future__ import annotations

import logging
import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.config import PlannerConfig
from planner.safety.area import AreaCheck
from planner.safety.commitment import (
    CommittedMotions,
    Motion,
    Pairs,
    Stack,
    pairs,
    plane_gap,
    stack_motions,
)
from planner.safety.constraints import LostVehicles
from planner.safety.continuous import CERTIFICATE_TOLERANCE, clearance_floor, clearance_margin
from planner.safety.failsafe import (
    FailsafePairs,
    Reach,
    committed_reach,
    envelope_margins,
    failsafe_pairs,
    plane_margins,
    reach,
)

Array = npt.NDArray[np.float64]

logger = logging.getLogger(__name__)

CANDIDATES = ("full", "tail")
FULL, TAIL = 0, 1


@dataclass(frozen=True)
class Obstacle:
    """A lost vehicle's predicted motion and the floor [m] the certificate requires from it,
    one per step, both over the certificate's length."""

    motion: Motion
    floor: Array


def certificate_length(
    motions: Sequence[Motion], horizon: int, dt: float, max_acc: float,
    also: tuple[int, int] = (0, 0),
) -> int:
    """Steps the certificate covers: the horizon, then braking until every motion is at rest,
    then one step at rest (from where the distances stay constant). `also` is the (longest,
    steps to rest) of motions counted elsewhere (`CommittedMotions.extent`)."""
    rest = max([also[1], *(m.steps_to_rest(dt, max_acc) for m in motions)])
    longest = max([also[0], *(m.steps for m in motions)])
    return max(horizon, longest) + rest + 1


def committed_part(
    X: Stack, against: Pairs, dt: float,
    failsafe: FailsafePairs | None = None, reach_x: Reach | None = None,
    talking: Collection[int] = (),
) -> tuple[Array, Array]:
    """The margins (V, J) [m] of V stacked plans X against each committed motion, and by
    each pair's planes; with `failsafe` (and the plans' `reach_x`) the least of those and of
    their envelopes' (planner/safety/failsafe.py), the planes' only for the drones not
    `talking` (a talking pair under failsafes keeps from Finals, not planes: `margins`)."""
    vs_tail = _many(X, against.T, against.floor, dt)
    gap = plane_gap(Motion(*(x[:, None] for x in X)), against.normal, against.mid, 1.0, dt)
    planes = 2.0 * (gap - 0.5 * against.floor).min(axis=-1)
    if failsafe is not None and reach_x is not None:
        vs_tail = np.minimum(vs_tail, envelope_margins(reach_x, failsafe.committed,
                                                       failsafe.floor, failsafe.swap))
        silent = np.flatnonzero([j not in talking for j in against.others])
        if silent.size:
            planes[:, silent] = np.minimum(planes[:, silent], plane_margins(
                reach_x, against.normal[silent], failsafe.offset[silent],
                failsafe.floor[silent]))
    return vs_tail, planes


def margins(
    full: Motion,
    tail: Motion,
    against: Pairs,
    finals: Mapping[int, Motion],
    obstacles: Sequence[Obstacle],
    dt: float,
    blocking: list[int] | None = None,
    part: tuple[Array, Array] | None = None,
    failsafe: FailsafePairs | None = None,
    reaches: tuple[Reach, Reach] | None = None,
    yields: tuple[int, Collection[int]] | None = None,
) -> tuple[float, float]:
    """The margins [m] of the full plan and of the tail: certified when >= 0.

    Args:
        full: The drone's full plan, of the certificate's length L like every motion here.
        tail: Its committed motion.
        against: The other drones (`pairs`).
        finals: The full plans of the drones whose Final arrived.
        obstacles: Lost vehicles.
        dt: Step T [s].
        blocking: If given, receives the drones whose committed motion the full plan fails.
        part: `committed_part` of the full plan, (J,) each, if already computed.
        failsafe: The pairs under the vehicles' failsafes (None: none is modelled).
        reaches: With `failsafe`, the `Reach` of the full plan and of `finals` (in the
            order of `against.others`).
        yields: With the failsafes modelled, this drone's index and its neighbours of the
            round: to those of a lower index it yields (their Final must have arrived and be
            kept from), to those of a higher index it does not (the module docstring).
    """
    margin = math.inf
    others = against.others
    x = stack_motions([full])
    if others:
        fs = failsafe if failsafe is not None and reaches is not None else None
        if part is None:
            vs_tail, planes = (p[0] for p in committed_part(
                x, against, dt, fs, None if reaches is None else reaches[0],
                () if yields is None else yields[1]))
        else:
            vs_tail, planes = part
        best = planes.copy()
        heard = [k for k, j in enumerate(others) if j in finals]
        full_of: dict[int, float] = {}
        if heard:
            F = stack_motions([finals[others[k]] for k in heard])
            vs_full = _many(x, F, against.floor[heard], dt)[0]
            if fs is not None and reaches is not None:
                xr, fr = reaches
                vs_full = np.minimum(
                    vs_full, envelope_margins(xr, fr, fs.floor[heard], fs.swap[heard])[0])
            best[heard] = np.maximum(planes[heard], vs_full)
            full_of = {others[k]: float(m) for k, m in zip(heard, vs_full)}
        if yields is not None:
            me, talking = yields
            heard_set = {others[k] for k in heard}
            for k, j in enumerate(others):
                if j in talking:
                    # The lower index goes first; the higher keeps from its Final, or waits.
                    best[k] = math.inf if me < j else (
                        full_of[j] if j in heard_set else -math.inf)
                    if me > j and best[k] < -CERTIFICATE_TOLERANCE and blocking is not None:
                        blocking.append(j)
        margin = float(np.minimum(vs_tail, best).min())
        if blocking is not None:
            blocking.extend(others[k] for k in np.flatnonzero(vs_tail < -CERTIFICATE_TOLERANCE))
    if obstacles:
        margin = min(margin, float(_vs_obstacles(x, obstacles, dt)[0]))
    return margin, float(_vs_obstacles(stack_motions([tail]), obstacles, dt)[0])


_EPS = 1e-9

PRUNE = 0.25
"""[m] A pair whose looser bound (`clearance_floor`) clears its floor by this much everywhere
takes that bound as its margin, without the exact one: a lower bound as well, and far from
any decision (a margin decides only by its sign)."""


def _many(x: Stack, y: Stack, floor: Array, dt: float) -> Array:
    """Smallest excess (V, J) [m] of the distance of each of V motions x over each of J
    motions y's floor (J, L): a lower bound, exact as `clearance_margin` where it is near 0."""
    V, J, L = x[0].shape[0], y[0].shape[0], floor.shape[-1]
    dp, dv, da = (np.broadcast_to(a[:, None] - b[None], (V, J, *b.shape[1:]))
                  for a, b in zip(x, y))
    dp, dv = dp[..., :-1, :], dv[..., :-1, :]
    floor = np.broadcast_to(floor, (V, J, L))
    out = (clearance_floor(dp, dv, da, dt) - floor).min(axis=-1)
    near = out < PRUNE
    if near.any():
        out[near] = clearance_margin(dp[near], dv[near], da[near], dt, floor[near]).min(axis=-1)
    return out


def _vs_obstacles(x: Stack, obstacles: Sequence[Obstacle], dt: float) -> Array:
    """Smallest excess (V,) [m] of each of V motions over every lost vehicle's floor."""
    if not obstacles:
        return np.full(x[0].shape[0], math.inf)
    y = stack_motions([ob.motion for ob in obstacles])
    return _many(x, y, np.stack([ob.floor for ob in obstacles]), dt).min(axis=1)


class Certifier:
    """One drone's certificate for one round: its pairs and committed part are computed once
    per certificate length and plan, and shared by the pre-Final check and the certificate."""

    def __init__(
        self, index: int, config: PlannerConfig, committed: CommittedMotions,
        others: Sequence[int], lost: LostVehicles | None, margins: Array | None = None,
    ) -> None:
        self.index = index
        self.config = config
        self.committed = committed
        self.others = list(others)
        self.lost = lost
        # each pair's separation [m]: min_separation and the pair's margins (ReplanRequest)
        self.separations = config.min_separation + (
            np.zeros(len(self.others)) if margins is None else np.asarray(margins, float))
        # The flight area (planner/safety/area.py): a plan that leaves it is not certified.
        self.area = AreaCheck(config.world, config.dt)
        self._pairs: dict[int, Pairs] = {}
        self._failsafe: dict[int, FailsafePairs | None] = {}
        self._part: tuple[int, Array, tuple[Array, Array]] | None = None
        self.envelope = committed.envelope(index)
        # The lost vehicles' motions, their extent and, per length, their obstacles: the
        # same for every check of the round (a silent drone is hundreds of them).
        q = 0 if lost is None else lost.positions.shape[0]
        self._lost = [lost.motion(k, config.dt) for k in range(q)] if lost is not None else []
        self._lost_extent = (
            max((m.steps for m in self._lost), default=0),
            max((m.steps_to_rest(config.dt, config.max_acc) for m in self._lost), default=0),
        )
        self._obstacles: dict[int, list[Obstacle]] = {}

    def _setup(
        self, plans: Sequence[Motion], finite: Sequence[bool], more: Sequence[Motion] = ()
    ) -> tuple[int, Motion, Pairs, list[Obstacle]]:
        """The certificate's length for `plans` (the finite ones) and `more`, this drone's
        tail, its pairs and the lost vehicles, all over that length."""
        cfg = self.config
        dt, a = cfg.dt, cfg.max_acc
        ok = [m for m, f in zip(plans, finite) if f]
        extent = self.committed.extent
        also = (max(extent[0], self._lost_extent[0]), max(extent[1], self._lost_extent[1]))
        length = certificate_length([*ok, *more], cfg.horizon, dt, a, also)
        extended = self.committed.extended(length)
        tail = extended[self.index]
        if length not in self._pairs:
            T = self.committed.stacked(length, self.others)
            self._pairs[length] = against = pairs(
                self.index, tail, self.others, T, self.separations, dt,
            )
            fs = None
            if self.committed.failsafes and self.others:
                fs = failsafe_pairs(
                    self.index, tail, self.envelope, self.others,
                    committed_reach(self.committed, length, self.others, dt),
                    against.mid, against.normal, self.separations, dt,
                )
            self._failsafe[length] = fs
        if length not in self._obstacles:
            floors: Sequence[Array] = (
                [] if self.lost is None else list(self.lost.floors(length, cfg)))
            self._obstacles[length] = [Obstacle(m.extended(length, dt, a), f)
                                       for m, f in zip(self._lost, floors)]
        return length, tail, self._pairs[length], self._obstacles[length]

    def margins(
        self, own: Motion, theirs: Mapping[int, Motion], blocking: list[int] | None = None,
        neighbours: Collection[int] = (),
    ) -> tuple[float, float]:
        """`margins` of plan `own` (N steps) against the others' committed motions and the
        full plans `theirs` (those whose Final arrived) of the round's `neighbours`."""
        cfg = self.config
        dt, a = cfg.dt, cfg.max_acc
        finite = _finite(own)
        if not finite:
            logger.warning("agent %d: non-finite plan", self.index)
        length, tail, against, obstacles = self._setup([own], [finite], list(theirs.values()))
        full = own.extended(length, dt, a) if finite else tail
        fs = self._failsafe.get(length)
        xr = reach([full], [self.envelope], dt) if fs is not None else None
        part = None
        if against.others:
            if self._part is None or self._part[0] != length or self._part[1] is not own.positions:
                vs_tail, planes = committed_part(stack_motions([full]), against, dt, fs, xr,
                                                 neighbours)
                self._part = (length, own.positions, (vs_tail[0], planes[0]))
            part = self._part[2]
        theirs = {j: m.extended(length, dt, a) for j, m in theirs.items()}
        reaches = None
        if fs is not None and xr is not None:
            heard = [j for j in against.others if j in theirs]
            fr = reach([theirs[j] for j in heard], [self.committed.envelope(j) for j in heard],
                       dt) if heard else xr.rows([])
            reaches = (xr, fr)
        yields = (self.index, set(neighbours)) if fs is not None else None
        out = margins(full, tail, against, theirs, obstacles, dt, blocking, part, fs, reaches,
                      yields)
        if self.area.active and finite:
            world = float(self.area.margins(stack_motions([full]), stack_motions([tail]))[0])
            out = (min(out[0], world), out[1])
        return out if finite else (-math.inf, out[1])

    @property
    def checks_world(self) -> bool:
        """Whether the flight area bounds this drone's plans (then every plan is checked,
        alone or not)."""
        return self.area.active

    def before_finals(
        self, plans: Sequence[Motion], pending: Collection[int],
        blocking: list[int] | None = None,
    ) -> Array:
        """For each of `plans` (N steps), its margin [m] from what needs no message: the
        others' committed motions, the planes of the drones not in `pending`, lost vehicles;
        all plans at once (a non-finite plan gets -inf). `blocking` receives the drones
        whose committed motion blocks the first plan."""
        cfg = self.config
        finite = [_finite(m) for m in plans]
        length, tail, against, obstacles = self._setup(plans, finite)
        motions = [m.extended(length, cfg.dt, cfg.max_acc) if f else tail
                   for m, f in zip(plans, finite)]
        X = stack_motions(motions)
        fs = self._failsafe.get(length)
        xr = reach(motions, [self.envelope] * len(motions), cfg.dt) if fs is not None else None
        out = np.full(len(plans), math.inf)
        if against.others:
            vs_tail, planes = committed_part(X, against, cfg.dt, fs, xr, pending)
            # The certificate reuses this part when the first plan is the one sent.
            self._part = (length, plans[0].positions, (vs_tail[0], planes[0].copy()))
            if blocking is not None:
                blocking.extend(against.others[k] for k in
                                np.flatnonzero(vs_tail[0] < -CERTIFICATE_TOLERANCE))
            planes[:, [j in pending for j in against.others]] = math.inf
            out = np.minimum(vs_tail, planes).min(axis=-1)
        out = np.minimum(out, _vs_obstacles(X, obstacles, cfg.dt))
        if self.area.active:
            out = np.minimum(out, self.area.margins(X, stack_motions([tail])))
        return np.where(finite, out, -math.inf)


def _finite(m: Motion) -> bool:
    return bool(np.isfinite(m.positions).all() and np.isfinite(m.accelerations).all())


def choose(margins: Sequence[float]) -> tuple[int, bool]:
    """The candidate to fly and whether it is certified: the first certified one; with none,
    the one of larger margin (a tie to the tail)."""
    for k, margin in enumerate(margins):
        if margin >= -CERTIFICATE_TOLERANCE:
            return k, True
    return max(range(len(margins)), key=lambda k: (margins[k], k)), False
