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


CHUNK = 8
"""Pieces per chunk of the first, coarse look at piece-pairs: chunk-pairs whose bounding
spheres clear the floor by PRUNE are not looked into."""


def _chunks(centre: Array, radius: Array, first: npt.NDArray[np.int64] | None,
            ) -> tuple[Array, Array, npt.NDArray[np.int64] | None]:
    """Spheres (.., C, 3), (.., C) holding each CHUNK consecutive pieces' spheres (the last
    chunk padded with pieces that hold nothing), and the least first step of each."""
    V, K = radius.shape
    C = -(-K // CHUNK)
    pad = C * CHUNK - K
    if pad:
        centre = np.concatenate([centre, np.repeat(centre[:, -1:], pad, axis=1)], axis=1)
        radius = np.concatenate([radius, np.full((V, pad), -np.inf)], axis=1)
        if first is not None:
            first = np.concatenate([first, np.repeat(first[:, -1:], pad, axis=1)], axis=1)
    cc = centre.reshape(V, C, CHUNK, 3)
    mid = 0.5 * (cc.min(axis=2) + cc.max(axis=2))
    big = (norms(cc - mid[:, :, None]) + radius.reshape(V, C, CHUNK)).max(axis=2)
    lo = None if first is None else first.reshape(V, C, CHUNK).min(axis=2)
    return mid, big, lo


def _near_pairs(
    c1: Array, r1: Array, first: npt.NDArray[np.int64] | None, c2: Array, r2: Array,
    floor: Array,
) -> tuple[Array, tuple[npt.NDArray[np.int64], ...], Array]:
    """The piece-pairs of V sets of K pieces (spheres c1, r1) and J sets of M pieces (c2, r2)
    that may be nearer than PRUNE over the floor (V, J): the least loose bound (V, J) of
    all the others, the near pairs' indices (v, j, k, m) and their loose bounds. With
    `first` (V, K), piece k of the first sets is paired only with pieces m >= first[v, k]
    (the last one, M - 1, stands for all later)."""
    V, K = r1.shape
    J, M = r2.shape
    m1, b1, lo1 = _chunks(c1, r1, first)
    m2, b2, _ = _chunks(c2, r2, None)
    coarse = norms(m1[:, None, :, None] - m2[None, :, None, :]) \
        - (b1[:, None, :, None] + b2[None, :, None, :]) - floor[:, :, None, None]
    if lo1 is not None:
        top = np.minimum(np.arange(m2.shape[1]) * CHUNK + CHUNK - 1, M - 1)
        coarse = np.where(top[None, None, None, :] >= np.minimum(lo1, M - 1)[:, None, :, None],
                          coarse, np.inf)
    far = np.where(coarse >= PRUNE, coarse, np.inf).min(axis=(2, 3))
    v, j, ck, cm = np.nonzero(coarse < PRUNE)
    g = np.arange(CHUNK)
    k = (ck[:, None, None] * CHUNK + g[None, :, None]) + 0 * g[None, None, :]
    m = (cm[:, None, None] * CHUNK + g[None, None, :]) + 0 * g[None, :, None]
    vv, jj = np.broadcast_to(v[:, None, None], k.shape), np.broadcast_to(j[:, None, None], k.shape)
    ok = (k < K) & (m < M)
    if first is not None:
        ok &= np.minimum(m, M - 1) >= np.minimum(first[vv, np.minimum(k, K - 1)], M - 1)
    vv, jj, k, m = vv[ok], jj[ok], k[ok], m[ok]
    loose = norms(c1[vv, k] - c2[jj, m]) - (r1[vv, k] + r2[jj, m]) - floor[vv, jj]
    near = loose < PRUNE
    out = far.copy()
    np.minimum.at(out, (vv[~near], jj[~near]), loose[~near])
    return out, (vv[near], jj[near], k[near], m[near]), loose[near]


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
    c1, r1 = _spheres(start, end, radius)
    c2, r2 = _spheres(tube_start, tube_end, tube_radius)
    out, (v, j, k, n), _ = _near_pairs(c1, r1, active, c2, r2, floor)
    if v.size:
        exact = segment_segment_distance(start[v, k], end[v, k], tube_start[j, n],
                                         tube_end[j, n])
        np.minimum.at(out, (v, j), exact - (radius[v, k] + tube_radius[j, n]) - floor[v, j])
    return np.asarray(out)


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
    out, (v, j, k, m), _ = _near_pairs(c1, r1, None, c2, r2, floor)
    if v.size:
        flip = swap[j][:, None]
        a1, b1 = start[v, k], end[v, k]
        a2, b2 = other_start[j, m], other_end[j, m]
        exact = segment_segment_distance(np.where(flip, a2, a1), np.where(flip, b2, b1),
                                         np.where(flip, a1, a2), np.where(flip, b1, b2))
        np.minimum.at(out, (v, j), exact - (radius[v, k] + other_radius[j, m]) - floor[v, j])
    return np.asarray(out)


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
