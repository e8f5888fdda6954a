"""Pairs of failsafe envelopes (planner/safety/braking.py) as capsules occupied over windows of
steps: how close the places a drone can be in once its failsafe takes over come to the other
drones' and to the separating planes.

A drone flying a plan of L steps (its `PlanEnvelope`) is, during step n, in one of its
`Pieces`: the step's tube (on its plan or in a delay; occupied over step n only), the braking
capsule of a switch step k (from active_from[k] to settled_from[k]), or that step's stop
capsule (from active_from[k] on, for ever: a stopped vehicle stays). Two drones may switch at
any instants, so their distance is at least the least distance of two of their pieces whose
windows share a step. The certificate's length ends with a step at rest, so its last step
stands for all later times: windows are clipped to it.

`margins` returns margins over a floor: lower bounds, exact (up to rounding) where they
matter: pieces are looked at in chunks first, and pairs whose bounding spheres clear the floor
by `PRUNE` keep that looser bound. The failsafe floors of a pair are computed by both of its
drones from the same floats (their committed motions) with every piece-pair's arguments in one
order (the lower index first: `swap`), so both get the same values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.safety.continuous import norms

Array = npt.NDArray[np.float64]
Steps = npt.NDArray[np.int64]

PRUNE = 0.25
"""[m] Piece-pairs whose bounding spheres clear the floor by this take that bound as margin."""

CHUNK = 8
"""Pieces per chunk of the first, coarse look at piece-pairs: chunk-pairs whose bounding
spheres clear the floor by PRUNE (or whose windows share no step) are not looked into."""

FOREVER = 2**40
"""The last step of a piece occupied for ever (a stop)."""

_EPS = 1e-12


@dataclass(frozen=True)
class Pieces:
    """V sets of K capsules (start, end (V, K, 3) [m], radius (V, K) [m]; -inf: none), each
    occupied over the steps [first, last] (V, K)."""

    start: Array
    end: Array
    radius: Array
    first: Steps
    last: Steps

    @property
    def shape(self) -> tuple[int, int]:
        V, K = self.radius.shape
        return int(V), int(K)

    def rows(self, take: npt.NDArray[np.int64]) -> Pieces:
        return Pieces(self.start[take], self.end[take], self.radius[take], self.first[take],
                      self.last[take])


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


def _spheres(p: Pieces) -> tuple[Array, Array]:
    return 0.5 * (p.start + p.end), 0.5 * norms(p.end - p.start) + p.radius


def _chunks(centre: Array, radius: Array, first: Steps,
            last: Steps) -> tuple[Array, Array, Steps, Steps]:
    """Spheres (V, C, 3), (V, C) holding each CHUNK consecutive pieces' spheres (the last
    chunk padded with pieces that hold nothing), and each chunk's earliest first step and
    latest last step."""
    V, K = radius.shape
    C = -(-K // CHUNK)
    pad = C * CHUNK - K
    if pad:
        def more(x: npt.NDArray, fill: object = None) -> npt.NDArray:
            tail = np.repeat(x[:, -1:], pad, axis=1) if fill is None else np.full(
                (V, pad, *x.shape[2:]), fill)
            return np.concatenate([x, tail], axis=1)
        centre, radius = more(centre), more(radius, -np.inf)
        first, last = more(first), more(last)
    cc = centre.reshape(V, C, CHUNK, 3)
    mid = 0.5 * (cc.min(axis=2) + cc.max(axis=2))
    big = (norms(cc - mid[:, :, None]) + radius.reshape(V, C, CHUNK)).max(axis=2)
    return (mid, big, first.reshape(V, C, CHUNK).min(axis=2),
            last.reshape(V, C, CHUNK).max(axis=2))


def margins(x: Pieces, y: Pieces, floor: npt.ArrayLike, swap: npt.NDArray[np.bool_],
            steps: int) -> Array:
    """Margins (V, J) [m] of every piece of V sets `x` against every piece of J sets `y`
    whose windows (clipped to the `steps` of the certificate) share a step, less the floor
    (broadcast to (V, J)); pair j is evaluated with y's pieces first where `swap[j]`."""
    V, K = x.shape
    J, M = y.shape
    if V == 0 or J == 0 or K == 0 or M == 0:
        return np.full((V, J), np.inf)
    floor = np.broadcast_to(np.asarray(floor, float), (V, J))
    end = steps - 1
    f1, l1 = np.minimum(x.first, end), np.minimum(x.last, end)
    f2, l2 = np.minimum(y.first, end), np.minimum(y.last, end)
    c1, r1 = _spheres(x)
    c2, r2 = _spheres(y)
    m1, b1, cf1, cl1 = _chunks(c1, r1, f1, l1)
    m2, b2, cf2, cl2 = _chunks(c2, r2, f2, l2)
    coarse = norms(m1[:, None, :, None] - m2[None, :, None, :]) \
        - (b1[:, None, :, None] + b2[None, :, None, :]) - floor[:, :, None, None]
    meet = (cf1[:, None, :, None] <= cl2[None, :, None, :]) \
        & (cf2[None, :, None, :] <= cl1[:, None, :, None])
    coarse = np.where(meet, coarse, np.inf)
    out = np.where(coarse >= PRUNE, coarse, np.inf).min(axis=(2, 3))
    v, j, ck, cm = np.nonzero(coarse < PRUNE)
    g = np.arange(CHUNK)
    k = ck[:, None, None] * CHUNK + g[None, :, None] + 0 * g[None, None, :]
    m = cm[:, None, None] * CHUNK + g[None, None, :] + 0 * g[None, :, None]
    vv = np.broadcast_to(v[:, None, None], k.shape)
    jj = np.broadcast_to(j[:, None, None], k.shape)
    ok = (k < K) & (m < M)
    kk, mm = np.minimum(k, K - 1), np.minimum(m, M - 1)
    ok &= (f1[vv, kk] <= l2[jj, mm]) & (f2[jj, mm] <= l1[vv, kk])
    vv, jj, k, m = vv[ok], jj[ok], k[ok], m[ok]
    reach = r1[vv, k] + r2[jj, m]
    loose = norms(c1[vv, k] - c2[jj, m]) - reach - floor[vv, jj]
    near = loose < PRUNE
    np.minimum.at(out, (vv[~near], jj[~near]), loose[~near])
    vv, jj, k, m = vv[near], jj[near], k[near], m[near]
    if vv.size:
        flip = swap[jj][:, None]
        a1, e1 = x.start[vv, k], x.end[vv, k]
        a2, e2 = y.start[jj, m], y.end[jj, m]
        exact = segment_segment_distance(np.where(flip, a2, a1), np.where(flip, e2, e1),
                                         np.where(flip, a1, a2), np.where(flip, e1, e2))
        np.minimum.at(out, (vv, jj), exact - (x.radius[vv, k] + y.radius[jj, m]) - floor[vv, jj])
    return np.asarray(out)


def plane_margins(x: Pieces, normal: Array, offset: Array, floor: Array) -> Array:
    """Margins (V, J) [m] of V sets of pieces on their side of J pairs' planes, over every
    step n of each piece's window (clipped to the planes' L steps): min over the piece's ends
    of normal_n' p + offset_n, less its radius and half the floor (J,). Normals (J, L, 3)
    point to this drone's side; `offset` (J, L) is the least of -normal_n' m(s) over step n
    (m the pair's mid-motion)."""
    V, K = x.shape
    J, L = offset.shape
    if V == 0 or J == 0 or K == 0 or L == 0:
        return np.full((V, J), np.inf)
    ends = np.minimum(_dot(x.start[:, None, :, None, :], normal[None, :, None, :, :]),
                      _dot(x.end[:, None, :, None, :], normal[None, :, None, :, :]))  # V,J,K,L
    gap = ends + offset[None, :, None, :] - x.radius[:, None, :, None] \
        - 0.5 * floor[None, :, None, None]
    n = np.arange(L)[None, None, None, :]
    inside = (n >= np.minimum(x.first, L - 1)[:, None, :, None]) \
        & (n <= np.minimum(x.last, L - 1)[:, None, :, None])
    return np.asarray(np.where(inside, gap, np.inf).min(axis=(2, 3)))
