"""The planning side of the failsafe certificate: what the round's plans should respect so that
the certificate (planner/safety/certificate.py), which also holds when any vehicles switch to
their failsafe braking (planner/safety/braking.py), passes them. A guide for the ADMM, from the
round's linearisation and committed motions; the certificate decides.

Three things, each as a constraint the ADMM already has a place for (so the centralised
baseline, which reads the agents' constraints, gets them too):

- Spacing (planner/agents/coupling.py): each coupled pair's separation is raised by
  `SPACING_MARGIN` and the larger of both envelopes' widths about their paths
  (`envelope_radius`: tube and braking capsules' radii) and how far both reach along the
  pair's line (`envelope_extent`, at most `CAP`), each from its linearisation trajectory: a
  fast pair closing in keeps the room its braking needs, which tilts head-on pairs onto
  lanes early, while pairs side by side or moving apart are asked for their widths only.
  Each separating plane's half is raised by the drone's own width
  (planner/safety/constraints.py).
- Stops (`stop_obstacles`): a vehicle that brakes stays where it stopped, so the places the
  others' committed motions can stop at are obstacles for every later step of a plan (never
  pushing it: at most as far as it is from them now).
- Speed (`speed_allowed`): the braking reach grows with speed (about speed * delay plus the
  jerk-limited stop). A drone heading for others' committed paths is slowed, by moving its
  reference nearer (planner/agents/agent.py), to the speed whose reach fits before them.

Each is bounded: a requirement that grows with the speed of the drone it moves (the reach of
stops left behind, the width of a fast turning drone) pushes pairs apart without end, since
the ADMM separates them by speeding them up. Only braking capsules entered within `RECENT`
count towards a step's reach and width, and widths are at most `WIDTH_CAP`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from planner.config import BrakingEnvelope
from planner.safety.braking import decel_along, stop_reach
from planner.safety.plan_envelope import PlanEnvelope, plan_envelope

Array = npt.NDArray[np.float64]

RECENT = 1.0
"""[s] The braking capsules counted in a step's width: those entered at most this long before."""

WIDTH_CAP = 0.15
"""[m] At most this much width per drone: a wide envelope (fast, turning) asks the pair to
separate faster than it can, which speeds it up and widens it further; the speed limit and
the certificate deal with fast drones."""

STEADY_GAIN = 0.46
"""[1/s] The prediction QP's steady speed per metre of reference ahead (the seed's weights: a
reference 1 m ahead, replanned every second, holds 0.46 m/s; tests/test_spacing.py measures
it)."""

_NEVER = -1e6
"""[m] The separation of a step no capsule is occupied at (a row that never binds)."""


@functools.lru_cache(maxsize=512)
def _envelope(positions: bytes, velocity: bytes, count: int, envelope: BrakingEnvelope,
              dt: float) -> PlanEnvelope:
    """The envelope of a linearisation trajectory (velocities and accelerations from its
    positions' differences), once per process for every agent that plans against it."""
    p = np.frombuffer(positions).reshape(count, 3)
    v0 = np.frombuffer(velocity)
    v = np.vstack([v0[None], np.diff(p, axis=0) / dt])  # (N + 1, 3)
    return plan_envelope(p, v, np.diff(v, axis=0) / dt, dt, envelope)


def trajectory_envelope(positions: Array, velocity: Array, envelope: BrakingEnvelope,
                        dt: float) -> PlanEnvelope:
    """The `PlanEnvelope` of a linearisation trajectory `positions` (N + 1, 3) [m] starting at
    `velocity` (3,) [m/s] (memoised: each drone's is used by all its neighbours)."""
    p = np.ascontiguousarray(positions, dtype=float)
    return _envelope(p.tobytes(), np.asarray(velocity, float).tobytes(), p.shape[0], envelope,
                     float(dt))


_EXTENT_FIELDS = ("tube_start", "tube_end", "tube_radius", "start", "end", "radius",
                  "active_from")


def _stack(positions: Array, velocities: Array, envelopes: Sequence[BrakingEnvelope | None],
           dt: float) -> tuple[dict[str, Array] | None, npt.NDArray[np.bool_]]:
    """What `envelope_extent` reads of the `PlanEnvelope`s of J linearisation trajectories
    (J, N + 1, 3), stacked (J, N, ...) (zeros for those without a model), and which have
    one."""
    have = np.array([e is not None for e in envelopes], dtype=bool)
    if not have.any():
        return None, have
    rows = [trajectory_envelope(p, v, e, dt) if e is not None else None
            for p, v, e in zip(positions, velocities, envelopes)]
    some = next(r for r in rows if r is not None)
    return {f: np.stack([getattr(r if r is not None else some, f) for r in rows])
            for f in _EXTENT_FIELDS}, have


@functools.lru_cache(maxsize=512)
def _width(positions: bytes, velocity: bytes, count: int, envelope: BrakingEnvelope,
           dt: float) -> Array:
    e = _envelope(positions, velocity, count, envelope, dt)
    n = count - 1
    recent = int(round(RECENT / dt))
    steps = np.arange(n)[:, None]
    occupied = (steps >= e.active_from[None, :]) & (steps <= e.active_from[None, :] + recent)
    caps = np.where(occupied, e.radius[None, :], 0.0).max(axis=-1)
    out = np.minimum(np.maximum(e.tube_radius, caps), WIDTH_CAP)
    return np.concatenate([out, out[-1:]])


def envelope_radius(positions: Array, velocities: Array,
                    envelopes: Sequence[BrakingEnvelope | None], dt: float) -> Array:
    """(J, N + 1) [m] how wide the envelopes of J trajectories `positions` (J, N + 1, 3)
    (starting at `velocities` (J, 3)) are about their paths at each step: the larger of each
    tube's radius and the radii of the braking capsules entered within `RECENT`, at most
    `WIDTH_CAP`; zeros without a model (memoised per trajectory)."""
    J, n1 = positions.shape[:2]
    out = np.zeros((J, n1))
    for q, (p, v, e) in enumerate(zip(positions, velocities, envelopes)):
        if e is not None:
            p = np.ascontiguousarray(p, dtype=float)
            out[q] = _width(p.tobytes(), np.asarray(v, float).tobytes(), n1, e, float(dt))
    return out


def envelope_extent(positions: Array, velocities: Array,
                    envelopes: Sequence[BrakingEnvelope | None], directions: Array,
                    dt: float) -> Array:
    """How far [m] the envelopes of J trajectories `positions` (J, N + 1, 3) (starting at
    `velocities` (J, 3)) reach beyond positions[j, n] along the unit vectors `directions`
    (J, N + 1, 3), at each step n: (J, N + 1); zeros without a model.

    The pieces counted at step n are its tube and the braking capsules entered within
    `RECENT` (a stop left behind is a place, not a spacing: as a spacing it would grow as
    the drone flies on, and push the pair apart without end). Velocities and accelerations
    are the positions' differences (a linearisation trajectory carries no more)."""
    J, n1 = positions.shape[:2]
    e, have = _stack(positions, velocities, envelopes, dt)
    if e is None:
        return np.zeros((J, n1))
    n = n1 - 1
    x = positions[:, :-1]
    d = directions[:, :n]  # (J, N, 3)
    base = (d * x).sum(-1)  # (J, N)
    tube = np.maximum((d * e["tube_start"]).sum(-1), (d * e["tube_end"]).sum(-1)) \
        + e["tube_radius"] - base
    ends = np.maximum(np.einsum("jnc,jkc->jnk", d, e["start"]),
                      np.einsum("jnc,jkc->jnk", d, e["end"])) + e["radius"][:, None, :]
    recent = int(round(RECENT / dt))
    steps = np.arange(n)[None, :, None]
    act = e["active_from"][:, None, :]
    occupied = (steps >= act) & (steps <= act + recent)
    caps = np.where(occupied, ends, -np.inf).max(axis=-1) - base
    out = np.where(have[:, None], np.maximum(np.maximum(tube, caps), 0.0), 0.0)
    return np.concatenate([out, out[:, -1:]], axis=1)


CAP = 1.0
"""[m] At most this much reach is added to a pair's separation along its line (a pair that
cannot keep more apart is slowed instead, `speed_allowed`)."""

SPACING_MARGIN = 0.05
"""[m] Added to the separation of every pair with a failsafe model: the certificate judges
whole steps of capsules, the ADMM samples of linearised constraints (with less, near-misses of
a few centimetres made half the fallbacks of circle8_swap)."""


Capsules = tuple[Array, Array, Array, npt.NDArray[np.int64], npt.NDArray[np.int64]]
"""Braking and stop capsules: start, end (K, 3) [m], radius (K,) [m], the first and the last
step each is occupied (K,), (K,)."""


def stop_obstacles(p_bar: Array, width: Array, others: list[Capsules],
                   delta: float) -> tuple[Array, Array, Array]:
    """Constraints eta(n)' (w(n) - o(n)) >= delta(n), n = 1..N, that keep a plan near its
    linearisation trajectory `p_bar` (N + 1, 3), of envelope width `width` (N + 1,), clear of
    other drones' braking and stop capsules (one `Capsules` each): per drone and step n, the
    capsule occupied then that is nearest to p_bar(n), its nearest point o(n), the normal from it
    to p_bar(n), and delta plus both widths, but not more than the drone is from o(n) along
    it now. Returns eta, o (Q, N, 3), delta (Q, N)."""
    n = p_bar.shape[0] - 1
    if not others:
        return np.zeros((0, n, 3)), np.zeros((0, n, 3)), np.zeros((0, n))
    x = p_bar[1:]
    steps = np.arange(1, n + 1)
    etas, points, deltas = [], [], []
    for start, end, radius, active, until in others:
        e = end - start
        ee = np.maximum((e * e).sum(-1), 1e-18)
        t = np.clip(((x[:, None] - start[None]) * e[None]).sum(-1) / ee[None], 0.0, 1.0)
        closest = start[None] + t[..., None] * e[None]  # (N, K, 3)
        gap = np.linalg.norm(x[:, None] - closest, axis=-1) - radius[None]
        occupied = (steps[:, None] >= np.minimum(active, n)[None, :]) \
            & (steps[:, None] <= until[None, :])
        gap = np.where(occupied, gap, np.inf)
        k = gap.argmin(axis=1)
        o = closest[np.arange(n), k]
        d = x - o
        norm = np.linalg.norm(d, axis=-1, keepdims=True)
        eta = np.where(norm > 1e-9, d / np.maximum(norm, 1e-9), np.array([1.0, 0.0, 0.0]))
        ok = np.isfinite(gap[np.arange(n), k])
        # Never further than the drone is now (along the normal): an obstacle it is in
        # already must not push it out at full effort, only keep it from coming nearer.
        now = ((p_bar[0] - o) * eta).sum(-1)
        need = np.minimum(delta + radius[k] + width[1:], np.maximum(now, 0.0))
        etas.append(eta)
        points.append(o)
        deltas.append(np.where(ok, need, _NEVER))
    return np.stack(etas), np.stack(points), np.stack(deltas)


def braking_reach(speed: Array, envelope: BrakingEnvelope, decel: float | Array) -> Array:
    """[m] How far a vehicle at `speed` [m/s] moves once its setpoints stop: the delay, then
    the model's stop (its acceleration held at zero)."""
    return np.asarray(speed * envelope.delay + stop_reach(speed, 0.0, decel, envelope.jerk))


def free_distance(p0: Array, direction: Array, points: Array, clearance: Array) -> float:
    """[m] How far a drone at p0 (3,) can go along the unit `direction` before it comes within
    `clearance` (J,) [m] of any of the other drones' `points` (J, S, 3); inf when none lies
    ahead."""
    d = points - p0
    along = (d * direction).sum(-1)  # (J, S)
    across2 = (d * d).sum(-1) - along * along
    c2 = clearance[:, None] ** 2
    hit = along - np.sqrt(np.maximum(c2 - across2, 0.0))
    # Points it moves away from, or is within the clearance of already (the ADMM's pair
    # constraints keep those), do not limit it.
    ahead = (across2 < c2) & (along > 0.0) & ((d * d).sum(-1) > c2)
    return float(np.where(ahead, np.maximum(hit, 0.0), np.inf).min(initial=np.inf))


def speed_allowed(p0: Array, direction: Array, points: Array, clearance: Array,
                  envelope: BrakingEnvelope | None) -> float:
    """[m/s] The speed whose braking reach along `direction` (`braking_reach`) fits in the
    `free_distance` to the other drones' `points` (inf without a model or with nothing
    ahead)."""
    if envelope is None or points.shape[0] == 0:
        return math.inf
    free = free_distance(p0, direction, points, clearance)
    if not math.isfinite(free):
        return math.inf
    decel = float(decel_along(direction, envelope))
    lo, hi = 0.0, 1.0
    while braking_reach(np.array(hi), envelope, decel) < free and hi < 64.0:
        lo, hi = hi, 2.0 * hi
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if braking_reach(np.array(mid), envelope, decel) < free else (lo, mid)
    return lo
