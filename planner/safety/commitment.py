"""What every drone knows of every other without a message: the committed plans.

The safety argument of a round (README, "The guarantee") rests on one invariant: the plans the
fleet is flying when a round starts (the *committed* plans, `ReplanRequest.flown`, each
extended by braking to rest and holding there) are pairwise at least their floor apart. Every
drone can compute every other drone's committed motion from the request alone, so a pair that
exchanges no message this round still shares:

- the committed motions T_i and T_j (the flown plan re-timed to t0, or braking from the
  measured state when there is none);
- the pair's floor f_ij(k) = min(delta, clearance(T_i, T_j)(k)), what the certificate demands:
  delta for every pair whose committed plans keep it, and "never closer than the committed
  plans bring you" for a pair that started closer (close starts, fast head-on starts);
- a separating plane per step: the normal n_k of T_lo(k) - T_hi(k) and the mid-motion
  m(t) = (T_lo(t) + T_hi(t)) / 2. A drone whose plan keeps f_ij(k) / 2 on its own side of
  (n_k, m(t)) over the whole step is at least f_ij(k) from any plan of the other drone that
  does the same, whatever that plan is: n_k' (x_i - x_j) >= f_ij(k) implies |x_i - x_j| >=
  f_ij(k).

Both drones of a pair compute these from the same floats, the difference of the two committed
motions (`pairs`), which only changes sign between them; a negated float is exact, and the
norms, floors and mid-motion do not depend on the sign. So both get exactly the same planes
(normals of opposite orientation) and floors.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.admm.model import DoubleIntegrator, brake_inputs
from planner.config import BrakingEnvelope, PlannerConfig
from planner.protocol.messages import Final
from planner.protocol.plan import ReplanRequest
from planner.safety.continuous import clearance, clearance_floor, norms

Array = npt.NDArray[np.float64]

_EPS = 1e-9


@dataclass(frozen=True)
class Motion:
    """A zero-order-hold motion sampled every dt.

    Attributes:
        positions: (L + 1, 3) [m]; velocities: (L + 1, 3) [m/s]; accelerations: (L, 3)
            [m/s^2], accelerations[k] held over [kT, (k + 1)T).
    """

    positions: Array
    velocities: Array
    accelerations: Array

    @property
    def steps(self) -> int:
        return int(self.accelerations.shape[0])

    def steps_to_rest(self, dt: float, max_acc: float) -> int:
        """Steps of braking at `max_acc` [m/s^2] per axis that bring the end to rest."""
        speed = float(np.abs(self.velocities[-1]).max())
        return int(math.ceil(speed / (max_acc * dt) - 1e-9))

    def extended(self, steps: int, dt: float, max_acc: float) -> Motion:
        """This motion followed by braking to rest at `max_acc` per axis (then holding), to
        `steps` steps in all (no change when it is that long already)."""
        pad = steps - self.steps
        if pad <= 0:
            return self
        cache = self.__dict__.setdefault("_memo", {})  # a memo: the motion is immutable
        key = (steps, dt, max_acc)
        if key in cache:
            return cache[key]
        cache[key] = out = self._braked(pad, dt, max_acc)
        return out

    def _braked(self, pad: int, dt: float, max_acc: float) -> Motion:
        u = brake_inputs(self.velocities[-1], pad, dt, max_acc)
        p, v = DoubleIntegrator(dt, exact=True).simulate(
            self.positions[-1], self.velocities[-1], u
        )
        return Motion(
            np.vstack([self.positions, p[1:]]),
            np.vstack([self.velocities, v[1:]]),
            np.vstack([self.accelerations, u]),
        )


def braking_motion(p0: Array, v0: Array, config: PlannerConfig) -> Motion:
    """Stop from (p0, v0) as fast as the acceleration bound allows, over the horizon."""
    u = brake_inputs(v0, config.horizon, config.dt, config.max_acc)
    p, v = DoubleIntegrator(config.dt, exact=True).simulate(p0, v0, u)
    return Motion(p, v, u)


def committed_motions(request: ReplanRequest, config: PlannerConfig) -> dict[int, Motion]:
    """The committed motion of every active drone of `request`, over the horizon.

    A drone's flown plan re-timed to the request's t0 (padded by braking), or braking from its
    measured state when the request has no plan for it that still covers t0.
    """
    out: dict[int, Motion] = {}
    flown = request.flown
    for j in range(request.size):
        if not request.is_active(j):
            continue
        plan = flown[j] if flown is not None else None
        if plan is not None and plan.t_end > request.t0 + 1e-9:
            s = plan.shifted(request.t0, config.max_acc)
            out[j] = Motion(s.positions, s.velocities, s.accelerations)
        else:
            out[j] = braking_motion(
                np.asarray(request.positions[j], float),
                np.asarray(request.velocities[j], float),
                config,
            )
    return out


class CommittedMotions(dict[int, Motion]):
    """The committed motions of a request (the same for every agent: computed once per
    process), and their extensions and stacks by length (memoised once per length for all
    the agents of the process)."""

    def __init__(self, motions: dict[int, Motion], config: PlannerConfig,
                 envelopes: Sequence[BrakingEnvelope | None] | None = None) -> None:
        super().__init__(motions)
        self._config = config
        self._envelopes = tuple(envelopes) if envelopes is not None else ()
        #: (longest, most steps to rest) of the motions, for the certificate's length.
        self.extent = (
            max((m.steps for m in motions.values()), default=0),
            max((m.steps_to_rest(config.dt, config.max_acc) for m in motions.values()),
                default=0),
        )
        self._extended: dict[int, dict[int, Motion]] = {}
        self._stacks: dict[int, tuple[dict[int, int], Stack]] = {}

    def envelope(self, j: int) -> BrakingEnvelope | None:
        """Drone j's failsafe model (`ReplanRequest.braking`), None without one."""
        return self._envelopes[j] if j < len(self._envelopes) else None

    @property
    def failsafes(self) -> bool:
        """Whether any drone has a failsafe model (planner/safety/failsafe.py)."""
        return any(e is not None for e in self._envelopes)

    def extended(self, length: int) -> dict[int, Motion]:
        """Every motion extended to `length` steps (Motion.extended), once per length for
        all the agents of a process (read only)."""
        out = self._extended.get(length)
        if out is None:
            cfg = self._config
            out = {j: m.extended(length, cfg.dt, cfg.max_acc) for j, m in self.items()}
            self._extended[length] = out
        return out

    def stacked(self, length: int, drones: Sequence[int]) -> Stack:
        """The motions of `drones` extended to `length` steps, stacked in that order (taken
        from one stack of all the motions per length: each agent of a 100-drone fleet
        stacks 99 of them twice a round otherwise)."""
        hit = self._stacks.get(length)
        if hit is None:
            ext = self.extended(length)
            hit = ({j: k for k, j in enumerate(ext)}, stack_motions(list(ext.values())))
            self._stacks[length] = hit
        rows, full = hit
        take = [rows[j] for j in drones]
        return full[0][take], full[1][take], full[2][take]


_last: list[tuple[ReplanRequest, PlannerConfig, CommittedMotions]] = []


def committed_for(request: ReplanRequest, config: PlannerConfig) -> CommittedMotions:
    """committed_motions of `request`, computed once for all the agents of a process."""
    for req, cfg, out in _last:
        if req is request and cfg == config:
            return out
    out = CommittedMotions(committed_motions(request, config), config, request.braking)
    _last[:] = [(request, config, out)]
    return out


_finals: dict[int, tuple[object, Motion]] = {}


def final_motion(final: Final) -> Motion:
    """A Final's plan as a Motion, one object per Final (and so one extension per length) for
    all the agents of a process that receive it."""
    hit = _finals.get(id(final))
    if hit is not None and hit[0] is final:
        return hit[1]
    if len(_finals) > 4096:
        _finals.clear()
    motion = Motion(*final.full)
    _finals[id(final)] = (final, motion)  # holding `final` keeps its id from being reused
    return motion


Stack = tuple[Array, Array, Array]
"""Positions, velocities, accelerations of V motions, stacked: (V, L + 1, 3), ..., (V, L, 3)."""


def stack_motions(motions: Sequence[Motion]) -> Stack:
    """Motions of one length, stacked."""
    return (np.stack([m.positions for m in motions]),
            np.stack([m.velocities for m in motions]),
            np.stack([m.accelerations for m in motions]))


@dataclass(frozen=True)
class Pairs:
    """One drone's pairs with other drones J, all at once over L steps (the certificate's
    length, or the horizon for planning): their committed motions T (stacked (J, L + 1, 3)
    ...), the pairs' floors f (J, L) [m], and the separating planes' normals (J, L, 3),
    oriented to this drone's side, and mid-motions."""

    others: tuple[int, ...]
    T: tuple[Array, Array, Array]
    floor: Array
    normal: Array
    mid: Motion


def pairs(
    index: int, tail: Motion, others: Sequence[int], T: Stack, delta: float | Array, dt: float
) -> Pairs:
    """The floors and planes of `index` (committed motion `tail`) against drones `others`,
    whose committed motions of the same length are stacked in `T` (tail - T_j is the
    canonical T_lo - T_hi up to a sign, which changes no value used here); `delta` [m] is
    every pair's separation, or each pair's (J,) (`ReplanRequest.pair_margins`)."""
    others = tuple(others)
    own = stack_motions([tail])
    if not others:  # a drone alone: nothing to be certified against
        p, v, a = (x[:0] for x in own)
        return Pairs(others, (p, v, a), np.zeros((0, tail.steps)), p[:, :-1], Motion(p, v, a))
    d_p, d_v, d_a = (x - y for x, y in zip(own, T))
    # A pair whose looser bound keeps delta over every step has the floor delta: the exact
    # bound is computed only for the others (in a large fleet, most pairs are far apart).
    d = np.broadcast_to(np.asarray(delta, float), (len(others),))[:, None]
    floor = np.array(np.broadcast_to(d, d_a.shape[:2]))
    near = np.flatnonzero((clearance_floor(d_p[:, :-1], d_v[:, :-1], d_a, dt) < d).any(-1))
    if near.size:
        floor[near] = np.minimum(
            d[near], clearance(d_p[near, :-1], d_v[near, :-1], d_a[near], dt))
    norm = norms(d_p[:, :-1])[..., None]
    sign = np.array([1.0 if index < j else -1.0 for j in others])[:, None, None]
    north = np.array([1.0, 0.0, 0.0])
    normal = np.where(norm > _EPS, d_p[:, :-1] / np.maximum(norm, _EPS), sign * north)
    mid = Motion(*(0.5 * (x + y) for x, y in zip(own, T)))
    return Pairs(others, T, floor, normal, mid)


def plane_gap(x: Motion, normal: Array, mid: Motion, sign: float, dt: float) -> Array:
    """Exact smallest signed distance (..., L) [m] of motion x from the planes over each step
    (motions and normals may carry leading axes that broadcast).

    Over step k, sign * n_k' (x(s) - m(s)) is a quadratic in s in [0, T]; its minimum is at an
    end or at the vertex. `sign` is +1 for the pair's lower index, -1 for the higher.
    """
    g0 = sign * np.sum(normal * (x.positions[..., :-1, :] - mid.positions[..., :-1, :]), axis=-1)
    g1 = sign * np.sum(normal * (x.velocities[..., :-1, :] - mid.velocities[..., :-1, :]),
                       axis=-1)
    g2 = sign * np.sum(normal * (x.accelerations - mid.accelerations), axis=-1)
    end = g0 + g1 * dt + 0.5 * g2 * dt * dt
    s = np.where(g2 > _EPS, np.clip(-g1 / np.where(g2 > _EPS, g2, 1.0), 0.0, dt), 0.0)
    vertex = g0 + g1 * s + 0.5 * g2 * s * s
    return np.asarray(np.minimum(np.minimum(g0, end), vertex))
