"""Pairs of failsafe envelopes (planner/safety/braking.py) as capsules: how close the places
a drone can be in once its failsafe takes over come to the other drones' and to the
separating planes.

A drone flying a plan of L steps (its `PlanEnvelope`) is, during step n, either in that step's
tube (on its plan or in a delay: a capsule that holds during step n only) or in the braking
capsule of a switch step k with `active_from[k]` <= n, which it never leaves. Two drones may
switch at any instants, so their distance is at least the least of

1. tube_i(n) vs tube_j(n), step by step (`tubes_vs_tubes`);
2. braking capsule k of i vs tube_j(n) for every step n >= active_from_i[k], and the same
   with i and j swapped (`capsules_vs_tubes`);
3. every braking capsule of i vs every one of j: both are kept once entered
   (`capsules_vs_capsules`).

The certificate's length ends with a step at rest, so its last step stands for all later
times: a capsule entered after it is checked against it.

Each function returns margins over a floor: lower bounds, exact (up to rounding) where they
matter: piece-pairs whose bounding spheres clear the floor by `PRUNE` keep that looser bound.
The failsafe floors of a pair are computed by both of its drones from the same floats (their
committed motions) with every piece-pair's arguments in one order (braking capsules first,
else the lower index first: `swap`), so both get the same values.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from planner.safety.continuous import norms

Array = npt.NDArray[np.float64]

PRUNE = 0.25
"""[m] Piece-pairs whose bounding spheres clear the floor by this take that bound as margin."""

_EPS = 1e-12


def _dot(x: Array, y: Array) -> Array:
    return np.asarray(x[..., 0] * y[..., 0] + x[..., 1] * y[..., 1] + x[..., 2] * y[..., 2])


def segment_segment_distance(p1: Array, q1: Array, p2: Array, q2: Array) -> Array:
    """Distance (...) [m] between the segments p1 -> q1 and p2 -> q2 (..., 3), exact up to
    rounding (the closest points by clamping, Ericson's Real-Time Collision Detection 5.1.9)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = _dot(d1, d1), _dot(d2, d2), _dot(d2, r)
    c, b = _dot(d1, r), _dot(d1, d2)
    first = a > _EPS
    second = e > _EPS
    safe_a, safe_e = np.where(first, a, 1.0), np.where(second, e, 1.0)
    denom = a * e - b * b
    s = np.where(denom > _EPS * np.maximum(a * e, _EPS),
                 np.clip((b * f - c * e) / np.where(denom > 0, denom, 1.0), 0.0, 1.0), 0.0)
    s = np.where(first, s, 0.0)
    # The second segment a point: the first one's closest point to it.
    s = np.where(second, s, np.where(first, np.clip(-c / safe_a, 0.0, 1.0), 0.0))
    t = np.where(second, (b * s + f) / safe_e, 0.0)
    # t outside [0, 1]: clamp it and take the first segment's closest point to that end.
    t_lo, t_hi = t < 0.0, t > 1.0
    t = np.clip(t, 0.0, 1.0)
    s_end = np.where(first, np.clip((np.where(t_hi, b, 0.0) - c) / safe_a, 0.0, 1.0), 0.0)
    s = np.where(t_lo | t_hi, s_end, s)
    return norms((p1 + s[..., None] * d1) - (p2 + t[..., None] * d2))


def _spheres(start: Array, end: Array, radius: Array) -> tuple[Array, Array]:
    return 0.5 * (start + end), 0.5 * norms(end - start) + radius


def tubes_vs_tubes(
    start: Array, end: Array, radius: Array,
    other_start: Array, other_end: Array, other_radius: Array,
    floor: npt.ArrayLike, swap: npt.NDArray[np.bool_],
) -> Array:
    """Margins (V, J) [m] of V plans' tubes (V, L, 3), (V, L, 3), (V, L) against J plans'
    tubes (J, L, ...), step by step, less the floor (broadcast to (V, J)); pair j is
    evaluated with the other's tubes first where `swap[j]`."""
    V, L = radius.shape
    J = other_radius.shape[0]
    if V == 0 or J == 0 or L == 0:
        return np.full((V, J), np.inf)
    floor = np.broadcast_to(np.asarray(floor, float), (V, J))
    c1, r1 = _spheres(start, end, radius)
    c2, r2 = _spheres(other_start, other_end, other_radius)
    loose = norms(c1[:, None] - c2[None]) - (r1[:, None] + r2[None]) \
        - floor[:, :, None]  # (V, J, L)
    near = loose < PRUNE
    if near.any():
        v, j, n = np.nonzero(near)
        flip = swap[j][:, None]
        a1, b1 = start[v, n], end[v, n]
        a2, b2 = other_start[j, n], other_end[j, n]
        exact = segment_segment_distance(np.where(flip, a2, a1), np.where(flip, b2, b1),
                                         np.where(flip, a1, a2), np.where(flip, b1, b2))
        loose[v, j, n] = exact - (radius[v, n] + other_radius[j, n]) - floor[v, j]
    return np.asarray(loose.min(axis=-1))


def capsules_vs_tubes(
    start: Array, end: Array, radius: Array, active: npt.NDArray[np.int64],
    tube_start: Array, tube_end: Array, tube_radius: Array, floor: npt.ArrayLike,
) -> Array:
    """Margins (V, J) [m] of V plans' braking capsules (V, K, 3), (V, K, 3), (V, K), first
    occupied at steps `active` (V, K), against J plans' tubes (J, L, ...) over the steps the
    capsule may be occupied, less the floor (broadcast to (V, J))."""
    V, K = radius.shape
    J, L = tube_radius.shape
    if V == 0 or J == 0 or K == 0 or L == 0:
        return np.full((V, J), np.inf)
    floor = np.broadcast_to(np.asarray(floor, float), (V, J))
    c1, r1 = _spheres(start, end, radius)  # (V, K)
    c2, r2 = _spheres(tube_start, tube_end, tube_radius)  # (J, L)
    loose = norms(c1[:, None, :, None] - c2[None, :, None, :]) \
        - (r1[:, None, :, None] + r2[None, :, None, :]) - floor[:, :, None, None]
    first = np.minimum(active, L - 1)
    occupied = np.arange(L)[None, None, None, :] >= first[:, None, :, None]
    loose = np.where(occupied, loose, np.inf)  # (V, J, K, L)
    near = loose < PRUNE
    if near.any():
        v, j, k, n = np.nonzero(near)
        exact = segment_segment_distance(start[v, k], end[v, k], tube_start[j, n],
                                         tube_end[j, n])
        loose[v, j, k, n] = exact - (radius[v, k] + tube_radius[j, n]) - floor[v, j]
    return np.asarray(loose.min(axis=(2, 3)))


def capsules_vs_capsules(
    start: Array, end: Array, radius: Array,
    other_start: Array, other_end: Array, other_radius: Array,
    floor: npt.ArrayLike, swap: npt.NDArray[np.bool_],
) -> Array:
    """Margins (V, J) [m] of every braking capsule of V plans (V, K, ...) against every one
    of J plans (J, K', ...), less the floor (broadcast to (V, J)); pair j is evaluated with
    the other's capsules first where `swap[j]`."""
    V, K = radius.shape
    J, K2 = other_radius.shape
    if V == 0 or J == 0 or K == 0 or K2 == 0:
        return np.full((V, J), np.inf)
    floor = np.broadcast_to(np.asarray(floor, float), (V, J))
    c1, r1 = _spheres(start, end, radius)
    c2, r2 = _spheres(other_start, other_end, other_radius)
    loose = norms(c1[:, None, :, None] - c2[None, :, None, :]) \
        - (r1[:, None, :, None] + r2[None, :, None, :]) - floor[:, :, None, None]
    near = loose < PRUNE
    if near.any():
        v, j, k, m = np.nonzero(near)
        flip = swap[j][:, None]
        a1, b1 = start[v, k], end[v, k]
        a2, b2 = other_start[j, m], other_end[j, m]
        exact = segment_segment_distance(np.where(flip, a2, a1), np.where(flip, b2, b1),
                                         np.where(flip, a1, a2), np.where(flip, b1, b2))
        loose[v, j, k, m] = exact - (radius[v, k] + other_radius[j, m]) - floor[v, j]
    return np.asarray(loose.min(axis=(2, 3)))


def tubes_vs_planes(
    start: Array, end: Array, radius: Array, normal: Array, offset: Array, floor: Array,
) -> Array:
    """Margins (V, J) [m] of V plans' tubes (V, L, ...) on their side of J pairs' planes,
    step by step: min over the tube's ends of normal_n' x + offset_n, less its radius and
    half the floor (J,). Normals (J, L, 3) point to this drone's side; `offset` (J, L) is
    the least of -normal_n' m(s) over step n (m the pair's mid-motion)."""
    ends = np.minimum(_dot(start[:, None], normal[None]), _dot(end[:, None], normal[None]))
    gap = ends + offset[None] - radius[:, None] - 0.5 * floor[None, :, None]
    return np.asarray(gap.min(axis=-1)) if gap.shape[-1] else np.full(gap.shape[:2], np.inf)


def capsules_vs_planes(
    start: Array, end: Array, radius: Array, active: npt.NDArray[np.int64],
    normal: Array, offset: Array, floor: Array,
) -> Array:
    """Margins (V, J) [m] of V plans' braking capsules on their side of J pairs' planes over
    every step n each may be occupied (as `tubes_vs_planes`)."""
    V, K = radius.shape
    J, L = offset.shape
    if V == 0 or J == 0 or K == 0 or L == 0:
        return np.full((V, J), np.inf)
    ends = np.minimum(_dot(start[:, None, :, None, :], normal[None, :, None, :, :]),
                      _dot(end[:, None, :, None, :], normal[None, :, None, :, :]))  # (V,J,K,L)
    gap = ends + offset[None, :, None, :] - radius[:, None, :, None] \
        - 0.5 * floor[None, :, None, None]
    first = np.minimum(active, L - 1)
    occupied = np.arange(L)[None, None, None, :] >= first[:, None, :, None]
    return np.asarray(np.where(occupied, gap, np.inf).min(axis=(2, 3)))
